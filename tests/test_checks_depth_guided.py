"""Checkers of notebook 03-06 accept right answers and reject plausible wrong ones."""
import math

import numpy as np
import pytest

from thesislib.checks import ExerciseError
from thesislib.checks import guided as chk


def _raises(checker, answer):
    with pytest.raises(ExerciseError):
        checker(answer)


def _luma(img, weights=(0.2126, 0.7152, 0.0722), scale=255.0):
    return (img.astype(float) @ np.array(weights)) / scale


def test_luma_checker():
    chk.exercise_luma(_luma)
    _raises(chk.exercise_luma, lambda img: _luma(img[..., ::-1]))                 # BGR
    _raises(chk.exercise_luma, lambda img: _luma(img, (1 / 3, 1 / 3, 1 / 3)))     # plain mean
    _raises(chk.exercise_luma, lambda img: _luma(img, scale=256.0))               # /256
    _raises(chk.exercise_luma, lambda img: _luma(img, (0.299, 0.587, 0.114)))     # Rec. 601


def _edge(g, di, dj, sg, *, sign=1, roll=False, outside=1.0):
    H, W = g.shape
    d = np.zeros_like(g)
    if roll:
        d = np.roll(g, (-sign * di, -sign * dj), axis=(0, 1)) - g
    else:
        for i in range(H):
            for j in range(W):
                a, b = i + sign * di, j + sign * dj
                if 0 <= a < H and 0 <= b < W:
                    d[i, j] = g[a, b] - g[i, j]
                else:
                    d[i, j] = math.nan
    w = np.exp(-np.abs(d) / sg)
    return np.where(np.isnan(w), outside, w)


def test_guide_edge_weight_checker():
    chk.exercise_guide_edge_weight(_edge)
    _raises(chk.exercise_guide_edge_weight, lambda *a: _edge(*a, sign=-1))      # i - n
    _raises(chk.exercise_guide_edge_weight, lambda *a: _edge(*a, roll=True))    # periodic
    _raises(chk.exercise_guide_edge_weight, lambda *a: _edge(*a, outside=0.0))  # border 0
    _raises(chk.exercise_guide_edge_weight,                                     # no minus sign
            lambda g, di, dj, sg: 1.0 / _edge(g, di, dj, sg))


def _gin(n, f, w, c, P, *, fuse=True, bias=True, stages=None):
    L = int(math.log2(f))
    b = 9 * c * c + (c if bias else 0)
    k = (L + 1) * n if stages is None else stages * n
    return P + (10 * c if bias else 9 * c) + (k - 1) * b + (9 * c * w * L if fuse else 0) + 9 * c


def test_inverse_net_parameters_checker():
    chk.exercise_inverse_net_parameters(_gin)
    _raises(chk.exercise_inverse_net_parameters, lambda *a: _gin(*a, fuse=False))  # no fusion
    _raises(chk.exercise_inverse_net_parameters, lambda *a: _gin(*a, bias=False))  # no biases
    _raises(chk.exercise_inverse_net_parameters,                                  # L stages
            lambda n, f, w, c, P: _gin(n, f, w, c, P, stages=int(math.log2(f))))
