"""Checkers of notebook 04-08 accept right answers and reject plausible wrong ones."""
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
