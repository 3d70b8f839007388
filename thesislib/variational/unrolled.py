r"""Variational models as network layers: K unrolled primal–dual iterations (thesis §3.3.2).

:class:`UnrolledPrimalDual` stacks K iterations of Algorithm 6 — each one the public
:func:`thesislib.convex.algorithms.primal_dual_step` (DU, PU, OR) — as a differentiable
``torch.nn.Module`` on top of a network's estimate :math:`f_d` (Eq. 3.26–3.28), for the five
models of §3.4.3:

==========  ===================================================================================
``tv``      TV-L2, Eq. (3.43): :math:`\|W\nabla u\|_{2,1} + \frac\lambda2\|u - f\|^2`
``nltv``    NLTV\ :sub:`n`-L2, Eq. (3.44): :math:`\|W\nabla_{\mathcal N} u\|_1 + \frac\lambda2\|u - f\|^2`
``huber``   Huber-L2, Eq. (3.45): :math:`\|W\nabla u\|_\varepsilon + \frac\lambda2\|u - f\|^2`
``nlhuber`` NLHuber\ :sub:`n`-L2, Eq. (3.46), (3.34)–(3.36): :math:`\|W\nabla_{\mathcal N} u\|_\varepsilon + \frac\lambda2\|u - f\|^2`
``tgv``     TGV-L2, Eq. (3.47): :math:`\alpha_1\|W\nabla u - v\|_{2,1} + \alpha_0\|\nabla v\|_{2,1} + \frac\lambda2\|u - f\|^2`
==========  ===================================================================================

Conventions
-----------
* The saddle point is Eq. (3.35): :math:`K = W\nabla` (:math:`W\nabla_{\mathcal N}`), the
  weights inside the operator, the dual projected onto unit balls.  Local models use the
  isotropic norm with one weight per pixel (``W = 1`` gives exactly the chapter-2 ROF,
  Huber-ROF and TGV² of :mod:`thesislib.variational`); non-local models sum over the edges
  (Eq. 3.29, 3.33), one weight per edge and pixel.  (The original code puts :math:`W` into the
  radius of the dual ball instead; for TV the two are the same energy.)
* Weights must lie in :math:`[0, 1]`, so that :math:`\|K\| \le \|\nabla\|` (or
  :math:`\|\nabla_{\mathcal N}\|`) and the step-size condition
  :math:`\sigma\tau L^2 < 1` checked at construction holds for every input
  (:math:`L^2 = 8`, :func:`~thesislib.variational.nonlocal_grad.nonlocal_grad_norm_sq_bound`,
  or :math:`(\sqrt 8 + 1)^2` for TGV).
* :math:`\lambda, \sigma, \tau, \theta` (and :math:`\alpha_0, \alpha_1`) are learnable and
  positive through :math:`x = \exp(\log x)` (the thesis's :math:`\exp(\lambda)`, Eq. 3.6); after
  training the step condition is reported by :meth:`UnrolledPrimalDual.step_condition`, not
  enforced (the layer is a fixed-length network then, not a solver).
* Start: :math:`u^{(0)} = \bar u^{(0)} = f`, :math:`p^{(0)} = 0` (:math:`v^{(0)} = 0`,
  :math:`q^{(0)} = 0`).  The original code starts the dual at :math:`\nabla_{\mathcal N} f`
  before its first projection; we follow Algorithm 6.
* Batches: ``f`` is ``(B, H, W)`` or ``(B, 1, H, W)``; the output has the shape of ``f``.
* Speed (NLTV, NLHuber): :meth:`UnrolledPrimalDual.forward` and ``trajectory`` run the K steps
  as one autograd node (:class:`_UnrolledNL`): the forward is the public step K times with
  :math:`\nabla_{\mathcal N} = M \odot D` (all edges from two strided views of one padded
  image, :func:`_shift_diff`; the mask :math:`M` folded into :math:`W`), the backward the
  adjoint of the iteration written out with in-place updates, instead of autograd's ~20 nodes
  and temporaries of :math:`|\mathcal N|` channels per iteration.  It agrees with autograd
  through the per-edge operators (``return_state=True`` still takes that path) to rounding
  (tests/test_depth_pdnet_fused.py).  The backward keeps three :math:`|\mathcal N|`-channel
  buffers for all iterations and gets :math:`\partial/\partial\sigma` of the dual step from
  the one-channel :math:`\langle D^T(W \odot g_z), \bar u\rangle`.  benchmarks/pdnet_step.py
  (batch 8 of 128², K = 30, one thread, interleaved): the PD-Net step is 2.1x the Net's, 3.4x
  through autograd's per-edge graph.
"""
from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import torch
from torch import nn

from thesislib import imaging
from thesislib.convex import algorithms
from thesislib.variational.nonlocal_grad import (_grad_impl, _adjoint_impl, _offsets, _check_n,
                                                 guide_weights, nonlocal_grad,
                                                 nonlocal_grad_adjoint,
                                                 nonlocal_grad_norm_sq_bound)

__all__ = ["MODELS", "UnrolledPrimalDual", "weighted_nonlocal_grad",
           "weighted_nonlocal_grad_adjoint"]

#: The models of §3.4.3 (Eq. 3.43–3.47).
MODELS = ("tv", "nltv", "huber", "nlhuber", "tgv")


class _WGrad(torch.autograd.Function):
    """:math:`W \\odot \\nabla_{\\mathcal N} u`, fused: no per-edge graph, only ``u`` saved."""

    @staticmethod
    def forward(ctx, u, w, offsets):
        ctx.offsets = offsets
        ctx.save_for_backward(u, w)
        return _grad_impl(u.detach(), offsets).mul_(w)

    @staticmethod
    def backward(ctx, g):
        u, w = ctx.saved_tensors
        du = _WGradT.apply(g, w, ctx.offsets) if ctx.needs_input_grad[0] else None
        dw = None
        if ctx.needs_input_grad[1]:
            dw = g * nonlocal_grad(u, _len_to_n(len(ctx.offsets)))
            dw = _sum_to(dw, w.shape)
        return du, dw, None


class _WGradT(torch.autograd.Function):
    """:math:`\\nabla_{\\mathcal N}^T (W \\odot p)`, fused; saves ``p`` and ``W`` (no copies)."""

    @staticmethod
    def forward(ctx, p, w, offsets):
        ctx.offsets = offsets
        ctx.save_for_backward(p, w)
        return _adjoint_impl((p.detach() * w.detach()), offsets)

    @staticmethod
    def backward(ctx, g):
        p, w = ctx.saved_tensors
        gg = nonlocal_grad(g, _len_to_n(len(ctx.offsets)))
        dp = gg * w if ctx.needs_input_grad[0] else None
        dw = _sum_to(gg * p, w.shape) if ctx.needs_input_grad[1] else None
        return dp, dw, None


def _len_to_n(m: int) -> int:
    """Neighbourhood extent ``n`` from the number of edges :math:`m = (n^2-1)/2`."""
    return int(round(math.sqrt(2 * m + 1)))


def _sum_to(x: torch.Tensor, shape) -> torch.Tensor:
    """Sum a broadcast gradient back to ``shape``."""
    if tuple(x.shape) == tuple(shape):
        return x
    lead = x.ndim - len(shape)
    dims = tuple(range(lead)) + tuple(i + lead for i, s in enumerate(shape) if s == 1
                                      and x.shape[i + lead] != 1)
    return x.sum(dim=dims, keepdim=True).reshape(shape)


def weighted_nonlocal_grad(u: torch.Tensor, w: torch.Tensor, n: int) -> torch.Tensor:
    r"""The operator :math:`K u = W \odot \nabla_{\mathcal N} u` of Eq. (3.33)–(3.35), fused.

    .. math:: (K u)_k[\mathbf i] = w_k[\mathbf i]\,(\nabla_{\mathcal N} u)_k[\mathbf i]

    One autograd node per call (backward: :func:`weighted_nonlocal_grad_adjoint` for
    :math:`u`, :math:`G \odot \nabla_{\mathcal N} u` for :math:`W`); only ``u`` is saved.

    Parameters
    ----------
    u : Tensor, shape ``(B, H, W)``
        Image :math:`u`.
    w : Tensor, broadcastable to ``(B, |N|, H, W)``
        Weights :math:`W`.
    n : int
        Neighbourhood extent.

    Returns
    -------
    Tensor, shape ``(B, |N|, H, W)``

    Raises
    ------
    ValueError
        If ``n`` is invalid.

    Thesis: §3.3.2, Eq. (3.33)–(3.35)
    """
    return _WGrad.apply(u, w, _offsets(_check_n(n, "weighted_nonlocal_grad")))


def weighted_nonlocal_grad_adjoint(p: torch.Tensor, w: torch.Tensor, n: int) -> torch.Tensor:
    r"""The adjoint :math:`K^* p = \nabla_{\mathcal N}^T (W \odot p)`, fused.

    .. math:: \langle W\odot\nabla_{\mathcal N} u, p\rangle = \langle u,
              \nabla_{\mathcal N}^T(W \odot p)\rangle

    Parameters
    ----------
    p : Tensor, shape ``(B, |N|, H, W)``
        Dual field.
    w : Tensor, broadcastable to ``p``
        Weights :math:`W`.
    n : int
        Neighbourhood extent.

    Returns
    -------
    Tensor, shape ``(B, H, W)``

    Raises
    ------
    ValueError
        If ``n`` is invalid.

    Thesis: §3.3.2, Eq. (3.36)
    """
    return _WGradT.apply(p, w, _offsets(_check_n(n, "weighted_nonlocal_grad_adjoint")))


class _ClampScaled(torch.autograd.Function):
    """:math:`\\operatorname{clip}(v / (1 + \\sigma\\varepsilon), -1, 1)`, fused; saves the output."""

    @staticmethod
    def forward(ctx, v, sigma, eps):
        out = (v.detach() / (1.0 + sigma.detach() * eps)).clamp_(-1.0, 1.0)
        ctx.eps = eps
        ctx.save_for_backward(out, sigma)
        return out

    @staticmethod
    def backward(ctx, g):
        out, sigma = ctx.saved_tensors
        c = 1.0 + sigma * ctx.eps
        gz = g * (out.abs() < 1.0)  # zero where the projection is active
        dv = gz / c
        dsigma = None
        if ctx.needs_input_grad[1]:  # d/dσ of v/(1+σε) = -ε z/(1+σε), z = out where gz != 0
            dsigma = -(ctx.eps / c) * (gz * out).sum()
            dsigma = dsigma.reshape(sigma.shape)
        return dv, dsigma, None


def _norm(p: torch.Tensor, keepdim: bool = False) -> torch.Tensor:
    """Euclidean norm over the component axis 1, :math:`|p[\\mathbf i]|_2`.

    ``torch.linalg.vector_norm`` over a non-last axis is ~40x slower on the CPU than this sum
    of squares; the clamp keeps the gradient finite (0) at :math:`p = 0`, as torch's norm.
    """
    s = (p * p).sum(dim=1, keepdim=keepdim)
    return s.clamp_min(1e-300 if s.dtype == torch.float64 else 1e-30).sqrt()


# ------------------------------------------------------------------------------------------
# the non-local models' stack as one autograd node (forward: the public step, K times;
# backward: the adjoint of the K iterations, written out with in-place updates)
# ------------------------------------------------------------------------------------------
def _shift_diff(u: torch.Tensor, n: int, out: torch.Tensor | None = None) -> torch.Tensor:
    r""":math:`(D u)_k[\mathbf i] = \bar u[\mathbf i + n_k] - u[\mathbf i]` for all edges at once.

    :math:`\bar u` is ``u`` extended by zeros, so entries whose neighbour lies outside are
    :math:`-u[\mathbf i]`, not 0: :math:`\nabla_{\mathcal N} = M \odot D` with the mask
    :math:`M_k[\mathbf i] = [\mathbf i + n_k \in \Omega]` (:func:`_edge_mask`).  Two strided
    views of one padded copy give the 24 shifted images (no loop over the edges).
    ``(B, H, W) -> (B, |N|, H, W)``, into ``out`` if given (contiguous, that shape).
    """
    r = (n - 1) // 2
    B, H, W = u.shape
    up = u.new_zeros(B, H + r, W + 2 * r)
    up[:, :H, r:r + W] = u
    sB, sH, o = up.stride(0), up.stride(1), up.storage_offset()
    if out is None:
        out = u.new_empty(B, (n * n - 1) // 2, H, W)
    # offsets (0, 1..r), then (dy, -r..r) for dy = 1..r: the order of half_plane_offsets
    torch.sub(up.as_strided((B, r, H, W), (sB, 1, sH, 1), o + r + 1), u.unsqueeze(1),
              out=out[:, :r])
    torch.sub(up.as_strided((B, r, n, H, W), (sB, sH, 1, sH, 1), o + sH), u[:, None, None],
              out=out[:, r:].view(B, r, n, H, W))
    return out


def _shift_diff_adjoint(q: torch.Tensor, n: int) -> torch.Tensor:
    r""":math:`D^T q`: :math:`(D^T q)[\mathbf j] = \sum_k q_k[\mathbf j - n_k] - \sum_k q_k[\mathbf j]`.

    The first sum over the neighbours inside :math:`\Omega` (scattered into a padded image);
    :math:`\nabla_{\mathcal N}^T q = D^T (M \odot q)`.
    """
    r = (n - 1) // 2
    B, m, H, W = q.shape
    ap = q.new_zeros(B, H + r, W + 2 * r)
    for k, (dy, dx) in enumerate(_offsets(n)):
        ap[:, dy:dy + H, r + dx:r + dx + W] += q[:, k]
    qsum = torch.matmul(q.new_ones(1, m), q.reshape(B, m, H * W)).view(B, H, W)  # one pass
    return ap[:, :H, r:r + W] - qsum


def _edge_mask(n: int, H: int, W: int, dtype, device) -> torch.Tensor:
    r""":math:`M_k[\mathbf i] = [\mathbf i + n_k \in \Omega]`, shape ``(1, |N|, H, W)``:
    :math:`1 + D\mathbf 1` (1 inside, :math:`0 - 1 + 1 = 0` where the neighbour is outside)."""
    return _shift_diff(torch.ones(1, H, W, dtype=dtype, device=device), n).add_(1.0)


def _nl_iterations(f, w, lam, sigma, tau, theta, n: int, eps: float, ks: tuple, keep: bool):
    r"""max(ks) iterations of :func:`algorithms.primal_dual_step` with :math:`K = W_M \odot D`,
    :math:`K^* = D^T(W_M \odot \cdot)` (``w`` = :math:`W \odot M`, full shape); no autograd.

    Returns the list of :math:`x_k` for ``k`` in ``ks`` and, with ``keep``, the iterates the
    backward needs.
    """
    a_rec: list = []
    kbuf, pbuf = (torch.empty(w.shape, dtype=f.dtype, device=f.device) for _ in range(2))

    def K_op(u):  # the step uses K(x_bar) at once (y + sigma K x_bar): one buffer for all
        return _shift_diff(u, n, out=kbuf).mul_(w)

    def Ka(p):
        a = _shift_diff_adjoint(torch.mul(p, w, out=pbuf), n)
        if keep:
            a_rec.append(a)
        return a

    def prox_dual(p, s):  # p is the fresh y + sigma K x_bar: clipped in place
        return p.div_(1.0 + s * eps).clamp_(-1.0, 1.0) if eps > 0 else p.clamp_(-1.0, 1.0)

    def prox_primal(v, t):
        return (v + (t * lam) * f) / (1.0 + t * lam)

    x = x_bar = f
    y = f.new_zeros(w.shape)
    xs, xbs, ys, outs = [f], [], [], {}
    for i in range(1, max(ks) + 1):
        if keep:
            xbs.append(x_bar)
        x, x_bar, y = algorithms.primal_dual_step(x, x_bar, y, K=K_op, K_adjoint=Ka,
                                                  prox_dual=prox_dual, prox_primal=prox_primal,
                                                  tau=tau, sigma=sigma, theta=theta)
        if keep:
            xs.append(x)
            ys.append(y)
        if i in ks:
            outs[i] = x
    return [outs[k] for k in ks], (xs, xbs, ys, a_rec)


def _vdot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    r""":math:`\langle a, b\rangle` without a temporary (``b`` may be broadcast)."""
    if a.shape != b.shape:
        b = b.expand_as(a)
    if a.is_contiguous() and b.is_contiguous():
        return torch.dot(a.reshape(-1), b.reshape(-1))
    return (a * b).sum()


class _UnrolledNL(torch.autograd.Function):
    r"""The K iterations of NLTV/NLHuber-L2 as one node.

    Forward: :func:`algorithms.primal_dual_step` K times (no graph).  Backward: the adjoint of
    the iteration, from the last to the first (``y`` is the dual after the step,
    :math:`c = 1 + \sigma\varepsilon`, :math:`s = 1/(1 + \tau\lambda)`, :math:`m = [|y| < 1]`):

    .. math::
        \bar g_x &\mathrel{+}= \ldots:\; g_{x_{i+1}} \mathrel{+}= (1+\theta)\, g_{\bar x_{i+1}},
        \quad g_{x_i} = -\theta g_{\bar x_{i+1}} + s\, g_{x_{i+1}} \\
        g_a &= -\tau s\, g_{x_{i+1}}, \qquad g_{y_{i+1}} \mathrel{+}= W \odot D g_a,
        \qquad g_W \mathrel{+}= y_{i+1} \odot D g_a \\
        g_z &= m \odot g_{y_{i+1}} / c, \qquad g_{y_i} = g_z, \qquad
        g_{\bar x_i} = \sigma D^T(W \odot g_z), \qquad g_W \mathrel{+}= \sigma\, g_z \odot D\bar x_i

    and the scalars :math:`\lambda, \sigma, \tau, \theta` by the inner products of their
    partial derivatives (gradchecked in float64 in the tests).
    """

    @staticmethod
    def forward(ctx, f, w, lam, sigma, tau, theta, n, eps, ks):
        with torch.no_grad():
            us, (xs, xbs, ys, a_rec) = _nl_iterations(f, w, lam, sigma, tau, theta, n, eps, ks,
                                                      keep=True)
        ctx.n, ctx.eps, ctx.ks = n, eps, ks
        ctx.states = (xs, xbs, ys, a_rec)
        ctx.save_for_backward(f, w, lam, sigma, tau, theta)
        return tuple(us)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, *g_outs):
        f, w, lam_t, sig_t, tau_t, th_t = ctx.saved_tensors
        xs, xbs, ys, a_rec = ctx.states
        n, eps = ctx.n, ctx.eps
        lam, sig, tau, th = (float(v) for v in (lam_t, sig_t, tau_t, th_t))
        c, s = 1.0 + sig * eps, 1.0 / (1.0 + tau * lam)
        need_w = ctx.needs_input_grad[1]
        zero = f.new_zeros(())
        g_lam, g_sig, g_tau, g_th = zero.clone(), zero.clone(), zero.clone(), zero.clone()
        g_f = torch.zeros_like(f)
        g_w = torch.zeros(w.shape, dtype=w.dtype, device=w.device) if need_w else None
        g_at = dict(zip(ctx.ks, g_outs))  # the gradient of each returned x_k
        gx = torch.zeros_like(f)
        gxb = None  # x_bar_K is not used
        # three |N|-channel work buffers for all iterations: gy (the dual's adjoint, then g_z),
        # D(.) of a primal image, W * g_z
        gy = torch.zeros(w.shape, dtype=f.dtype, device=f.device)  # y_K is not used
        qb, tb = torch.empty_like(gy), torch.empty_like(gy)
        for i in range(max(ctx.ks) - 1, -1, -1):
            x1, x0, y1 = xs[i + 1], xs[i], ys[i]
            if i + 1 in g_at:
                gx.add_(g_at[i + 1])
            if gxb is not None:  # x_bar_{i+1} = (1 + θ) x_{i+1} - θ x_i
                g_th += _vdot(gxb, x1 - x0)
                gx.add_(gxb, alpha=1.0 + th)
                gx_prev = gxb.mul_(-th)
            else:
                gx_prev = torch.zeros_like(gx)
            # x_{i+1} = (x_i - τ a_i + τλ f) s
            gd = _vdot(gx, f - x1)
            g_tau += lam * s * gd
            g_lam += tau * s * gd
            g_f.add_(gx, alpha=tau * lam * s)
            gx.mul_(s)  # = g_v
            gx_prev.add_(gx)
            g_tau -= _vdot(gx, a_rec[i])
            # a_i = D^T (W ⊙ y_{i+1}), g_a = -τ g_v: g_y += W ⊙ D g_a, g_W += y ⊙ D g_a
            _shift_diff(gx, n, out=qb)
            if need_w:
                g_w.addcmul_(y1, qb, value=-tau)
            gy.addcmul_(w, qb, value=-tau)
            # y_{i+1} = clip(z / c): g_z = m ⊙ g_y / c, in place
            torch.ops.aten.hardtanh_backward.grad_input(gy, y1, -1.0, 1.0, grad_input=gy)
            if eps > 0:
                gy.div_(c)
                g_sig -= eps * _vdot(gy, y1)
            # z = y_i + σ W ⊙ D x_bar_i: g_W += σ g_z ⊙ D x_bar_i, g_x_bar = σ D^T(W ⊙ g_z),
            # g_σ += <g_z, W ⊙ D x_bar_i> = <D^T(W ⊙ g_z), x_bar_i> (adjoint: one channel)
            if need_w:
                g_w.addcmul_(_shift_diff(xbs[i], n, out=tb), gy, value=sig)
            u = _shift_diff_adjoint(torch.mul(gy, w, out=tb), n)
            g_sig += _vdot(u, xbs[i])
            gxb = u.mul_(sig)
            gx = gx_prev  # g_y (= g_z) stays in gy for y_i
        g_f.add_(gx).add_(gxb)  # x_0 = x_bar_0 = f
        return g_f, g_w, g_lam, g_sig, g_tau, g_th, None, None, None


def _check_pos(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value <= 0:
        raise ValueError(f"UnrolledPrimalDual: {name} must be a finite number > 0, got {value!r}")
    return float(value)


class UnrolledPrimalDual(nn.Module):
    r"""K unrolled primal–dual iterations of a variational model as one network layer.

    Every layer :math:`i = 0..K-1` is :func:`~thesislib.convex.algorithms.primal_dual_step`:

    .. math::

        p^{(i+1)} &= \operatorname{prox}_{\sigma g^*}\big(p^{(i)} + \sigma K \bar u^{(i)}\big)
        && \text{(DU)} \\
        u^{(i+1)} &= \frac{u^{(i)} - \tau K^* p^{(i+1)} + \tau\lambda f}{1 + \tau\lambda}
        && \text{(PU)} \\
        \bar u^{(i+1)} &= u^{(i+1)} + \theta\big(u^{(i+1)} - u^{(i)}\big) && \text{(OR)}

    with :math:`K = W\nabla` or :math:`W\nabla_{\mathcal N}` and
    :math:`\operatorname{prox}_{\sigma g^*}(p) = \operatorname{proj}_{\|\cdot\|\le 1}\big(p/(1 + \sigma\varepsilon)\big)`
    (:math:`\varepsilon = 0` for TV; Eq. 2.83, 2.87, 3.36); TGV-L2 iterates on
    :math:`(u, v)` and :math:`(p, q)` (Eq. 2.96 with :math:`W`).

    Parameters
    ----------
    model : {"tv", "nltv", "huber", "nlhuber", "tgv"}
        The energy (Eq. 3.43–3.47).
    n_iter : int
        Number :math:`K \ge 1` of unrolled iterations (10, 20, 30, 100 in Table 3.3).
    lam : float
        Initial data weight :math:`\lambda > 0`.
    sigma, tau : float, optional
        Initial dual and primal steps; a missing one follows from
        :math:`\sigma\tau L^2 = 0.99` (both missing: :math:`\sigma = \tau = 0.99^{1/2}/L`).
    theta : float
        Initial over-relaxation :math:`\theta > 0` (1 in Algorithm 6).
    eps : float, optional
        Huber parameter :math:`\varepsilon > 0` (``huber``/``nlhuber``; default 0.01).
    n : int, optional
        Neighbourhood extent of the non-local models (odd; default 7, i.e. 24 edges).
    alpha1, alpha0 : float
        TGV weights :math:`\alpha_1, \alpha_0 > 0` (initial values).
    sigma_c, sigma_d : float, optional
        Parameters of the weights computed from a guide (:func:`forward` with ``guide``):
        :func:`~thesislib.variational.nonlocal_grad.guide_weights` (non-local, normalised over
        the edges) or :math:`\exp(-\|\nabla g\|/\sigma_c)` (local models).

    Raises
    ------
    ValueError
        If ``model`` is unknown, ``n_iter < 1``, ``lam``, ``sigma``, ``tau``, ``theta``,
        ``eps`` or an ``alpha`` is not positive, or :math:`\sigma\tau L^2 \ge 1`.

    Thesis: §3.3.2, Eq. (3.26)–(3.36), Fig. 3.2; §3.4.3, Eq. (3.43)–(3.47)
    """

    def __init__(self, model: str, n_iter: int, *, lam: float, sigma: float | None = None,
                 tau: float | None = None, theta: float = 1.0, eps: float | None = None,
                 n: int | None = None, alpha1: float = 1.0, alpha0: float = 2.0,
                 sigma_c: float = 0.1, sigma_d: float | None = None) -> None:
        super().__init__()
        if model not in MODELS:
            raise ValueError(f"UnrolledPrimalDual: model must be one of {MODELS}, got {model!r}")
        if isinstance(n_iter, bool) or not isinstance(n_iter, int) or n_iter < 1:
            raise ValueError(f"UnrolledPrimalDual: n_iter (K, the number of unrolled "
                             f"iterations) must be an int >= 1, got {n_iter!r}")
        self.model, self.n_iter = model, n_iter
        self.nonlocal_ = model in ("nltv", "nlhuber")
        if self.nonlocal_:
            self.n = _check_n(7 if n is None else n, "UnrolledPrimalDual")
            self.L2 = nonlocal_grad_norm_sq_bound(self.n)
        else:
            if n is not None:
                raise ValueError(f"UnrolledPrimalDual: n (the neighbourhood) is only for "
                                 f"'nltv'/'nlhuber', got n={n!r} for {model!r}")
            self.n = None
            self.L2 = imaging.grad_norm_sq_bound(2)
            if model == "tgv":
                self.L2 = (math.sqrt(self.L2) + 1.0) ** 2
        huber = model in ("huber", "nlhuber")
        if eps is not None and not huber:
            raise ValueError(f"UnrolledPrimalDual: eps is only for 'huber'/'nlhuber', got "
                             f"eps={eps!r} for {model!r}")
        self.eps = _check_pos(0.01 if eps is None else eps, "eps") if huber else 0.0
        lam = _check_pos(lam, "lam")
        theta = _check_pos(theta, "theta")
        L = math.sqrt(self.L2)
        if sigma is None and tau is None:
            tau, sigma = algorithms.primal_dual_step_sizes(L)
        elif sigma is None:
            tau = _check_pos(tau, "tau")
            sigma = 0.99 / (tau * self.L2)
        elif tau is None:
            sigma = _check_pos(sigma, "sigma")
            tau = 0.99 / (sigma * self.L2)
        sigma, tau = _check_pos(sigma, "sigma"), _check_pos(tau, "tau")
        if sigma * tau * self.L2 >= 1.0:
            raise ValueError(f"UnrolledPrimalDual: step sizes must satisfy sigma*tau*L^2 < 1 "
                             f"with L^2 = {self.L2:.4g} for {model!r}, got sigma={sigma:.4g}, "
                             f"tau={tau:.4g} (product {sigma * tau * self.L2:.4g})")
        self.sigma_c = _check_pos(sigma_c, "sigma_c")
        self.sigma_d = None if sigma_d is None else _check_pos(sigma_d, "sigma_d")
        log = lambda x: nn.Parameter(torch.tensor(math.log(x), dtype=torch.float64))  # noqa: E731
        self.log_lam, self.log_sigma, self.log_tau, self.log_theta = (
            log(lam), log(sigma), log(tau), log(theta))
        if model == "tgv":
            self.log_alpha1 = log(_check_pos(alpha1, "alpha1"))
            self.log_alpha0 = log(_check_pos(alpha0, "alpha0"))

    # -- parameters -----------------------------------------------------------------------
    def params(self, dtype: torch.dtype = torch.float64) -> SimpleNamespace:
        """The positive parameters :math:`\\lambda, \\sigma, \\tau, \\theta` (and
        :math:`\\alpha_1, \\alpha_0`) as 0-d tensors of ``dtype`` (differentiable).

        Thesis: §3.3.2 (learnable step sizes and trade-off), Eq. (3.6)
        """
        names = ["lam", "sigma", "tau", "theta"] + (["alpha1", "alpha0"] if self.model == "tgv"
                                                    else [])
        return SimpleNamespace(**{k: getattr(self, "log_" + k).exp().to(dtype) for k in names})

    def step_condition(self) -> float:
        r""":math:`\sigma\tau L^2` for the current steps (< 1: Algorithm 6 converges).

        .. math:: \sigma\tau L^2, \qquad L \ge \|K\| \text{ for all } W \in [0, 1]

        Returns
        -------
        float

        Thesis: §2.2.2.2, Algorithm 6 (step-size condition)
        """
        with torch.no_grad():
            p = self.params()
            return float(p.sigma * p.tau) * self.L2

    # -- operators ------------------------------------------------------------------------
    def _weights(self, f: torch.Tensor, weights: Any, guide: Any) -> torch.Tensor | None:
        B, H, W = f.shape
        if weights is not None and guide is not None:
            raise ValueError("UnrolledPrimalDual: give weights or guide, not both")
        if guide is not None:
            if not isinstance(guide, torch.Tensor):
                raise TypeError(f"UnrolledPrimalDual: guide must be a torch.Tensor, got "
                                f"{type(guide).__name__}")
            g = guide[:, 0] if guide.ndim == 4 and guide.shape[1] == 1 else guide
            if g.ndim != 3 or tuple(g.shape) != (B, H, W):
                raise ValueError(f"UnrolledPrimalDual: guide must have the size of the depth "
                                 f"map f, (B, H, W) = {(B, H, W)} (or (B, 1, H, W)), got "
                                 f"{tuple(guide.shape)}")
            g = g.to(f.dtype)
            if self.nonlocal_:
                return guide_weights(g, self.n, sigma_c=self.sigma_c, sigma_d=self.sigma_d)
            return torch.exp(-_norm(imaging.grad(g, ndim=2)) / self.sigma_c)
        if weights is None:
            return None
        if not isinstance(weights, torch.Tensor):
            raise TypeError(f"UnrolledPrimalDual: weights must be a torch.Tensor, got "
                            f"{type(weights).__name__}")
        w = weights.to(f.dtype)
        if not self.nonlocal_ and w.ndim == 4 and w.shape[1] == 1:
            w = w[:, 0]
        want = (B, len(_offsets(self.n)), H, W) if self.nonlocal_ else (B, H, W)
        try:
            torch.broadcast_shapes(tuple(w.shape), want)
            ok = w.ndim == len(want)
        except RuntimeError:
            ok = False
        if not ok:
            raise ValueError(f"UnrolledPrimalDual: weights must broadcast to {want} for "
                             f"{self.model!r}, got {tuple(weights.shape)}")
        lo, hi = float(w.detach().min()), float(w.detach().max())
        if not (lo >= 0.0 and hi <= 1.0 + 1e-6):
            raise ValueError(f"UnrolledPrimalDual: weights must lie in [0, 1] (so that "
                             f"||K|| <= L), got values in [{lo:.4g}, {hi:.4g}]")
        return w

    def operators(self, f: torch.Tensor, w: torch.Tensor | None) -> SimpleNamespace:
        r"""The callables ``K``, ``K_adjoint``, ``prox_dual``, ``prox_primal`` and the start.

        .. math:: \operatorname{prox}_{\tau h}(x) = \frac{x + \tau\lambda f}{1 + \tau\lambda},
                  \qquad \operatorname{prox}_{\sigma g^*}(p) =
                  \operatorname{proj}_{\|\cdot\| \le 1}\Big(\frac{p}{1 + \sigma\varepsilon}\Big)

        Parameters
        ----------
        f : Tensor, shape ``(B, H, W)``
            Input :math:`f_d` (the network's estimate).
        w : Tensor or None
            Checked weights (None: :math:`W = 1`).

        Returns
        -------
        SimpleNamespace
            ``K, K_adjoint, prox_dual, prox_primal, x0, y0, params`` — what
            :func:`~thesislib.convex.algorithms.primal_dual_step` takes.

        Thesis: §3.3.2, Eq. (3.35)–(3.36); §2.2.3, Eq. (2.83)–(2.96)
        """
        prm = self.params(f.dtype)
        lam, eps = prm.lam, self.eps

        def prox_primal_u(x, t):
            return (x + (t * lam) * f) / (1.0 + t * lam)

        if self.nonlocal_:
            n = self.n
            if w is None:
                K = lambda u: nonlocal_grad(u, n)  # noqa: E731
                Ka = lambda p: nonlocal_grad_adjoint(p, n)  # noqa: E731
            else:
                K = lambda u: weighted_nonlocal_grad(u, w, n)  # noqa: E731
                Ka = lambda p: weighted_nonlocal_grad_adjoint(p, w, n)  # noqa: E731
            prox_dual = lambda p, s: _ClampScaled.apply(p, s, eps)  # noqa: E731
            x0, y0 = f, f.new_zeros((f.shape[0], len(_offsets(n))) + tuple(f.shape[1:]))
            return SimpleNamespace(K=K, K_adjoint=Ka, prox_dual=prox_dual,
                                   prox_primal=prox_primal_u, x0=x0, y0=y0, params=prm)
        wl = None if w is None else w.unsqueeze(1)

        def grad_w(u):
            g = imaging.grad(u, ndim=2)
            return g if wl is None else g * wl

        def grad_w_adj(p):
            return -imaging.div(p if wl is None else p * wl, ndim=2)

        def ball(p, radius=1.0):  # isotropic projection over the component axis 1
            return p / torch.clamp(_norm(p, keepdim=True) / radius, min=1.0)

        if self.model in ("tv", "huber"):
            def prox_dual(p, s):
                return ball(p / (1.0 + s * eps) if eps > 0 else p)
            return SimpleNamespace(K=grad_w, K_adjoint=grad_w_adj, prox_dual=prox_dual,
                                   prox_primal=prox_primal_u, x0=f,
                                   y0=f.new_zeros((f.shape[0], 2) + tuple(f.shape[1:])),
                                   params=prm)
        # TGV: x = (u, v) stacked on axis 1 (1 + 2 channels), y = (p, q) (2 + 4 channels)
        a1, a0 = prm.alpha1, prm.alpha0
        Bn, H, Wd = f.shape

        def K(x):
            u, v = x[:, 0], x[:, 1:]
            jv = imaging.grad(v, ndim=2).reshape(Bn, 4, H, Wd)
            return torch.cat([grad_w(u) - v, jv], dim=1)

        def Ka(y):
            p, q = y[:, :2], y[:, 2:].reshape(Bn, 2, 2, H, Wd)
            return torch.cat([grad_w_adj(p).unsqueeze(1), -p - imaging.div(q, ndim=2)], dim=1)

        def prox_dual(y, s):
            return torch.cat([ball(y[:, :2], a1), ball(y[:, 2:], a0)], dim=1)

        def prox_primal(x, t):
            return torch.cat([prox_primal_u(x[:, 0], t).unsqueeze(1), x[:, 1:]], dim=1)

        x0 = torch.cat([f.unsqueeze(1), f.new_zeros((Bn, 2, H, Wd))], dim=1)
        return SimpleNamespace(K=K, K_adjoint=Ka, prox_dual=prox_dual, prox_primal=prox_primal,
                               x0=x0, y0=f.new_zeros((Bn, 6, H, Wd)), params=prm)

    # -- forward --------------------------------------------------------------------------
    def _input(self, f: Any) -> tuple[torch.Tensor, bool]:
        if not isinstance(f, torch.Tensor) or not f.is_floating_point():
            raise TypeError(f"UnrolledPrimalDual: f must be a floating torch.Tensor, got "
                            f"{type(f).__name__}{'' if not isinstance(f, torch.Tensor) else ' of dtype ' + str(f.dtype)}")
        if f.ndim == 4 and f.shape[1] == 1:
            return f[:, 0], True
        if f.ndim != 3 or min(f.shape) < 1:
            raise ValueError(f"UnrolledPrimalDual: f must have shape (B, H, W) or (B, 1, H, W), "
                             f"got {tuple(f.shape)}")
        return f, False

    def forward(self, f: torch.Tensor, weights: torch.Tensor | None = None,
                guide: torch.Tensor | None = None, *, n_iter: int | None = None,
                return_state: bool = False):
        r"""Run the K iterations on the estimate :math:`f_d`.

        .. math:: u^{(K)} = \mathcal P^{(K)}(f_d; W, \lambda, \sigma, \tau, \theta)

        Parameters
        ----------
        f : Tensor, shape ``(B, H, W)`` or ``(B, 1, H, W)``
            The network's high-resolution estimate :math:`f_d`.
        weights : Tensor, optional
            :math:`W \in [0, 1]`: ``(B, |N|, H, W)`` for the non-local models (e.g.
            :func:`~thesislib.variational.nonlocal_grad.nonlocal_weights` of a network
            output), ``(B, H, W)`` for the local ones; None means 1.
        guide : Tensor, optional
            Guidance image of the size of ``f``; the weights are computed from it.
        n_iter : int, optional
            Override :math:`K` for this call (e.g. to run to convergence).
        return_state : bool
            Also return the final ``(x, x_bar, y)``.

        Returns
        -------
        Tensor, shape of ``f`` (and the state if asked)

        Raises
        ------
        TypeError
            If ``f`` is not a floating tensor.
        ValueError
            If ``f`` has the wrong shape, ``weights`` do not match or leave [0, 1], ``guide``
            has another size than ``f``, or ``n_iter < 1``.

        Thesis: §3.3.2, Eq. (3.26), Fig. 3.2
        """
        K = self.n_iter if n_iter is None else n_iter
        if isinstance(K, bool) or not isinstance(K, int) or K < 1:
            raise ValueError(f"UnrolledPrimalDual: n_iter must be an int >= 1, got {K!r}")
        if self.nonlocal_ and not return_state:
            f3, chan = self._input(f)
            u, = self._nonlocal_stack(f3, self._weights(f3, weights, guide), (K,))
            return u.unsqueeze(1) if chan else u
        (u, state), = self._run(f, weights, guide, (K,), return_state).values()
        return (u, state) if return_state else u

    def _nonlocal_stack(self, f: torch.Tensor, w: torch.Tensor | None, ks: tuple) -> tuple:
        r"""NLTV/NLHuber: :math:`u^{(k)}, k \in` ``ks`` (ascending) of one run, one autograd node
        (:class:`_UnrolledNL`).

        The same iterations as :meth:`_run` (each one :func:`algorithms.primal_dual_step`),
        with :math:`K = (W \odot M) \odot D` (:func:`_shift_diff`) instead of per-edge slices
        and a hand-written backward instead of autograd's graph of ~20 nodes per iteration.
        """
        prm = self.params(f.dtype)
        B, H, W = f.shape
        mask = _edge_mask(self.n, H, W, f.dtype, f.device)
        we = mask if w is None else w * mask
        we = torch.broadcast_to(we, (B, mask.shape[1], H, W))
        args = (f, we, prm.lam, prm.sigma, prm.tau, prm.theta)
        if torch.is_grad_enabled() and any(a.requires_grad for a in args):
            return _UnrolledNL.apply(*args, self.n, self.eps, ks)
        with torch.no_grad():
            return tuple(_nl_iterations(*args, self.n, self.eps, ks, keep=False)[0])

    def _run(self, f, weights, guide, ks, keep_state: bool = False) -> dict:
        """Iterate to ``max(ks)``; ``{k: (u^(k), state or None)}`` for every ``k`` in ``ks``."""
        f3, chan = self._input(f)
        ops = self.operators(f3, self._weights(f3, weights, guide))
        x, x_bar, y = ops.x0, ops.x0, ops.y0
        prm = ops.params
        out = {}
        for i in range(1, max(ks) + 1):
            x, x_bar, y = algorithms.primal_dual_step(
                x, x_bar, y, K=ops.K, K_adjoint=ops.K_adjoint, prox_dual=ops.prox_dual,
                prox_primal=ops.prox_primal, tau=prm.tau, sigma=prm.sigma, theta=prm.theta)
            if i in ks:
                u = x[:, 0] if self.model == "tgv" else x
                out[i] = (u.unsqueeze(1) if chan else u, (x, x_bar, y) if keep_state else None)
        return out

    def trajectory(self, f: torch.Tensor, weights: torch.Tensor | None = None,
                   guide: torch.Tensor | None = None, *, ks=(10, 20, 30, 100)) -> dict:
        r"""The iterates :math:`u^{(k)}` for several K in one run (Table 3.3's columns).

        .. math:: \{u^{(k)} = \mathcal P^{(k)}(f_d; W) : k \in \mathcal K\}, \qquad
                  u^{(k)} = \text{forward}(f_d, n\_iter=k)

        One run of :math:`\max\mathcal K` iterations gives every column, since iteration
        :math:`k` does not depend on how many follow.

        Parameters
        ----------
        f, weights, guide : Tensor
            As for :meth:`forward`.
        ks : sequence of int
            The iteration counts :math:`\mathcal K` (each >= 1).

        Returns
        -------
        dict
            ``{k: u^(k)}``, each of the shape of ``f``.

        Raises
        ------
        ValueError
            If ``ks`` is empty or holds a count < 1; as :meth:`forward`.

        Thesis: §3.4.3, Table 3.3 (K = 10, 20, 30, 100)
        """
        given = list(ks) if isinstance(ks, (list, tuple, range, set)) else [ks]
        ok = all(isinstance(k, int) and not isinstance(k, bool) and k >= 1 for k in given)
        if not given or not ok:
            raise ValueError(f"UnrolledPrimalDual.trajectory: ks must be iteration counts "
                             f">= 1, got {ks!r}")
        if self.nonlocal_:  # the same node as forward, so that the columns equal forward's
            f3, chan = self._input(f)
            ks_ = tuple(sorted(set(given)))
            us = self._nonlocal_stack(f3, self._weights(f3, weights, guide), ks_)
            return {k: u.unsqueeze(1) if chan else u for k, u in zip(ks_, us)}
        return {k: u for k, (u, _) in self._run(f, weights, guide, set(given)).items()}

    def energy(self, u: torch.Tensor, f: torch.Tensor, weights: torch.Tensor | None = None,
               v: torch.Tensor | None = None) -> torch.Tensor:
        r"""Primal energy of the model (Eq. 3.43–3.47) at :math:`u` (and :math:`v` for TGV).

        .. math:: E(u) = g(Ku) + \frac\lambda2\|u - f\|_2^2

        Parameters
        ----------
        u, f : Tensor, shape ``(B, H, W)`` or ``(B, 1, H, W)``
            Candidate and input.
        weights : Tensor, optional
            As for :meth:`forward`.
        v : Tensor, shape ``(B, 2, H, W)``, optional
            TGV's auxiliary field (zeros if omitted).

        Returns
        -------
        Tensor, shape ``(B,)``
            One energy per image.

        Thesis: §3.4.3, Eq. (3.43)–(3.47)
        """
        u3, _ = self._input(u)
        f3, _ = self._input(f)
        w = self._weights(f3, weights, None)
        ops = self.operators(f3, w)
        prm = ops.params
        data = 0.5 * prm.lam * ((u3 - f3) ** 2).sum(dim=(-2, -1))
        if self.model == "tgv":
            v = u3.new_zeros((u3.shape[0], 2) + tuple(u3.shape[1:])) if v is None else v
            ku = ops.K(torch.cat([u3.unsqueeze(1), v], dim=1))
            reg = (prm.alpha1 * _norm(ku[:, :2]) + prm.alpha0 * _norm(ku[:, 2:]))
            return reg.sum(dim=(-2, -1)) + data
        ku = ops.K(u3)
        t = ku.abs() if self.nonlocal_ else _norm(ku)
        if self.eps > 0:
            e = self.eps
            t = torch.where(t <= e, t * t / (2 * e), t - e / 2)
        return t.flatten(1).sum(dim=1) + data
