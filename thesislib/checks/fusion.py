"""Checkers of notebooks 04-08 (depth fusion: TSDF averaging, the Jaccard index) and 04-09 (OctNetFusion:
the surface voxels of the structure module, the leaves of a learned grid-octree)."""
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


def exercise_surface_voxels(fn: Callable[[np.ndarray], np.ndarray]) -> None:
    """Check ``fn(t (X, Y, Z)) -> bool mask``: voxels with a 6-neighbour of the other sign (t >= 0 vs t < 0).

    The reference is :func:`thesislib.octree.reference.structure.surface_mask` (``kind="tsdf"``):
    both voxels of a sign change are surface voxels, and voxels outside the grid are no neighbours.
    """
    from thesislib.octree.reference.structure import surface_mask

    rng = np.random.default_rng(2)
    g = np.arange(12) - 5.5
    z, y, x = np.meshgrid(g, g, g, indexing="ij")
    cases = [np.sqrt(x ** 2 + y ** 2 + z ** 2) - 4.2,           # a sphere
             z - 0.5 + 0.0 * x,                                 # a plane between two layers
             np.round(rng.normal(0, 1, (5, 6, 7)), 0),          # exact zeros count as outside (t >= 0)
             np.concatenate([-np.ones((3, 4, 4)), np.ones((3, 4, 4))], 0)]   # touches the border
    for t in cases:
        got = fn(t.copy())
        check(got is not None, "returned None")
        got = np.asarray(got)
        check(got.shape == t.shape, f"expected a mask of shape {t.shape}, got {got.shape}")
        want = surface_mask(t[None], "tsdf")[0]
        if not np.array_equal(got.astype(bool), want):
            miss, extra = int((want & ~got.astype(bool)).sum()), int((~want & got.astype(bool)).sum())
            check(False, f"{miss} surface voxels missing, {extra} extra: mark both voxels of every sign change "
                         "along x, y and z (t >= 0 is one side, t < 0 the other) and do not wrap around the border")
    passed("surface voxels of a TSDF (Fig. 4.12)")


def exercise_leaf_count(fn: Callable[[np.ndarray], int]) -> None:
    """Check ``fn(mask (R, R, R) bool) -> int``: leaves of the grid of 8³ shallow octrees that split every
    cell containing a masked voxel down to single voxels (:func:`thesislib.octree.fast.structure_from_finest_mask`)."""
    import torch

    from thesislib.octree import fast

    rng = np.random.default_rng(3)
    masks = [np.zeros((8, 8, 8), bool), np.ones((8, 8, 8), bool)]
    one = np.zeros((16, 16, 16), bool)
    one[9, 2, 14] = True
    masks.append(one)
    for r, p in ((16, 0.002), (16, 0.02), (24, 0.05)):
        masks.append(rng.random((r, r, r)) < p)
    band = np.zeros((32, 32, 32), bool)
    band[10:13] = True
    masks.append(band)
    for m in masks:
        got = fn(m.copy())
        check(got is not None, "returned None")
        want = int(fast.structure_from_finest_mask(torch.from_numpy(m)[None], 1).n_leaves)
        check(int(got) == want, f"got {int(got)} leaves, expected {want} for a {m.shape[0]}^3 mask with "
                                f"{int(m.sum())} marked voxels: a cell of side 8, 4 or 2 without a marked voxel "
                                "is one leaf, a split cell has 8 children, a voxel is a leaf")
    passed("leaves of a learned grid-octree (Fig. 4.11)")
