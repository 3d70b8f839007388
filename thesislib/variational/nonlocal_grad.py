r"""The generalized (non-local) gradient :math:`\nabla_{\mathcal N}` of thesis §3.3.2 (Eq. 3.32).

Conventions (written once, here)
--------------------------------
* **Offsets** :math:`n_k = (\Delta y, \Delta x)` in array order (row, column), like the
  components of :func:`thesislib.imaging.grad`.  The neighbourhood of extent ``n`` (odd,
  3, 5, 7, 9 in the thesis) holds the edges of the ``n × n`` patch that lie in **one
  half-plane**, so that every pair of pixels is counted once (Fig. 3.3):
  :math:`\Delta y > 0`, or :math:`\Delta y = 0` and :math:`\Delta x > 0`, with
  :math:`|\Delta y|, |\Delta x| \le (n-1)/2`.  That is :math:`(n^2 - 1)/2` edges: 4, 12, 24, 40.
  For ``n = 3`` the order is :math:`(0,1), (1,-1), (1,0), (1,1)` — the thesis's
  :math:`\mathcal N = \{(1,0), (-1,1), (0,1), (1,1)\}` written as :math:`(x, y)` (Fig. 3.3b).
  (The original code, griegler/primal-dual-networks, uses the mirrored half-plane
  :math:`\Delta y \le 0`; the operator differs only by the sign and position of each edge.)
* **Boundary**: :math:`(\nabla_{\mathcal N} u)_k[\mathbf i] = u[\mathbf i + n_k] - u[\mathbf i]`
  where :math:`\mathbf i + n_k` lies in the image and 0 elsewhere — the Neumann rule of
  :func:`thesislib.imaging.grad`, which is :math:`\nabla_{\mathcal N}` for
  :math:`\mathcal N = \{(1, 0), (0, 1)\}`.
* **Shapes**: the last two axes are the grid, all leading axes are batch axes; the edge axis is
  inserted before the grid: ``(*batch, H, W) -> (*batch, |N|, H, W)``.
* **Norm**: :math:`\|\nabla_{\mathcal N}\|^2 \le \max_\omega \sum_k 2(1 - \cos\omega\cdot n_k)`
  (the Fourier symbol on the infinite grid bounds every finite grid);
  :func:`nonlocal_grad_norm_sq_bound` evaluates it with a rigorous margin: 12, 31.3, 60.5, 99.5
  (+ < 1) for n = 3, 5, 7, 9, well below the crude :math:`4|\mathcal N|`.

The torch path is one autograd Function per operator whose backward is the other operator
(both are linear), so a stack of unrolled iterations stores no per-edge graph and supports
double backward; the loops over the edges write into one pre-allocated output.
"""
from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from thesislib import _array as B

__all__ = ["half_plane_offsets", "nonlocal_grad", "nonlocal_grad_adjoint",
           "nonlocal_grad_norm_sq_bound", "nonlocal_weights", "guide_weights"]

Array = Any


def _check_n(n: Any, func: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 3 or n % 2 == 0:
        raise ValueError(f"{func}: n (the neighbourhood extent) must be an odd int >= 3 "
                         f"(3, 5, 7, 9 in the thesis), got {n!r}")
    return int(n)


@functools.lru_cache(maxsize=None)
def _offsets(n: int) -> tuple[tuple[int, int], ...]:
    r = (n - 1) // 2
    return tuple((dy, dx) for dy in range(0, r + 1) for dx in range(-r, r + 1)
                 if dy > 0 or dx > 0)


def half_plane_offsets(n: int) -> tuple[tuple[int, int], ...]:
    r"""The edge set :math:`\mathcal N` of the ``n × n`` half-plane neighbourhood (Fig. 3.3).

    .. math:: \mathcal N_n = \{(\Delta y, \Delta x) : |\Delta y|, |\Delta x| \le \tfrac{n-1}2,\;
              \Delta y > 0 \;\text{or}\; (\Delta y = 0, \Delta x > 0)\}, \qquad
              |\mathcal N_n| = \frac{n^2 - 1}{2}

    Parameters
    ----------
    n : int
        Odd extent of the patch, :math:`n \ge 3` (3, 5, 7, 9 in the thesis).

    Returns
    -------
    tuple of (dy, dx)
        Offsets in array order, rows first; for ``n = 3``: ``(0,1), (1,-1), (1,0), (1,1)``.

    Raises
    ------
    ValueError
        If ``n`` is not an odd integer ``>= 3``.

    Thesis: §3.3.2, Eq. (3.32), Fig. 3.3
    """
    return _offsets(_check_n(n, "half_plane_offsets"))


def _regions(dy: int, dx: int, H: int, W: int):
    """Slices (source i, target i + n) of the pixels whose neighbour at (dy, dx) is inside.

    None if there is no such pixel (an offset at least as long as the image side).
    """
    if abs(dy) >= H or abs(dx) >= W:
        return None
    ys, yt = slice(max(0, -dy), min(H, H - dy)), slice(max(0, dy), min(H, H + dy))
    xs, xt = slice(max(0, -dx), min(W, W - dx)), slice(max(0, dx), min(W, W + dx))
    return (ys, xs), (yt, xt)


def _grad_impl(u: Array, offsets, out: Array | None = None) -> Array:
    H, W = u.shape[-2:]
    lead = tuple(u.shape[:-2])
    if out is None:  # uninitialised: only the boundary strips are zeroed below
        out = (u.new_empty(lead + (len(offsets), H, W)) if B.is_torch(u)
               else np.empty(lead + (len(offsets), H, W), dtype=u.dtype))
    for k, (dy, dx) in enumerate(offsets):
        reg = _regions(dy, dx, H, W)
        if reg is None:
            out[..., k, :, :] = 0
            continue
        (ys, xs), (yt, xt) = reg
        out[..., k, :ys.start, :] = 0  # edges whose neighbour lies outside: 0
        out[..., k, ys.stop:, :] = 0
        out[..., k, ys, :xs.start] = 0
        out[..., k, ys, xs.stop:] = 0
        dst = out[..., k, ys, xs]
        if B.is_torch(u):
            B.torch_module(u).sub(u[..., yt, xt], u[..., ys, xs], out=dst)
        else:
            np.subtract(u[..., yt, xt], u[..., ys, xs], out=dst)
    return out


def _adjoint_impl(p: Array, offsets) -> Array:
    H, W = p.shape[-2:]
    shape = tuple(p.shape[:-3]) + (H, W)
    a = p.new_zeros(shape) if B.is_torch(p) else np.zeros(shape, dtype=p.dtype)
    for k, (dy, dx) in enumerate(offsets):
        reg = _regions(dy, dx, H, W)
        if reg is None:
            continue
        (ys, xs), (yt, xt) = reg
        pk = p[..., k, ys, xs]
        a[..., ys, xs] -= pk
        a[..., yt, xt] += pk
    return a


_FUNCTIONS: dict = {}


def _torch_functions():
    """The two autograd Functions (built once, on first torch use)."""
    if _FUNCTIONS:
        return _FUNCTIONS["grad"], _FUNCTIONS["adjoint"]
    import torch

    class _NLGrad(torch.autograd.Function):
        @staticmethod
        def forward(ctx, u, offsets):
            ctx.offsets = offsets
            return _grad_impl(u.detach(), offsets)

        @staticmethod
        def backward(ctx, g):
            return _NLGradT.apply(g, ctx.offsets), None

    class _NLGradT(torch.autograd.Function):
        @staticmethod
        def forward(ctx, p, offsets):
            ctx.offsets = offsets
            return _adjoint_impl(p.detach(), offsets)

        @staticmethod
        def backward(ctx, g):
            return _NLGrad.apply(g, ctx.offsets), None

    _FUNCTIONS.update(grad=_NLGrad, adjoint=_NLGradT)
    return _NLGrad, _NLGradT


def _check_field(x: Any, name: str, func: str, min_ndim: int) -> Array:
    x = B.as_float(x, name, func)
    if x.ndim < min_ndim or min(x.shape[-2:]) < 1:
        raise ValueError(f"{func}: {name} must have at least {min_ndim} axes "
                         f"({'(*batch, |N|, H, W)' if min_ndim == 3 else '(*batch, H, W)'}) "
                         f"with a non-empty grid, got shape {tuple(x.shape)}")
    return x


def nonlocal_grad(u: Array, n: int) -> Array:
    r"""Generalized gradient :math:`\nabla_{\mathcal N} u` on the half-plane neighbourhood (Eq. 3.32).

    .. math:: (\nabla_{\mathcal N} u)_k[\mathbf i] = \begin{cases}
              u[\mathbf i + n_k] - u[\mathbf i] & \mathbf i + n_k \in \Omega \\
              0 & \text{else} \end{cases}, \qquad n_k \in \mathcal N_n

    Parameters
    ----------
    u : numpy.ndarray or torch.Tensor, shape ``(*batch, H, W)``
        Image or depth map :math:`u` (a batch of them).
    n : int
        Neighbourhood extent (odd, :math:`\ge 3`), see :func:`half_plane_offsets`.

    Returns
    -------
    numpy.ndarray or torch.Tensor, shape ``(*batch, |N|, H, W)``
        Differentiable in torch (backward :func:`nonlocal_grad_adjoint`).

    Raises
    ------
    TypeError
        If ``u`` is not real numeric.
    ValueError
        If ``u`` has fewer than two axes or ``n`` is invalid.

    Thesis: §3.3.2, Eq. (3.32), Fig. 3.3
    """
    offsets = _offsets(_check_n(n, "nonlocal_grad"))
    u = _check_field(u, "u", "nonlocal_grad", 2)
    if B.is_torch(u):
        return _torch_functions()[0].apply(u, offsets)
    return _grad_impl(u, offsets)


def nonlocal_grad_adjoint(p: Array, n: int) -> Array:
    r"""Adjoint :math:`\nabla_{\mathcal N}^T p` of the generalized gradient.

    .. math:: (\nabla_{\mathcal N}^T p)[\mathbf i] = \sum_k \Big(
              p_k[\mathbf i - n_k]\,[\mathbf i - n_k \in \Omega]
              - p_k[\mathbf i]\,[\mathbf i + n_k \in \Omega]\Big), \qquad
              \langle \nabla_{\mathcal N} u, p\rangle = \langle u, \nabla_{\mathcal N}^T p\rangle

    Entries of :math:`p_k` at pixels whose neighbour is outside are ignored (they multiply a
    zero difference), so the identity holds for every :math:`p`.  For the local neighbourhood
    this is :math:`-\operatorname{div}` of :mod:`thesislib.imaging`.

    Parameters
    ----------
    p : numpy.ndarray or torch.Tensor, shape ``(*batch, |N|, H, W)``
        Edge field (e.g. the dual variable).
    n : int
        Neighbourhood extent, as for :func:`nonlocal_grad`.

    Returns
    -------
    numpy.ndarray or torch.Tensor, shape ``(*batch, H, W)``

    Raises
    ------
    TypeError
        If ``p`` is not real numeric.
    ValueError
        If the edge axis does not have :math:`|\mathcal N_n|` entries.

    Thesis: §3.3.2, Eq. (3.32), (3.36)
    """
    offsets = _offsets(_check_n(n, "nonlocal_grad_adjoint"))
    p = _check_field(p, "p", "nonlocal_grad_adjoint", 3)
    if p.shape[-3] != len(offsets):
        raise ValueError(f"nonlocal_grad_adjoint: p must have |N| = {len(offsets)} edges on "
                         f"axis -3 for n = {n}, got shape {tuple(p.shape)}")
    if B.is_torch(p):
        return _torch_functions()[1].apply(p, offsets)
    return _adjoint_impl(p, offsets)


@functools.lru_cache(maxsize=None)
def _norm_sq_bound(n: int, m: int = 512) -> float:
    offsets = np.asarray(_offsets(n), dtype=float)
    w = np.arange(m) * (2 * math.pi / m)
    wy, wx = np.meshgrid(w, w, indexing="ij")
    symbol = np.zeros_like(wy)
    for dy, dx in offsets:
        symbol += 2.0 * (1.0 - np.cos(wy * dy + wx * dx))
    # every ω is within h/√2 of a grid point and |∇symbol| <= Σ_k 2‖n_k‖
    lip = float(np.sum(2.0 * np.hypot(offsets[:, 0], offsets[:, 1])))
    return float(symbol.max()) + lip * (2 * math.pi / m) / math.sqrt(2.0)


def nonlocal_grad_norm_sq_bound(n: int) -> float:
    r"""Upper bound on :math:`\|\nabla_{\mathcal N}\|^2` for every image size.

    .. math:: \|\nabla_{\mathcal N}\|^2 \le \max_{\omega \in [0, 2\pi)^2}
              \sum_{n_k \in \mathcal N} 2\big(1 - \cos(\omega\cdot n_k)\big)
              \;\le\; 4|\mathcal N|

    (zero-extension embeds any finite grid into the infinite one, where the operator is a
    convolution with that symbol).  The maximum is taken on a 512² grid of frequencies plus
    the symbol's Lipschitz constant times the grid's covering radius, so the value is a bound,
    not an estimate.  Used for the step-size condition :math:`\sigma\tau\|K\|^2 < 1`.

    Parameters
    ----------
    n : int
        Neighbourhood extent (odd, :math:`\ge 3`).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If ``n`` is invalid.

    Thesis: §3.3.2, Eq. (3.36) with the condition of Algorithm 6
    """
    return _norm_sq_bound(_check_n(n, "nonlocal_grad_norm_sq_bound"))


def nonlocal_weights(r: Array, n: int, *, sigma_c: float, sigma_d: float | None = None,
                     normalize: bool = True) -> Array:
    r"""Regularization weights :math:`W` from per-edge features (Eq. 3.30–3.31).

    .. math:: w_k[\mathbf i] = \frac{1}{Z[\mathbf i]}
              \exp\Big(-\frac{|r_k[\mathbf i]|}{\sigma_c}\Big)
              \exp\Big(-\frac{\|n_k\|_2}{\sigma_d}\Big), \qquad
              Z[\mathbf i] = \sum_k \exp(\dots)\;\text{(normalize)}\;\text{or}\; 1

    With ``normalize`` the weights at each pixel sum to 1 over the edges (the partition
    function of Eq. 3.30; a softmax over the edges, as in the original code, which uses
    :math:`r` = a |N|-channel network output and no proximity term, ``sigma_d=None``).
    Either way :math:`0 < w \le 1`, the range the unrolled layers require.

    Parameters
    ----------
    r : numpy.ndarray or torch.Tensor, shape ``(*batch, |N|, H, W)``
        Edge features :math:`f_r`: a network output, or :math:`\nabla_{\mathcal N} g` of a
        guidance image (:func:`guide_weights`).
    n : int
        Neighbourhood extent.
    sigma_c : float
        :math:`\sigma_c > 0`, the influence of the features.
    sigma_d : float, optional
        :math:`\sigma_d > 0`, the proximity decay; None leaves it out.
    normalize : bool
        Divide by the partition function :math:`Z`.

    Returns
    -------
    numpy.ndarray or torch.Tensor, shape of ``r``

    Raises
    ------
    ValueError
        If ``sigma_c``/``sigma_d`` is not positive or ``r`` has the wrong number of edges.

    Thesis: §3.3.2, Eq. (3.30)–(3.31)
    """
    func = "nonlocal_weights"
    offsets = _offsets(_check_n(n, func))
    r = _check_field(r, "r", func, 3)
    if r.shape[-3] != len(offsets):
        raise ValueError(f"{func}: r must have |N| = {len(offsets)} edges on axis -3 for "
                         f"n = {n}, got shape {tuple(r.shape)}")
    sc = B.check_scalar(sigma_c, "sigma_c", func, positive=True)
    dist = np.hypot(*np.asarray(offsets, dtype=float).T)
    logit_d = (np.zeros_like(dist) if sigma_d is None
               else -dist / B.check_scalar(sigma_d, "sigma_d", func, positive=True))
    logit_d = B.like(logit_d.reshape(-1, 1, 1), r)
    logits = -B.abs_(r) / sc + logit_d
    if B.is_torch(r):
        return logits.softmax(dim=-3) if normalize else logits.exp()
    if not normalize:
        return np.exp(logits)
    e = np.exp(logits - logits.max(axis=-3, keepdims=True))
    return e / e.sum(axis=-3, keepdims=True)


def guide_weights(guide: Array, n: int, *, sigma_c: float, sigma_d: float | None = None,
                  normalize: bool = True) -> Array:
    r"""Weights :math:`W` from a guidance image: :func:`nonlocal_weights` of :math:`\nabla_{\mathcal N} g`.

    .. math:: w_k[\mathbf i] = \frac{1}{Z[\mathbf i]}
              \exp\Big(-\frac{|g[\mathbf i + n_k] - g[\mathbf i]|}{\sigma_c}\Big)
              \exp\Big(-\frac{\|n_k\|_2}{\sigma_d}\Big)

    Edges across an intensity edge of the guide get small weights, so the regularizer does
    not smooth the depth across it.

    Parameters
    ----------
    guide : numpy.ndarray or torch.Tensor, shape ``(*batch, H, W)``
        Guidance intensity image :math:`g` (at the output resolution).
    n, sigma_c, sigma_d, normalize
        As :func:`nonlocal_weights`.

    Returns
    -------
    numpy.ndarray or torch.Tensor, shape ``(*batch, |N|, H, W)``

    Raises
    ------
    ValueError
        As :func:`nonlocal_weights`.

    Thesis: §3.3.2, Eq. (3.31); §3.4.6 (guided variant)
    """
    return nonlocal_weights(nonlocal_grad(guide, n), n, sigma_c=sigma_c, sigma_d=sigma_d,
                            normalize=normalize)
