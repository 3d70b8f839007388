"""Checkers of the point-cloud segmentation notebook 04-07 (§4.4.3, Eq. 4.16-4.18)."""
from __future__ import annotations

from typing import Callable

import numpy as np

from thesislib.checks._core import check, passed


def _mean_iou(conf: np.ndarray) -> float:
    tp = np.diag(conf).astype(float)
    return float(np.mean(tp / (conf.sum(1) + conf.sum(0) - tp)))


def _confusions(rng: np.random.Generator) -> list[np.ndarray]:
    """Confusion matrices on which the usual wrong answers all differ from Eq. (4.18)."""
    out = []
    for _ in range(8):
        k = int(rng.integers(3, 8))
        conf = rng.integers(0, 40, (k, k))
        conf[np.arange(k), np.arange(k)] += rng.integers(20, 400, k)     # unbalanced classes
        conf[int(rng.integers(k)), :] *= 5                                 # one frequent class
        out.append(conf.astype(np.int64))
    return out


def exercise_mean_iou(fn: Callable[[np.ndarray], float]) -> None:
    """Check ``fn(conf) -> float``: the mean intersection over union of Eq. (4.18).

    ``conf[a, b]`` counts the points of true label a predicted as b (rows: truth).
    """
    for conf in _confusions(np.random.default_rng(12)):
        got = fn(conf.copy())
        check(got is not None and np.ndim(got) == 0, f"return one number (the mean over the labels), got {got!r}")
        got = float(got)
        want = _mean_iou(conf)
        tp = np.diag(conf).astype(float)
        acc = float(np.mean(tp / conf.sum(1)))
        prec = float(np.mean(tp / conf.sum(0)))
        micro = float(tp.sum() / (conf.sum(1) + conf.sum(0) - tp).sum())
        if np.isclose(got, acc):
            check(False, "that is the average class accuracy (Eq. 4.17): TP/(TP+FN) ignores the false positives")
        if np.isclose(got, prec):
            check(False, "that is the mean precision TP/(TP+FP): the union also holds the false negatives")
        if np.isclose(got, micro):
            check(False, "that pools TP, FN, FP over all labels first; Eq. (4.18) averages the per-label ratios")
        check(np.isclose(got, want, rtol=1e-9, atol=1e-12),
              f"for a {conf.shape[0]}x{conf.shape[0]} confusion matrix the mean IoU is {want:.6f}, got {got:.6f}; "
              f"per label TP_l / (TP_l + FN_l + FP_l) with FN_l = row sum - TP_l, FP_l = column sum - TP_l")
    passed("mean intersection over union (Eq. 4.18)")


def _votes(rng: np.random.Generator, n_vox: int, n_classes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point voxel ids, labels, and the majority label per voxel id 0..n_vox-1 (ties: smallest label)."""
    ids, labels, want = [], [], []
    for v in range(n_vox):
        m = int(rng.integers(1, 9))
        lab = rng.integers(0, n_classes, m)
        if v % 4 == 0 and m >= 2:               # a tie between two labels, the larger listed first
            a, b = sorted(rng.choice(n_classes, 2, replace=False).tolist())
            lab = np.array([b] * 2 + [a] * 2)
        elif v % 4 == 1:                        # a clear majority that is neither the first nor the last point
            a = int(rng.integers(n_classes))
            others = [c for c in range(n_classes) if c != a]
            lab = np.array([others[0], a, a, a, others[-1]])
        counts = np.bincount(lab, minlength=n_classes)
        want.append(int(np.flatnonzero(counts == counts.max())[0]))
        ids.append(np.full(len(lab), v))
        labels.append(lab)
    ids, labels = np.concatenate(ids), np.concatenate(labels)
    perm = rng.permutation(len(ids))
    return ids[perm], labels[perm], np.array(want)


def exercise_majority_vote(fn: Callable[[np.ndarray, np.ndarray, int], np.ndarray]) -> None:
    """Check ``fn(voxel, labels, n_classes) -> (V,)``: the majority label of each voxel 0 … V-1.

    ``voxel[i]`` is the voxel index of point i (every index 0 … V-1 occurs), ``labels[i]`` its
    label; ties go to the smallest label (§4.4.3: "the majority vote for the output label").
    """
    rng = np.random.default_rng(47)
    for _ in range(4):
        n_classes = int(rng.integers(3, 7))
        voxel, labels, want = _votes(rng, int(rng.integers(8, 30)), n_classes)
        got = fn(voxel.copy(), labels.copy(), n_classes)
        check(got is not None, "returned None")
        got = np.asarray(got)
        check(got.shape == want.shape, f"return one label per voxel, shape {want.shape}, got {got.shape}")
        bad = np.flatnonzero(got != want)
        if len(bad):
            v = int(bad[0])
            counts = np.bincount(labels[voxel == v], minlength=n_classes)
            tie = (counts == counts.max()).sum() > 1
            check(False, f"voxel {v}: its points' label counts are {counts.tolist()}, so the majority is {want[v]}"
                  f"{' (a tie: the smallest label wins)' if tie else ''}, got {got[v]}")
    passed("majority vote per voxel")
