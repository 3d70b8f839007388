"""Checkers of notebooks 04-08 and 04-09 accept right answers and reject plausible wrong ones."""
import numpy as np
import pytest

from thesislib.checks import ExerciseError
from thesislib.checks import fusion as chk


def _tsdf(delta, tau):
    vote = delta > -tau
    w = vote.sum(0)
    return np.where(w > 0, np.where(vote, np.clip(delta, -tau, tau), 0).sum(0) / np.maximum(w, 1), -tau)


def test_tsdf_average():
    chk.exercise_tsdf_average(_tsdf)
    with pytest.raises(ExerciseError):          # averages all views, also the occluded ones
        chk.exercise_tsdf_average(lambda d, tau: np.clip(d, -tau, tau).mean(0))
    with pytest.raises(ExerciseError):          # unobserved voxels 0 instead of -tau
        chk.exercise_tsdf_average(lambda d, tau: np.where((d > -tau).any(0), _tsdf(d, tau), 0.0))
    with pytest.raises(ExerciseError):
        chk.exercise_tsdf_average(lambda d, tau: None)


def test_jaccard():
    def right(f, t):
        a, b = f <= 0, t <= 0
        u = (a | b).sum()
        return 1.0 if u == 0 else (a & b).sum() / u
    chk.exercise_jaccard(right)
    with pytest.raises(ExerciseError):          # strict inequality
        chk.exercise_jaccard(lambda f, t: ((f < 0) & (t < 0)).sum() / max(1, ((f < 0) | (t < 0)).sum()))
    with pytest.raises(ExerciseError):          # empty union -> 0
        chk.exercise_jaccard(lambda f, t: ((f <= 0) & (t <= 0)).sum() / max(1, ((f <= 0) | (t <= 0)).sum()))


def _surface(t):
    side = t >= 0
    m = np.zeros_like(side)
    for ax in range(3):
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[ax], b[ax] = slice(1, None), slice(None, -1)
        ch = side[tuple(a)] != side[tuple(b)]
        m[tuple(a)] |= ch
        m[tuple(b)] |= ch
    return m


def test_surface_voxels():
    chk.exercise_surface_voxels(_surface)
    with pytest.raises(ExerciseError):          # only the inside voxel of a sign change
        chk.exercise_surface_voxels(lambda t: _surface(t) & (t < 0))
    with pytest.raises(ExerciseError):          # np.roll wraps around the border
        def rolled(t):
            side = t >= 0
            return np.any([side != np.roll(side, s, ax) for ax in range(3) for s in (1, -1)], 0)
        chk.exercise_surface_voxels(rolled)
    with pytest.raises(ExerciseError):          # t > 0 as the outside: zeros on the wrong side
        chk.exercise_surface_voxels(lambda t: _surface(np.where(t == 0, -1.0, t)))
    with pytest.raises(ExerciseError):
        chk.exercise_surface_voxels(lambda t: None)


def _leaves(mask):
    r = mask.shape[0]

    def free(s):              # cells of side s without a marked voxel
        return int((~mask.reshape(r // s, s, r // s, s, r // s, s).any(axis=(1, 3, 5))).sum())

    n_cells2 = (r // 2) ** 3
    # free 8-cells are leaves; free 4-cells not inside a free 8-cell; free 2-cells not inside a free 4-cell;
    # and the 8 voxels of every 2-cell with a marked voxel
    return free(8) + (free(4) - 8 * free(8)) + (free(2) - 8 * free(4)) + 8 * (n_cells2 - free(2))


def test_leaf_count():
    chk.exercise_leaf_count(_leaves)
    with pytest.raises(ExerciseError):          # counts only the finest voxels
        chk.exercise_leaf_count(lambda m: int(m.sum()))
    with pytest.raises(ExerciseError):          # a split 2^3 cell counted as one leaf
        chk.exercise_leaf_count(lambda m: _leaves(m) - 7 * int(
            m.reshape(m.shape[0] // 2, 2, m.shape[0] // 2, 2, m.shape[0] // 2, 2).any(axis=(1, 3, 5)).sum()))
    with pytest.raises(ExerciseError):          # one leaf per 8^3 block with marked voxels (no recursion)
        chk.exercise_leaf_count(lambda m: int(m.size // 512 + 511 * m.reshape(
            m.shape[0] // 8, 8, m.shape[0] // 8, 8, m.shape[0] // 8, 8).any(axis=(1, 3, 5)).sum()))
