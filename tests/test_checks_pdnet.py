"""Checkers of notebook 03-05 accept right answers and reject plausible wrong ones."""
import math

import numpy as np
import pytest

from thesislib.checks import ExerciseError
from thesislib.checks import pdnet as chk


def _raises(checker, answer):
    with pytest.raises(ExerciseError):
        checker(answer)


def test_step_sizes_checker():
    def right(L2, r, s):
        return math.sqrt(s / (r * L2)), math.sqrt(s * r / L2)
    chk.exercise_step_sizes(right)
    _raises(chk.exercise_step_sizes, lambda L2, r, s: right(L2, r, s)[::-1])  # swapped
    _raises(chk.exercise_step_sizes,                                           # L for L^2
            lambda L2, r, s: right(math.sqrt(L2), r, s))
    _raises(chk.exercise_step_sizes, lambda L2, r, s: right(L2, r, 1.0))      # no safety


def test_prox_lambda_derivative_checker():
    chk.exercise_prox_lambda_derivative(
        lambda x, f, tau, lam: tau * (f - x) / (1 + tau * lam) ** 2)
    _raises(chk.exercise_prox_lambda_derivative,                   # forgot the square
            lambda x, f, tau, lam: tau * (f - x) / (1 + tau * lam))
    _raises(chk.exercise_prox_lambda_derivative,                   # wrong sign
            lambda x, f, tau, lam: tau * (x - f) / (1 + tau * lam) ** 2)
    _raises(chk.exercise_prox_lambda_derivative,                   # d/d tau instead
            lambda x, f, tau, lam: lam * (f - x) / (1 + tau * lam) ** 2)


def test_outlier_map_checker():
    def right(est, gt, valid, x):
        m = valid & (np.abs(est - gt) > x)
        return m, 100.0 * m.sum() / valid.sum()
    chk.exercise_outlier_map(right)
    _raises(chk.exercise_outlier_map, lambda e, g, v, x: (                    # >= instead of >
        v & (np.abs(e - g) >= x), 100.0 * (v & (np.abs(e - g) >= x)).sum() / v.sum()))
    _raises(chk.exercise_outlier_map, lambda e, g, v, x: (                    # ignores valid
        np.abs(e - g) > x, 100.0 * (np.abs(e - g) > x).mean()))
    _raises(chk.exercise_outlier_map, lambda e, g, v, x: (                    # fraction, not %
        right(e, g, v, x)[0], right(e, g, v, x)[1] / 100.0))
