"""Checkers for the exercises of notebook 03-05 (PD-Net results, §3.4.3–3.4.5)."""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch

from thesislib.checks._core import check, check_close, passed

__all__ = ["exercise_step_sizes", "exercise_prox_lambda_derivative", "exercise_outlier_map"]


def exercise_step_sizes(step_sizes: Callable) -> None:
    """Check ``step_sizes(L2, ratio, s) -> (tau, sigma)``: the steps of Table 3.3's settings.

    .. math:: \\sigma\\tau L^2 = s, \\qquad \\sigma / \\tau = r

    For random :math:`L^2` (8, 61.5, 14.7, ...), ratios :math:`r` and safety factors
    :math:`s < 1` drawn here the answer must equal
    :func:`thesislib.convex.algorithms.primal_dual_step_sizes` (which takes :math:`L`).

    Raises
    ------
    thesislib.checks.ExerciseError
        If a step is wrong (the message says which condition fails).
    """
    from thesislib.convex.algorithms import primal_dual_step_sizes
    rng = np.random.default_rng()
    for _ in range(5):
        L2 = float(rng.uniform(4.0, 100.0))
        r = float(10.0 ** rng.uniform(-2, 2.5))
        s = float(rng.uniform(0.5, 0.999))
        got = step_sizes(L2, r, s)
        check(isinstance(got, (tuple, list)) and len(got) == 2,
              f"return (tau, sigma), got {got!r}")
        tau, sigma = (float(v) for v in got)
        check(tau > 0 and sigma > 0, f"steps must be positive, got tau={tau}, sigma={sigma}")
        check(math.isclose(sigma * tau * L2, s, rel_tol=1e-9),
              f"L^2={L2:.4g}, r={r:.4g}, s={s:.3g}: sigma*tau*L^2 = {sigma * tau * L2:.6g}, "
              f"expected s = {s:.6g}")
        check(math.isclose(sigma / tau, r, rel_tol=1e-9),
              f"L^2={L2:.4g}, r={r:.4g}: sigma/tau = {sigma / tau:.6g}, expected r = {r:.6g} "
              f"(which of the two is larger?)")
        ref_tau, ref_sigma = primal_dual_step_sizes(math.sqrt(L2), ratio=r, safety=s)
        check_close([tau, sigma], [ref_tau, ref_sigma], name="(tau, sigma)", rtol=1e-9)
    passed("step sizes from a ratio")


def exercise_prox_lambda_derivative(dprox: Callable) -> None:
    """Check ``dprox(x, f, tau, lam)``: the derivative of the primal step w.r.t. :math:`\\lambda`.

    .. math:: \\operatorname{prox}_{\\tau h}(x) = \\frac{x + \\tau\\lambda f}{1 + \\tau\\lambda},
              \\qquad \\frac{\\partial}{\\partial\\lambda} = \\frac{\\tau (f - x)}{(1 + \\tau\\lambda)^2}

    (the building block of "Var only" training: every unrolled iteration contributes one such
    term).  Random arrays and scalars drawn here; compared with torch autograd.

    Raises
    ------
    thesislib.checks.ExerciseError
        If the derivative differs.
    """
    rng = np.random.default_rng()
    for _ in range(4):
        shape = tuple(int(v) for v in rng.integers(2, 7, 2))
        x, f = rng.standard_normal(shape), rng.standard_normal(shape)
        tau, lam = float(rng.uniform(0.01, 2.0)), float(10.0 ** rng.uniform(-1, 2.5))
        lt = torch.tensor(lam, dtype=torch.float64, requires_grad=True)
        xt, ft = torch.tensor(x), torch.tensor(f)
        u = (xt + tau * lt * ft) / (1 + tau * lt)
        ref = np.array([torch.autograd.grad(u.reshape(-1)[i], lt, retain_graph=True)[0].item()
                        for i in range(u.numel())]).reshape(shape)
        got = np.asarray(dprox(x, f, tau, lam), dtype=float)
        check_close(got, ref, name=f"d prox / d lambda (tau={tau:.3g}, lambda={lam:.3g})",
                    rtol=1e-8, atol=1e-12)
    passed("derivative of the primal step w.r.t. lambda")


def exercise_outlier_map(outlier_map: Callable) -> None:
    """Check ``outlier_map(est, gt, valid, x) -> (mask, percent)`` of the error images.

    .. math:: O = \\{\\,i \\in V : |\\hat t_i - t_i| > x\\,\\}, \\qquad
              \\operatorname{OL}_{>x} = 100\\,|O| / |V|

    ``mask`` is a bool array (False outside ``valid``), ``percent`` must equal
    :func:`thesislib.depth.metrics.outliers`.  Random maps with invalid pixels and values at
    exactly the threshold are drawn here.

    Raises
    ------
    thesislib.checks.ExerciseError
        If the mask or the percentage is wrong.
    """
    from thesislib.depth.metrics import outliers
    rng = np.random.default_rng()
    for x in (1.0, 5.0, float(rng.choice([0.5, 1.5, 2.5]))):
        shape = tuple(int(v) for v in rng.integers(5, 12, 2))
        gt = rng.integers(50, 200, shape).astype(float)  # exact sums: |err| = x exactly
        err = rng.choice([-x, x, 0.0, 2 * x, -3 * x, 0.5 * x], size=shape)
        est = gt + err
        valid = rng.random(shape) > 0.25
        valid.flat[0] = True
        got = outlier_map(est, gt, valid, x)
        check(isinstance(got, (tuple, list)) and len(got) == 2,
              f"return (mask, percent), got {type(got).__name__}")
        mask, pct = np.asarray(got[0]), float(got[1])
        check(mask.shape == shape and mask.dtype == bool,
              f"mask must be a bool array of shape {shape}, got {mask.dtype} {mask.shape}")
        want = valid & (np.abs(est - gt) > x)
        check(not np.any(mask & ~valid), "the mask marks invalid pixels as outliers")
        check(np.array_equal(mask, want),
              f"x={x:.3g}: {int((mask != want).sum())} pixel(s) wrong; an error of exactly x "
              f"is not an outlier (> x, strictly)")
        ref = outliers(est, gt, x, valid)
        check(math.isclose(pct, ref, rel_tol=1e-12, abs_tol=1e-12),
              f"x={x:.3g}: OL>x = {pct:.6g}, expected {ref:.6g} (percent of the valid pixels)")
    passed("outlier map and OL>x")
