"""Checkers of notebook 04-07 accept the right answers and reject plausible wrong ones."""
import numpy as np
import pytest

from thesislib.checks import ExerciseError
from thesislib.checks import segmentation as chk
from thesislib.octree import train_segmentation as T


def _iou(conf):
    return T.segmentation_metrics(conf)["iou"]


def test_mean_iou_accepts_eq_4_18_and_rejects_accuracy_precision_and_pooled_iou():
    chk.exercise_mean_iou(_iou)

    def acc(c):
        return np.mean(np.diag(c) / c.sum(1))

    def prec(c):
        return np.mean(np.diag(c) / c.sum(0))

    def pooled(c):
        tp = np.diag(c)
        return tp.sum() / (c.sum(0) + c.sum(1) - tp).sum()

    def double_counted(c):            # TP counted twice in the union
        tp = np.diag(c)
        return np.mean(tp / (c.sum(0) + c.sum(1)))

    for wrong in (acc, prec, pooled, double_counted, lambda c: T.segmentation_metrics(c)["overall"],
                  lambda c: None, lambda c: np.diag(c) / (c.sum(0) + c.sum(1) - np.diag(c))):
        with pytest.raises(ExerciseError):
            chk.exercise_mean_iou(wrong)


def _majority(voxel, labels, k):
    votes = np.zeros((voxel.max() + 1, k), int)
    np.add.at(votes, (voxel, labels), 1)
    return votes.argmax(1)


def test_majority_vote_accepts_argmax_of_counts_and_rejects_other_rules():
    chk.exercise_majority_vote(_majority)

    def last_wins(voxel, labels, k):
        out = np.zeros(voxel.max() + 1, int)
        out[voxel] = labels
        return out

    def largest_on_ties(voxel, labels, k):
        votes = np.zeros((voxel.max() + 1, k), int)
        np.add.at(votes, (voxel, labels), 1)
        return k - 1 - votes[:, ::-1].argmax(1)

    def rounded_mean(voxel, labels, k):
        s = np.bincount(voxel, labels)
        return np.rint(s / np.bincount(voxel)).astype(int)

    def median(voxel, labels, k):
        return np.array([int(np.median(labels[voxel == v])) for v in range(voxel.max() + 1)])

    for wrong in (last_wins, largest_on_ties, rounded_mean, median, lambda v, l, k: None):
        with pytest.raises(ExerciseError):
            chk.exercise_majority_vote(wrong)
