"""TV-L1 fusion of Zach et al. with the histogram data term, solved by the primal-dual algorithm.

The fused TSDF :math:`u` minimises total variation plus a robust L1 distance to every vote, the
votes being summarised by the 10-bin histogram of :func:`thesislib.fusion.encodings.tsdf_histogram`
(Zach, "Fast and high quality fusion of depth maps", 2008):

.. math:: \\min_u E(u) = \\sum_v \\|(\\nabla u)_v\\|_2 + \\lambda \\sum_v \\sum_{k=0}^{9} h_{vk}\\,|u_v - c_k| .

It is solved in units of the truncation (:math:`\\hat u = u/\\tau \\in [-1, 1]`, bin centres
:math:`\\hat c_k = c_k / \\tau`; both terms scale by :math:`\\tau`, so the minimiser and :math:`\\lambda`
are unchanged) with Algorithm 6 of chapter 2, one :func:`thesislib.convex.algorithms.primal_dual_step`
per iteration, :math:`K = \\nabla` (3-D forward differences, Neumann boundary,
:func:`thesislib.imaging.grad`), :math:`K^* = -\\operatorname{div}`:

* dual step: projection onto the unit :math:`\\ell_2` balls (:func:`thesislib.convex.prox.project_l2_balls`),
  the prox of the conjugate of :math:`\\|\\cdot\\|_{2,1}`;
* primal step: the prox of the weighted L1 sum, :func:`prox_histogram_l1` (exact, in closed form);
* step sizes :math:`\\tau_p = \\sigma_d = \\sqrt{0.99/12}` = 0.287, i.e.
  :func:`~thesislib.convex.algorithms.primal_dual_step_sizes` with the exact bound
  :math:`\\|\\nabla\\|^2 \\le 12` of :func:`thesislib.imaging.grad_norm_sq_bound` (3-D) and ratio 1:
  in normalised units the primal variable lives in :math:`[-1, 1]` and the dual one in unit balls,
  so neither needs a larger step. This is the largest balanced choice the condition
  :math:`\\sigma\\tau\\|K\\|^2 < 1` allows (Zach's GPU code uses the same bound with its own ratio);
  :math:`\\theta = 1`; 700 iterations by default as the thesis's runtime experiment.

Voxels without votes have no data term; TV fills them in from their neighbours. The iteration
starts at the VolFus TSDF (:math:`-1` where unobserved).

Thesis: §4.4.4.4 (TV-L1 [268], 700 iterations); §2.2.2.2, Algorithm 6
"""
from __future__ import annotations

import math

import torch

from thesislib import imaging
from thesislib.convex import prox as _prox
from thesislib.convex.algorithms import primal_dual_step, primal_dual_step_sizes
from thesislib.fusion import encodings as _enc
from thesislib.fusion import grid as _grid

__all__ = ["STEP", "DEFAULT_LAMBDA", "prox_histogram_l1", "tvl1_energy", "tvl1_dual_bound",
           "tvl1_histogram", "tvl1"]

#: Primal and dual step :math:`\tau = \sigma`, from :math:`\|\nabla\|^2 \le 12` (3-D).
STEP = primal_dual_step_sizes(math.sqrt(imaging.grad_norm_sq_bound(3)))[0]

#: Data weight :math:`\lambda` per resolution, chosen by grid search on validation shapes (MAE,
#: 4 views, sigma 0.02; data/results/fusion/baselines.json: 1.0 at 32^3, 2.0 at 64^3), i.e.
#: :math:`\lambda = R / 32` (used for other resolutions too).
DEFAULT_LAMBDA = {32: 1.0, 64: 2.0}


def _check_hist(hist, centers) -> tuple[torch.Tensor, torch.Tensor]:
    h = torch.as_tensor(hist, dtype=torch.float64)
    c = torch.as_tensor(centers, dtype=torch.float64)
    if c.dim() != 1 or c.numel() < 1 or h.dim() < 2 or h.shape[0] != c.numel():
        raise ValueError(f"hist: needs shape (K, ...) with K = len(centers) = {c.numel()}, got {tuple(h.shape)}")
    if not (torch.isfinite(h).all() and torch.isfinite(c).all()):
        raise ValueError("hist, centers: contain NaN or inf")
    if (h < 0).any():
        raise ValueError("hist: needs non-negative votes")
    if c.numel() > 1 and not (c[1:] > c[:-1]).all():
        raise ValueError(f"centers: need strictly increasing bin centres, got {c.tolist()}")
    return h, c


def prox_histogram_l1(v, step: float, hist, centers, lam: float = 1.0) -> torch.Tensor:
    """Proximal map of the histogram L1 data term, exact and vectorised.

    .. math:: \\operatorname{prox}_{\\tau h}(v) = \\arg\\min_u \\frac{(u - v)^2}{2\\tau}
              + \\lambda \\sum_k h_k |u - c_k| = \\min(p_0, c_1) + \\sum_{k=1}^{K}
              \\bigl(\\operatorname{clip}(p_k, c_k, c_{k+1}) - c_k\\bigr)

    with sorted centres :math:`c_1 < \\dots < c_K` (:math:`c_{K+1} = +\\infty`),
    :math:`W_k = \\tau\\lambda h_k`, :math:`S_k = \\sum_{j \\le k} W_j` and
    :math:`p_k = v - 2 S_k + S_K`, the stationary point on the interval :math:`(c_k, c_{k+1})`.
    Since :math:`p_k` decreases with :math:`k`, the clipped candidates telescope to the unique
    zero of the monotone subdifferential (the weighted generalisation of the median formula of
    Li and Osher).

    Parameters
    ----------
    v : Tensor, shape (...)
        Point :math:`v`.
    step : float
        :math:`\\tau > 0`.
    hist : Tensor, shape (K, ...)
        Weights :math:`h_k \\ge 0` per element of ``v``.
    centers : Tensor, shape (K,)
        Increasing :math:`c_k`.
    lam : float
        :math:`\\lambda \\ge 0`.

    Returns
    -------
    Tensor float64, shape of ``v``

    Raises
    ------
    ValueError
        On shape mismatches, negative weights or unsorted centres.

    Thesis: §2.2.1.6 (proximal operators), §4.4.4.4 (TV-L1 [268] data term)
    """
    h, c = _check_hist(hist, centers)
    v = torch.as_tensor(v, dtype=torch.float64)
    if tuple(h.shape[1:]) != tuple(v.shape):
        raise ValueError(f"hist: needs shape (K, *v.shape) = {(c.numel(),) + tuple(v.shape)}, got {tuple(h.shape)}")
    if not (step > 0 and lam >= 0):
        raise ValueError(f"step, lam: need step > 0 and lam >= 0, got {step!r}, {lam!r}")
    return _prox_hist(v, step * lam * h, c)


def _prox_hist(v: torch.Tensor, w: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """Unchecked :func:`prox_histogram_l1` with the weights ``w = step * lam * hist``."""
    return _HistProx(w, c)(v)


class _HistProx:
    """:func:`prox_histogram_l1` with the weights fixed: the offsets :math:`S_K - 2S_k` precomputed."""

    def __init__(self, w: torch.Tensor, c: torch.Tensor):
        cshape = (-1,) + (1,) * (w.dim() - 1)
        cum = torch.cumsum(w, dim=0)
        self.total = cum[-1]
        self.offset = self.total[None] - 2 * cum          # p_k - v, k = 1..K
        self.lo = c.reshape(cshape).to(w.dtype)
        self.hi = torch.cat([c[1:], c.new_tensor([math.inf])]).reshape(cshape).to(w.dtype)
        self.c0 = c[0].to(w.dtype)
        self.shift = float(c[:].sum())                       # sum_k c_k, subtracted once

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        p = self.offset + v[None]
        p = torch.maximum(p, self.lo, out=p)
        p = torch.minimum(p, self.hi, out=p)
        return torch.clamp(v + self.total, max=self.c0) + p.sum(dim=0) - self.shift


def tvl1_energy(u, hist, centers, lam: float) -> float:
    """Primal energy of TV-L1 fusion.

    .. math:: E(u) = \\sum_v \\|(\\nabla u)_v\\|_2 + \\lambda \\sum_v \\sum_k h_{vk} |u_v - c_k|

    Parameters
    ----------
    u : Tensor, shape (D, H, W)
    hist : Tensor, shape (K, D, H, W)
    centers : Tensor, shape (K,)
    lam : float
        :math:`\\lambda`.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        On shape mismatches.

    Thesis: §4.4.4.4 (TV-L1 [268])
    """
    h, c = _check_hist(hist, centers)
    u = torch.as_tensor(u, dtype=torch.float64)
    if tuple(h.shape[1:]) != tuple(u.shape) or u.dim() != 3:
        raise ValueError(f"u: needs shape (D, H, W) = hist.shape[1:], got {tuple(u.shape)}")
    tv = imaging.grad(u, ndim=3).pow(2).sum(0).sqrt().sum()
    data = (h * (u[None] - c.reshape(-1, 1, 1, 1)).abs()).sum()
    return float(tv + lam * data)


def tvl1_dual_bound(p, hist, centers, lam: float) -> float:
    """A lower bound of :math:`\\min E` from any dual field (weak duality), made feasible by scaling.

    .. math:: D(p) = -\\sum_v h_v^*\\bigl((\\operatorname{div} p)_v\\bigr), \\quad
              h_v^*(w) = \\max_k \\Bigl(w c_k - \\lambda \\sum_j h_{vj} |c_k - c_j|\\Bigr)
              \\text{ for } |w| \\le \\lambda \\textstyle\\sum_j h_{vj},

    evaluated at :math:`\\alpha p` with the largest :math:`\\alpha \\in [0, 1]` that keeps
    :math:`\\|p_v\\| \\le 1` and :math:`|(\\operatorname{div}\\,\\alpha p)_v| \\le \\lambda H_v`, so
    :math:`D(\\alpha p) \\le \\min_u E(u) \\le E(u)` for every :math:`u`.

    Parameters
    ----------
    p : Tensor, shape (3, D, H, W)
        Dual field (e.g. the solver's final iterate).
    hist : Tensor, shape (K, D, H, W)
    centers : Tensor, shape (K,)
    lam : float
        :math:`\\lambda`.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        On shape mismatches.

    Thesis: §2.2.2.2, Eq. (2.75) (dual problem, primal-dual gap)
    """
    h, c = _check_hist(hist, centers)
    p = torch.as_tensor(p, dtype=torch.float64)
    if tuple(p.shape) != (3,) + tuple(h.shape[1:]):
        raise ValueError(f"p: needs shape (3, D, H, W) = (3, *hist.shape[1:]), got {tuple(p.shape)}")
    p = _prox.project_l2_balls(p, 1.0, axis=0)
    w = imaging.div(p, ndim=3)
    cap = lam * h.sum(0)
    excess = w.abs() / cap.clamp(min=1e-300)
    alpha = min(1.0, float(1.0 / excess.max())) if float(excess.max()) > 0 else 1.0
    w = alpha * w
    cost = lam * (h[None] * (c.reshape(-1, 1, 1, 1, 1) - c.reshape(1, -1, 1, 1, 1)).abs()).sum(1)
    hstar = (w[None] * c.reshape(-1, 1, 1, 1) - cost).max(dim=0).values
    return float(-hstar.sum())


def tvl1_histogram(hist, centers, lam: float = 1.0, n_iter: int = 700, u0=None,
                   return_dual: bool = False, dtype: torch.dtype = torch.float32):
    """Minimise the TV-L1 histogram energy by primal-dual iterations (Algorithm 6).

    .. math:: y^{(i+1)} = \\Pi_{\\|\\cdot\\| \\le 1}\\bigl(y^{(i)} + \\sigma \\nabla \\bar u^{(i)}\\bigr),
              \\quad u^{(i+1)} = \\operatorname{prox}_{\\tau h}\\bigl(u^{(i)} + \\tau \\operatorname{div} y^{(i+1)}\\bigr),
              \\quad \\bar u^{(i+1)} = 2u^{(i+1)} - u^{(i)}

    with :math:`\\tau = \\sigma =` :data:`STEP`.

    Parameters
    ----------
    hist : Tensor, shape (K, D, H, W)
        Votes :math:`h_{vk}`.
    centers : Tensor, shape (K,)
        Bin centres :math:`c_k` (any unit; the result is in the same unit).
    lam : float
        :math:`\\lambda > 0`.
    n_iter : int
        Iterations (the thesis: 700).
    u0 : Tensor, shape (D, H, W), optional
        Start (default: the weighted mean of the votes, :math:`c_0` where there are none).
    return_dual : bool
        Also return the dual field :math:`y` (3, D, H, W).
    dtype : torch.dtype
        Arithmetic of the iterations (float32 by default: twice as fast; float64 for tests).

    Returns
    -------
    Tensor float64, shape (D, H, W)  (and the dual field if ``return_dual``)

    Raises
    ------
    ValueError
        On shape mismatches, ``lam <= 0`` or ``n_iter < 0``.

    Thesis: §4.4.4.4 (TV-L1 [268]); §2.2.2.2, Algorithm 6
    """
    h, c = _check_hist(hist, centers)
    if h.dim() != 4:
        raise ValueError(f"hist: needs shape (K, D, H, W), got {tuple(h.shape)}")
    if not (isinstance(lam, (int, float)) and lam > 0 and math.isfinite(lam)):
        raise ValueError(f"lam: needs a finite weight > 0, got {lam!r}")
    if isinstance(n_iter, bool) or not isinstance(n_iter, int) or n_iter < 0:
        raise ValueError(f"n_iter: needs an integer >= 0, got {n_iter!r}")
    scale = float(c.abs().max()) or 1.0
    cn = c / scale
    total = h.sum(0)
    if u0 is None:
        mean = (h * cn.reshape(-1, 1, 1, 1)).sum(0) / total.clamp(min=1e-300)
        u = torch.where(total > 0, mean, cn[0].expand_as(total)).clone()
    else:
        u = torch.as_tensor(u0, dtype=torch.float64) / scale
        if tuple(u.shape) != tuple(h.shape[1:]):
            raise ValueError(f"u0: needs shape {tuple(h.shape[1:])}, got {tuple(u.shape)}")
    prox_data = _HistProx((STEP * lam * h).to(dtype), cn.to(dtype))
    u = u.to(dtype)
    y = torch.zeros((3,) + tuple(u.shape), dtype=dtype)
    ubar = u
    for _ in range(n_iter):
        u, ubar, y = primal_dual_step(
            u, ubar, y,
            K=lambda x: imaging.grad(x, ndim=3),
            K_adjoint=lambda q: -imaging.div(q, ndim=3),
            prox_dual=lambda q, s: _prox.project_l2_balls(q, 1.0, axis=0),
            prox_primal=lambda x, t: prox_data(x),
            tau=STEP, sigma=STEP, theta=1.0)
    u = u.to(torch.float64)
    y = y.to(torch.float64)
    return (u * scale, y) if return_dual else u * scale


def tvl1(depths, cameras, resolution: int, lam: float | None = None, n_iter: int = 700) -> torch.Tensor:
    """TV-L1 fusion of depth maps: histogram of votes, then :func:`tvl1_histogram` from VolFus.

    .. math:: u^\\star = \\arg\\min_u \\sum_v \\|(\\nabla u)_v\\|_2 + \\lambda \\sum_v \\sum_k h_{vk}\\,|u_v - c_k|

    Parameters
    ----------
    depths : ndarray or Tensor, shape (V, H, W)
        z-depth maps in metres (0 = no surface).
    cameras : sequence of Camera
        One per map.
    resolution : int
        :math:`R`.
    lam : float, optional
        :math:`\\lambda`; default :math:`R/32` (:data:`DEFAULT_LAMBDA`, tuned on validation shapes).
    n_iter : int
        Primal-dual iterations.

    Returns
    -------
    Tensor float64, shape (R, R, R)
        TSDF in metres, in :math:`[-\\tau, \\tau]`.

    Raises
    ------
    ValueError
        As :func:`thesislib.fusion.encodings.check_depths`; ``lam``, ``n_iter`` as :func:`tvl1_histogram`.

    Thesis: §4.4.4.4 (TV-L1 fusion of Zach et al. [268])
    """
    r = _grid.check_resolution(resolution)
    if lam is None:
        lam = DEFAULT_LAMBDA.get(r, r / 32.0)
    hist = _enc.tsdf_histogram(depths, cameras, r).to(torch.float64)
    u0, _ = _enc.tsdf(depths, cameras, r)
    return tvl1_histogram(hist, _enc.histogram_centers(r), lam, n_iter, u0=u0)
