"""Checkers of notebook 04-08 (depth fusion: TSDF averaging, the Jaccard index)."""
from __future__ import annotations

from typing import Callable

import numpy as np

from thesislib.checks._core import check, check_close, passed


def _reference_tsdf(delta: np.ndarray, tau: float) -> np.ndarray:
    vote = delta > -tau
    num = np.where(vote, np.clip(delta, -tau, tau), 0.0).sum(0)
    w = vote.sum(0)
    return np.where(w > 0, num / np.maximum(w, 1), -tau)


def exercise_tsdf_average(fn: Callable[[np.ndarray, float], np.ndarray]) -> None:
    """Check ``fn(delta (V, N), tau) -> tsdf (N,)``: Eq. (4.20), votes only where delta > -tau, -tau if none."""
    rng = np.random.default_rng(0)
    for v, n, tau in ((1, 50, 0.2), (3, 200, 0.1), (6, 300, 0.375)):
        delta = rng.normal(0, 2 * tau, (v, n))
        delta[:, :5] = -3 * tau                       # voxels no view votes for
        delta[0, 5:10] = np.inf                       # rays that hit nothing: free space
        got = fn(delta.copy(), tau)
        check(got is not None, "returned None")
        got = np.asarray(got, dtype=np.float64)
        check(got.shape == (n,), f"expected one value per voxel, shape ({n},), got {got.shape}")
        check(np.isfinite(got).all(), "non-finite values: truncate delta = +inf (no surface) to +tau")
        check(np.allclose(got[:5], -tau), "voxels without a vote (delta <= -tau in every view) get -tau")
        check(np.abs(got).max() <= tau + 1e-12, "the TSDF must stay within [-tau, tau]: truncate each vote")
        check_close(got, _reference_tsdf(delta, tau), name=f"tsdf ({v} views)", rtol=1e-9, atol=1e-12)
    passed("TSDF fusion (Eq. 4.20)")


def exercise_jaccard(fn: Callable[[np.ndarray, np.ndarray], float]) -> None:
    """Check ``fn(f, t) -> float``: Eq. (4.24), occupied = TSDF <= 0, 1 if both grids are free."""
    from thesislib.fusion import metrics

    rng = np.random.default_rng(1)
    cases = []
    for _ in range(4):
        t = np.round(rng.normal(0, 1, (6, 6, 6)), 1)      # exact zeros occur
        f = np.round(t + rng.normal(0, 0.5, t.shape), 1)
        cases.append((f, t))
    z = np.zeros((4, 4, 4))
    cases.append((z + 1.0, z + 0.5))                      # both free everywhere
    cases.append((z, z.copy()))                           # zero level everywhere: occupied
    for f, t in cases:
        got = fn(f.copy(), t.copy())
        check(got is not None, "returned None")
        want = metrics.jaccard(f, t)
        check(abs(float(got) - want) < 1e-12,
              f"got {float(got):.4f}, expected {want:.4f}: occupied means TSDF <= 0 (zero counts), and "
              "an empty union counts as a perfect match (1)")
    passed("Jaccard index (Eq. 4.24)")
