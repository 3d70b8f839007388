"""Metrics of the fusion and completion experiments, evaluated on the voxel grid (Eq. 4.22-4.27).

TSDFs are in metres (:mod:`thesislib.fusion.grid`); MAE and RMSE are reported in **millimetres**.
A voxel is occupied iff its TSDF is :math:`\\le 0` (the partition of Eq. 4.24: "a voxel is
considered occupied if it has a negative TSDF"). Where a union is empty (both grids free), the
ratios are defined as 1.

Thesis: §4.4.4.4, Eq. (4.22)-(4.24); §4.4.4.5, Eq. (4.25)-(4.27)
"""
from __future__ import annotations

import numpy as np
import torch

__all__ = ["mae_mm", "rmse_mm", "jaccard", "iou", "precision", "recall", "fusion_metrics"]


def _pair(f, t, name_f: str = "f", name_t: str = "t") -> tuple[torch.Tensor, torch.Tensor]:
    a = f.detach().to(torch.float64) if isinstance(f, torch.Tensor) else torch.as_tensor(np.asarray(f, dtype=np.float64))
    b = t.detach().to(torch.float64) if isinstance(t, torch.Tensor) else torch.as_tensor(np.asarray(t, dtype=np.float64))
    if a.shape != b.shape:
        raise ValueError(f"{name_f}, {name_t}: need the same shape, got {tuple(a.shape)} and {tuple(b.shape)}")
    if a.numel() == 0:
        raise ValueError(f"{name_f}: is empty")
    if not (torch.isfinite(a).all() and torch.isfinite(b).all()):
        raise ValueError(f"{name_f}, {name_t}: contain NaN or inf")
    return a, b


def mae_mm(f, t) -> float:
    """Mean absolute error in millimetres (Eq. 4.22).

    .. math:: \\mathrm{MAE}(f, t) = \\frac{1}{N} \\sum_{i=1}^N |f_i - t_i|

    Parameters
    ----------
    f, t : ndarray or Tensor, same shape
        Estimated and ground-truth TSDF in metres (N voxels).

    Returns
    -------
    float
        Millimetres.

    Raises
    ------
    ValueError
        On a shape mismatch, empty or non-finite input.

    Thesis: §4.4.4.4, Eq. (4.22)
    """
    a, b = _pair(f, t)
    return float((a - b).abs().mean()) * 1000.0


def rmse_mm(f, t) -> float:
    """Root mean squared error in millimetres (Eq. 4.23).

    .. math:: \\mathrm{RMSE}(f, t) = \\sqrt{\\frac{1}{N} \\sum_{i=1}^N (f_i - t_i)^2}

    Parameters
    ----------
    f, t : ndarray or Tensor, same shape
        TSDFs in metres.

    Returns
    -------
    float
        Millimetres.

    Raises
    ------
    ValueError
        On a shape mismatch, empty or non-finite input.

    Thesis: §4.4.4.4, Eq. (4.23)
    """
    a, b = _pair(f, t)
    return float(((a - b) ** 2).mean().sqrt()) * 1000.0


def _binary(x, name: str) -> torch.Tensor:
    b = x.detach() if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x))
    if b.dtype != torch.bool:
        if b.is_floating_point() and not torch.isfinite(b).all():
            raise ValueError(f"{name}: contains NaN or inf")
        if not ((b == 0) | (b == 1)).all():
            raise ValueError(f"{name}: needs a binary grid (bool or 0/1), got other values")
        b = b != 0
    return b


def _counts(f, t) -> tuple[int, int, int]:
    a, b = _binary(f, "f"), _binary(t, "t")
    if a.shape != b.shape:
        raise ValueError(f"f, t: need the same shape, got {tuple(a.shape)} and {tuple(b.shape)}")
    return int((a & b).sum()), int((a & ~b).sum()), int((~a & b).sum())


def _ratio(num: int, den: int) -> float:
    return 1.0 if den == 0 else num / den


def jaccard(f, t) -> float:
    """Jaccard index of the occupied voxels of two TSDFs (Eq. 4.24).

    .. math:: J(f, t) = \\frac{\\sum_i [f_i \\le 0 \\wedge t_i \\le 0]}{\\sum_i [(f_i \\le 0 \\wedge t_i \\le 0)
              \\vee (f_i \\le 0 \\wedge t_i > 0) \\vee (f_i > 0 \\wedge t_i \\le 0)]}

    Parameters
    ----------
    f, t : ndarray or Tensor, same shape
        TSDFs (any unit).

    Returns
    -------
    float
        In [0, 1] (1 if both are free everywhere).

    Raises
    ------
    ValueError
        On a shape mismatch, empty or non-finite input.

    Thesis: §4.4.4.4, Eq. (4.24)
    """
    a, b = _pair(f, t)
    return iou(a <= 0, b <= 0)


def iou(f, t) -> float:
    """Intersection over union of two binary occupancy grids (Eq. 4.25).

    .. math:: \\mathrm{IoU}(f, t) = \\frac{\\sum_i [f_i = 1 \\wedge t_i = 1]}{\\sum_i [(f_i = 1 \\wedge t_i = 1)
              \\vee (f_i = 1 \\wedge t_i = 0) \\vee (f_i = 0 \\wedge t_i = 1)]}

    Parameters
    ----------
    f, t : ndarray or Tensor, same shape
        Binary grids (bool or 0/1): estimate and ground truth.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        On a shape mismatch or non-binary values.

    Thesis: §4.4.4.5, Eq. (4.25)
    """
    tp, fp, fn = _counts(f, t)
    return _ratio(tp, tp + fp + fn)


def precision(f, t) -> float:
    """Precision of a binary occupancy estimate (Eq. 4.26).

    .. math:: \\mathrm{precision}(f, t) = \\frac{\\sum_i [f_i = 1 \\wedge t_i = 1]}{\\sum_i [f_i = 1]}

    Parameters
    ----------
    f, t : ndarray or Tensor, same shape
        Binary grids: estimate and ground truth.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        On a shape mismatch or non-binary values.

    Thesis: §4.4.4.5, Eq. (4.26)
    """
    tp, fp, _ = _counts(f, t)
    return _ratio(tp, tp + fp)


def recall(f, t) -> float:
    """Recall of a binary occupancy estimate (Eq. 4.27).

    .. math:: \\mathrm{recall}(f, t) = \\frac{\\sum_i [f_i = 1 \\wedge t_i = 1]}{\\sum_i [t_i = 1]}

    Parameters
    ----------
    f, t : ndarray or Tensor, same shape
        Binary grids: estimate and ground truth.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        On a shape mismatch or non-binary values.

    Thesis: §4.4.4.5, Eq. (4.27)
    """
    tp, _, fn = _counts(f, t)
    return _ratio(tp, tp + fn)


def fusion_metrics(f, t) -> dict:
    """MAE, RMSE (mm) and the Jaccard index of a fused TSDF against the ground truth.

    .. math:: \\bigl(\\mathrm{MAE}, \\mathrm{RMSE}, J\\bigr)(f, t) \\quad \\text{(Eq. 4.22-4.24)}

    Parameters
    ----------
    f, t : ndarray or Tensor, same shape
        TSDFs in metres.

    Returns
    -------
    dict
        ``{"mae": mm, "rmse": mm, "iou": Jaccard}``.

    Raises
    ------
    ValueError
        On a shape mismatch, empty or non-finite input.

    Thesis: §4.4.4.4, Eq. (4.22)-(4.24)
    """
    return {"mae": mae_mm(f, t), "rmse": rmse_mm(f, t), "iou": jaccard(f, t)}
