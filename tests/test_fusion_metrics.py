"""Metrics of Eq. (4.22)-(4.27) on hand-computed examples."""
import numpy as np
import pytest
import torch

from thesislib.fusion import metrics as M


def test_mae_rmse_in_millimetres():
    t = np.zeros((2, 2, 2))
    f = t.copy()
    f[0, 0, 0] = 0.008                     # 8 mm on one voxel of 8
    assert M.mae_mm(f, t) == pytest.approx(1.0)
    assert M.rmse_mm(f, t) == pytest.approx(np.sqrt(64 / 8))
    assert M.mae_mm(torch.tensor(t), torch.tensor(t)) == 0.0


def test_jaccard_counts_non_positive_voxels_as_occupied():
    t = np.array([-1.0, -1.0, 0.0, 1.0, 1.0])
    f = np.array([-1.0, 1.0, -0.5, -0.2, 1.0])
    # occupied t: {0, 1, 2}; f: {0, 2, 3}; intersection {0, 2}; union {0, 1, 2, 3}
    assert M.jaccard(f, t) == pytest.approx(0.5)
    assert M.jaccard(t, t) == 1.0
    assert M.jaccard(np.ones(3), np.ones(3)) == 1.0      # both empty


def test_iou_precision_recall():
    t = np.array([1, 1, 1, 0, 0, 0], bool)
    f = np.array([1, 1, 0, 1, 0, 0], bool)
    assert M.iou(f, t) == pytest.approx(2 / 4)
    assert M.precision(f, t) == pytest.approx(2 / 3)
    assert M.recall(f, t) == pytest.approx(2 / 3)
    assert M.recall(np.zeros(6), t) == 0.0
    d = M.fusion_metrics(np.array([0.001, -0.001]), np.array([0.0, 0.0]))
    assert d == {"mae": pytest.approx(1.0), "rmse": pytest.approx(1.0), "iou": pytest.approx(0.5)}


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="same shape"):
        M.mae_mm(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="NaN"):
        M.rmse_mm(np.array([np.nan]), np.zeros(1))
    with pytest.raises(ValueError, match="binary"):
        M.iou(np.array([0.5]), np.array([1]))
