"""Semantic segmentation of labelled facade point clouds with the OctNet U-net (§4.4.3): data, loss, metrics, CLI.

``python -m thesislib.octree.train_segmentation --res R --arch octnet|dense --epochs E --seed S --out DIR``
trains :class:`thesislib.octree.models.SegmentationUNet` (or its dense twin) on procedural facades
(:mod:`thesislib.octree.facades`) and writes ``DIR/segmentation-<arch>-r<R>-s<S>.json``: overall
accuracy (Eq. 4.16), average class accuracy (Eq. 4.17), IoU per class and its mean (Eq. 4.18) on
the test facades' points, the confusion matrix, the per-epoch history, time per step.

The thesis's pipeline (§4.4.3), step by step:

* **Input.** The cloud is scaled into the R³ grid (bounding box centred, longest side
  R(1 - 1/16); the facade height always fits); every voxel holding one or more points becomes
  a finest-level cell whose features are the mean of its points' (colour, normal, height) --
  :func:`thesislib.octree.modelnet.point_cloud_octree`, i.e. :func:`thesislib.octree.fast.from_points`.
  An eighth channel, the occupancy indicator (1 in occupied cells, 0 in empty ones), is
  added here so that an empty cell and a black point differ.
* **Target and loss.** Each occupied voxel takes the majority label of its points (ties: the
  lowest label index); the loss is the mean cross-entropy over occupied voxels, empty cells
  contribute 0 (Eq. :func:`voxel_loss`).
* **Output.** The per-voxel estimate is back-projected to every point through the leaf
  lookup (:func:`thesislib.octree.models.leaf_lookup`): all points of a voxel get its label.
* **Protocol.** Adam, constant learning rate 10⁻³, batch 4, minimal random rotations
  (uniform in ±``rotate`` degrees about the vertical, redrawn per epoch) of the training clouds.

Checkpoints as :mod:`thesislib.octree.train`: written atomically every ``--ckpt-every`` steps
and at every epoch end, and a rerun of the same command resumes (the batch order and the
rotations of epoch e are seeded by (seed, e)).

Thesis: §4.4.3 (Experimental Set-Up, Metrics, Eq. 4.16-4.18), Fig. 4.24-4.25
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from thesislib.octree import facades, fast, models
from thesislib.octree.train import (atomic_write_bytes, batch_order, default_ckpt_dir, _torch_bytes, end_epoch,
                                    epoch_steps, load_checkpoint, new_state, save_checkpoint)

ARCHS = ("octnet", "dense")
#: Input channels of the U-net: occupancy, r, g, b, nx, ny, nz, height / 10 m.
IN_CHANNELS = 1 + len(facades.FEATURES)
N_CLASSES = len(facades.CLASSES)
#: Seeds of the test facades start here (training facades use 0, 1, 2, ...).
TEST_SEED0 = 100_000
PADDING = 1.0 / 16
#: Fig. 4.25 of the thesis (VarCity / RueMonge2014, coloured point cloud input), in percent:
#: method -> (average class accuracy Eq. 4.17, overall accuracy Eq. 4.16, IoU Eq. 4.18); None = not given.
THESIS_FIG_4_25: dict[str, tuple] = {
    "Riemenschneider et al. [190]": (None, None, 42.3),
    "Martinovic et al. [153]": (None, None, 52.2),
    "Gadde et al. [75]": (68.5, 78.6, 54.4),
    "OctNet 64^3": (60.0, 73.6, 45.6),
    "OctNet 128^3": (65.3, 76.1, 50.4),
    "OctNet 256^3": (73.6, 81.5, 59.2),
}


# ----------------------------------------------------------------------------- data
def grid_coordinates(points, resolution: int, padding: float = PADDING) -> np.ndarray:
    """Points scaled into the R³ grid: bounding box centred, longest side R(1 - padding).

    .. math:: g_i = \\frac{R}{2} + \\frac{R(1 - p)}{\\max_k (b^+_k - b^-_k)}
              \\Bigl(p_i - \\frac{b^+ + b^-}{2}\\Bigr), \\qquad b^\\pm = \\max_i / \\min_i \\ p_i

    Parameters
    ----------
    points : array_like (P, 3)
        (x, y, z), finite, not all equal.
    resolution : int
        R, a positive multiple of 8.
    padding : float
        p in [0, 1).

    Returns
    -------
    ndarray (P, 3) float64
        (x, y, z) in grid units, inside [0, R)³.

    Raises
    ------
    ValueError
        For a wrong shape, non-finite points, a degenerate cloud or a bad resolution/padding.

    Thesis: §4.4.3 ("we choose the voxel size such that the height of all buildings fit into the input volume")
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"points: needs shape (P, 3) with P >= 1, got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError("points: contains NaN or inf")
    if isinstance(resolution, bool) or not isinstance(resolution, int) or resolution < 8 or resolution % 8:
        raise ValueError(f"resolution: needs a positive multiple of 8, got {resolution!r}")
    if not 0 <= padding < 1:
        raise ValueError(f"padding: needs 0 <= padding < 1, got {padding!r}")
    lo, hi = pts.min(0), pts.max(0)
    extent = float((hi - lo).max())
    if not extent > 0:
        raise ValueError("points: all points coincide; the cloud cannot be scaled into the grid")
    g = resolution / 2 + resolution * (1 - padding) / extent * (pts - (lo + hi) / 2)
    return np.clip(g, 0.0, np.nextafter(resolution, 0))


def point_voxels(grid_xyz) -> np.ndarray:
    """Voxel [d, h, w] = [⌊z⌋, ⌊y⌋, ⌊x⌋] of every point (the layout of ``point_cloud_octree``).

    .. math:: v_i = (\\lfloor g_{i,z} \\rfloor, \\lfloor g_{i,y} \\rfloor, \\lfloor g_{i,x} \\rfloor)

    Parameters
    ----------
    grid_xyz : array_like (P, 3)
        Grid coordinates from :func:`grid_coordinates`.

    Returns
    -------
    ndarray (P, 3) int64

    Thesis: §4.4.3 (mapping the point cloud to the grid-octree)
    """
    g = np.asarray(grid_xyz, dtype=np.float64)
    return np.floor(g[:, ::-1]).astype(np.int64)


@dataclass
class FacadeSample:
    """One facade as network input: its grid-octree, every point's voxel and label.

    .. math:: (O, \\{v_i\\}, \\{l_i\\}), \\qquad O_v = \\operatorname{mean}_{i : v_i = v} (1, f_i)

    Attributes
    ----------
    octree : GridOctree
        Grid (1, R/8, R/8, R/8), :data:`IN_CHANNELS` channels, float32.
    voxels : Tensor (P, 3) int64
        (d, h, w) of each point.
    labels : Tensor (P,) int64

    Thesis: §4.4.3
    """

    octree: fast.GridOctree
    voxels: torch.Tensor
    labels: torch.Tensor


def facade_sample(f: facades.Facade, resolution: int) -> FacadeSample:
    """The grid-octree input of a facade (point features averaged per voxel) and its point voxels.

    .. math:: O_v = \\frac{1}{|P_v|} \\sum_{i \\in P_v} (1, c_i, n_i, z_i / 10), \\qquad
              P_v = \\{i : v_i = v\\}

    Parameters
    ----------
    f : Facade
    resolution : int
        R, a positive multiple of 8.

    Returns
    -------
    FacadeSample

    Raises
    ------
    TypeError
        If ``f`` is not a Facade.

    Thesis: §4.4.3 ("we map the point cloud to the grid-octree structure by creating an octree cell
    on the finest resolution if it contains one, or more 3D points ... we average the input features")
    """
    from thesislib.octree import modelnet

    if not isinstance(f, facades.Facade):
        raise TypeError(f"f: needs a Facade, got {type(f).__name__}")
    g = grid_coordinates(f.points, resolution)
    feats = np.concatenate([np.ones((len(f), 1), np.float32), f.features()], 1)
    o = modelnet.point_cloud_octree(g, feats, resolution, normalize=False)
    return FacadeSample(o, torch.from_numpy(point_voxels(g)), torch.from_numpy(f.labels))


def voxel_majority(coords, labels, n_classes: int = N_CLASSES):
    """Unique occupied voxels, the majority label of each, and each point's voxel index.

    .. math:: y_v = \\arg\\max_k |\\{i : v_i = v, l_i = k\\}| \\quad (\\text{ties: the smallest } k)

    Parameters
    ----------
    coords : Tensor (P, 4) int64
        (n, d, h, w) of every point.
    labels : Tensor (P,) int64
        In [0, n_classes).
    n_classes : int

    Returns
    -------
    voxels : Tensor (V, 4) int64
        The distinct voxels (lexicographic order).
    voxel_labels : Tensor (V,) int64
    inverse : Tensor (P,) int64
        ``voxels[inverse] == coords``.

    Raises
    ------
    ValueError
        If the shapes disagree or a label is out of range.

    Thesis: §4.4.3 ("we compute the majority vote for the output label")
    """
    coords, labels = torch.as_tensor(coords), torch.as_tensor(labels)
    if coords.dim() != 2 or labels.shape != (coords.shape[0],):
        raise ValueError(f"coords, labels: need shapes (P, 4) and (P,), got {tuple(coords.shape)}, {tuple(labels.shape)}")
    if len(labels) and (int(labels.min()) < 0 or int(labels.max()) >= n_classes):
        raise ValueError(f"labels: must lie in [0, {n_classes}), got [{int(labels.min())}, {int(labels.max())}]")
    voxels, inverse = torch.unique(coords, dim=0, return_inverse=True)
    votes = torch.zeros(len(voxels) * n_classes, dtype=torch.int64)
    votes.index_add_(0, inverse * n_classes + labels, torch.ones_like(labels))
    return voxels, votes.view(-1, n_classes).argmax(1), inverse


@dataclass
class Batch:
    """A collated batch: the batched grid-octree, point and voxel coordinates with labels.

    .. math:: \\mathcal{B} = (O_{1..B}, \\{(n_i, v_i, l_i)\\}, \\{(n, v, y_v)\\})

    Attributes
    ----------
    octree : GridOctree
        Grid (B, R/8, R/8, R/8).
    points : Tensor (P, 4) int64
        (n, d, h, w) of every point of every sample.
    labels : Tensor (P,) int64
    voxels : Tensor (V, 4) int64
        Occupied voxels.
    voxel_labels : Tensor (V,) int64
        Majority labels.

    Thesis: §4.4.3 (batch size 4)
    """

    octree: fast.GridOctree
    points: torch.Tensor
    labels: torch.Tensor
    voxels: torch.Tensor
    voxel_labels: torch.Tensor


def collate(samples: Sequence[FacadeSample]) -> Batch:
    """Batch facade samples along N, with the sample index prepended to every coordinate.

    .. math:: (n, d, h, w)_i = (\\text{sample of } i, v_i)

    Parameters
    ----------
    samples : sequence of FacadeSample
        Same resolution.

    Returns
    -------
    Batch

    Thesis: §4.4.3 (batch size 4)
    """
    from thesislib.octree import modelnet

    samples = list(samples)
    if not samples:
        raise ValueError("samples: needs at least one FacadeSample")
    o = modelnet.batch_octrees([s.octree for s in samples])
    pts = torch.cat([torch.cat([torch.full((len(s.voxels), 1), n, dtype=torch.int64), s.voxels], 1)
                     for n, s in enumerate(samples)])
    labels = torch.cat([s.labels for s in samples])
    voxels, vlabels, _ = voxel_majority(pts, labels)
    return Batch(o, pts, labels, voxels, vlabels)


class FacadeSet(torch.utils.data.Dataset):
    """Procedural facades as U-net inputs, with optional per-epoch random rotations.

    .. math:: \\mathcal{D} = \\{\\mathrm{sample}(R_z(\\alpha_{s,e})\\, \\mathcal{P}_s)\\}_{s \\in \\text{seeds}},
              \\qquad \\alpha_{s,e} \\sim \\mathcal{U}[-\\alpha_\\text{max}, \\alpha_\\text{max}]

    The clouds are generated once (:func:`thesislib.octree.facades.facade`); ``ds[i]`` is the
    sample of epoch 0, ``ds.item(i, epoch)`` that of any epoch.

    Parameters
    ----------
    seeds : sequence of int
        Facade seeds.
    resolution : int
        R.
    n_points : int
        Points per facade.
    rotate : float
        α_max in degrees (0: no augmentation, as for a test set).
    progress : bool

    Thesis: §4.4.3 (train/test split; "minimal random rotations to the local point clouds")
    """

    def __init__(self, seeds: Sequence[int], resolution: int, n_points: int = 40_000, rotate: float = 0.0,
                 progress: bool = False):
        self.seeds = [int(s) for s in seeds]
        if not self.seeds:
            raise ValueError("seeds: needs at least one facade seed")
        grid_coordinates(np.eye(3), resolution)          # validates R
        self.resolution, self.n_points, self.rotate = resolution, int(n_points), float(rotate)
        it = self.seeds
        if progress:
            from tqdm import tqdm

            it = tqdm(it, desc=f"facades ({len(self.seeds)})", file=sys.stderr, mininterval=10.0)
        self.clouds = [facades.facade(s, self.n_points) for s in it]

    def __len__(self) -> int:
        return len(self.seeds)

    def item(self, i: int, epoch: int = 0) -> FacadeSample:
        """Sample i of epoch ``epoch`` (rotated by its seeded angle when ``rotate > 0``)."""
        f = self.clouds[i]
        if self.rotate > 0:
            a = np.random.default_rng([self.seeds[i], epoch, 7]).uniform(-self.rotate, self.rotate)
            f = facades.rotate_about_up(f, math.radians(a))
        return facade_sample(f, self.resolution)

    def __getitem__(self, i: int) -> FacadeSample:
        return self.item(i, 0)


# ----------------------------------------------------------------------------- loss and metrics
def model_input(o: fast.GridOctree, octree: bool):
    """The U-net input: the grid-octree (OctNet) or its dense tensor oc2ten(O) (dense twin).

    .. math:: x = O \\ \\text{or} \\ \\mathrm{oc2ten}(O)

    Parameters
    ----------
    o : GridOctree
    octree : bool

    Returns
    -------
    GridOctree or Tensor

    Thesis: §4.3.1.2, Eq. (4.6); §4.4.3
    """
    return o if octree else fast.to_dense(o)


def voxel_loss(out, voxels: torch.Tensor, voxel_labels: torch.Tensor) -> torch.Tensor:
    """Per-voxel cross-entropy over the occupied voxels (empty cells contribute nothing).

    .. math:: L = -\\frac{1}{|V|} \\sum_{v \\in V} \\log \\frac{\\exp z_{v, y_v}}{\\sum_k \\exp z_{v,k}},
              \\qquad V = \\{v : P_v \\neq \\emptyset\\}

    Parameters
    ----------
    out : GridOctree or Tensor (N, K, D, H, W)
        Logits per leaf (OctNet) or per voxel (dense twin).
    voxels : Tensor (V, 4) int64
        Occupied voxels (n, d, h, w).
    voxel_labels : Tensor (V,) int64
        Majority labels y_v.

    Returns
    -------
    Tensor
        Scalar.

    Thesis: §4.4.3 ("The training loss is a per voxel cross-entropy function. If an octree cell does
    not contain a single 3D point, then the loss is ... 0")
    """
    return F.cross_entropy(models.leaf_lookup(out, voxels), voxel_labels)


def confusion_matrix(pred, true, n_classes: int = N_CLASSES) -> np.ndarray:
    """Point confusion matrix :math:`C_{ab} = |\\{i : l_i = a, \\hat l_i = b\\}|` (rows: truth).

    .. math:: C_{ab} = \\sum_i [l_i = a][\\hat l_i = b]

    Parameters
    ----------
    pred, true : array_like (P,) int
        Predicted and true labels in [0, n_classes).
    n_classes : int

    Returns
    -------
    ndarray (n_classes, n_classes) int64

    Raises
    ------
    ValueError
        If the shapes differ or a label is out of range.

    Thesis: §4.4.3 (TP, FN, FP per label)
    """
    p, t = np.asarray(pred).ravel(), np.asarray(true).ravel()
    if p.shape != t.shape:
        raise ValueError(f"pred, true: need the same shape, got {p.shape} and {t.shape}")
    for name, a in (("pred", p), ("true", t)):
        if a.size and (a.min() < 0 or a.max() >= n_classes or not np.issubdtype(a.dtype, np.integer)):
            raise ValueError(f"{name}: needs integer labels in [0, {n_classes}), got {a.dtype} in "
                             f"[{a.min()}, {a.max()}]")
    conf = np.zeros((n_classes, n_classes), np.int64)
    np.add.at(conf, (t.astype(np.int64), p.astype(np.int64)), 1)
    return conf


def segmentation_metrics(conf) -> dict:
    """Overall accuracy (Eq. 4.16), average class accuracy (Eq. 4.17) and IoU (Eq. 4.18).

    With :math:`TP_l = C_{ll}`, :math:`FN_l = \\sum_{b \\ne l} C_{lb}`, :math:`FP_l = \\sum_{a \\ne l} C_{al}`:

    .. math:: \\text{overall} = \\frac{\\sum_l TP_l}{\\sum_l (TP_l + FN_l)}, \\qquad
              \\text{average} = \\frac{1}{|L|} \\sum_l \\frac{TP_l}{TP_l + FN_l}, \\qquad
              \\text{IoU} = \\frac{1}{|L|} \\sum_l \\frac{TP_l}{TP_l + FN_l + FP_l}

    Convention: a label with no true points (TP + FN = 0) has no class accuracy and one that
    appears neither in the truth nor in the prediction no IoU; the means run over the labels
    where they are defined (with every label present, as here, over all |L|).

    Parameters
    ----------
    conf : array_like (K, K)
        Confusion matrix, rows = truth (:func:`confusion_matrix`).

    Returns
    -------
    dict
        ``overall``, ``average``, ``iou`` (means), ``class_accuracy`` and ``class_iou`` (lists
        with None where undefined), ``tp``, ``fn``, ``fp``.

    Raises
    ------
    ValueError
        If ``conf`` is not square, negative, or empty.

    Thesis: §4.4.3, Eq. (4.16)-(4.18)
    """
    c = np.asarray(conf, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or (c < 0).any() or c.sum() == 0:
        raise ValueError(f"conf: needs a non-negative, non-zero square matrix, got shape {c.shape}")
    tp = np.diag(c)
    fn = c.sum(1) - tp
    fp = c.sum(0) - tp
    acc = [float(tp[k] / (tp[k] + fn[k])) if tp[k] + fn[k] > 0 else None for k in range(len(tp))]
    iou = [float(tp[k] / (tp[k] + fn[k] + fp[k])) if tp[k] + fn[k] + fp[k] > 0 else None for k in range(len(tp))]
    return dict(overall=float(tp.sum() / (tp + fn).sum()),
                average=float(np.mean([a for a in acc if a is not None])),
                iou=float(np.mean([u for u in iou if u is not None])),
                class_accuracy=acc, class_iou=iou,
                tp=tp.astype(int).tolist(), fn=fn.astype(int).tolist(), fp=fp.astype(int).tolist())


@torch.no_grad()
def predict_points(model: models.SegmentationUNet, sample: FacadeSample) -> np.ndarray:
    """Per-point labels of one facade: the U-net's per-voxel argmax, back-projected by the leaf lookup.

    .. math:: \\hat l_i = \\arg\\max_k z_{v_i, k}

    Parameters
    ----------
    model : SegmentationUNet
        OctNet or dense twin (evaluated in eval mode; its mode is restored).
    sample : FacadeSample

    Returns
    -------
    ndarray (P,) int64

    Thesis: §4.4.3 (Metrics: "we back-project the per-voxel semantic class estimates to the input 3D point cloud")
    """
    if not isinstance(model, models.SegmentationUNet):
        raise TypeError(f"model: needs a SegmentationUNet, got {type(model).__name__}")
    was = model.training
    model.eval()
    try:
        o = sample.octree
        dt = next(model.parameters()).dtype
        o = o.with_data(o.data.to(dt))
        out = model(model_input(o, model.octree))
        return models.leaf_lookup(out, sample.voxels).argmax(1).numpy()
    finally:
        model.train(was)


def evaluate(model: models.SegmentationUNet, dataset: FacadeSet) -> dict:
    """Eq. (4.16)-(4.18) over all points of all facades of ``dataset`` (one confusion matrix).

    .. math:: C = \\sum_s C^{(s)}, \\qquad \\text{metrics} = \\text{Eq. (4.16)-(4.18)}(C)

    Parameters
    ----------
    model : SegmentationUNet
    dataset : FacadeSet
        Unrotated samples are used (epoch 0 of a test set with ``rotate=0``).

    Returns
    -------
    dict
        :func:`segmentation_metrics` plus ``confusion``.

    Thesis: §4.4.3, Eq. (4.16)-(4.18), Fig. 4.25
    """
    conf = np.zeros((N_CLASSES, N_CLASSES), np.int64)
    for i in range(len(dataset)):
        s = dataset[i]
        conf += confusion_matrix(predict_points(model, s), s.labels.numpy())
    m = segmentation_metrics(conf)
    m["confusion"] = conf.tolist()
    return m


# ----------------------------------------------------------------------------- training
@dataclass
class SegConfig:
    """One segmentation training run (every field is a CLI option).

    .. math:: \\theta_{t+1} = \\mathrm{Adam}(\\theta_t, \\nabla_\\theta L_{\\mathcal{B}_t}(\\theta_t), \\eta)

    Attributes
    ----------
    resolution : int
        R (a multiple of 32 for the 3-level U-net).
    arch : {"octnet", "dense"}
    epochs, seed, batch : int
        Thesis: 10 epochs, batch 4.
    lr : float
        η (thesis: 10⁻³, constant).
    n_train, n_test, n_points : int
        Training / test facades and points per facade.
    rotate : float
        Max. training rotation about the vertical, degrees.
    widths : tuple of int
        U-net channels per level.
    ckpt_every : int
    max_steps : int or None
        Stop (checkpointed) after this many steps -- an interruption, for tests.

    Thesis: §4.4.3 (Experimental Set-Up)
    """

    resolution: int = 64
    arch: str = "octnet"
    epochs: int = 10
    seed: int = 0
    batch: int = 4
    lr: float = 1e-3
    n_train: int = 48
    n_test: int = 12
    n_points: int = 40_000
    rotate: float = 5.0
    widths: tuple = models.SEG_WIDTHS
    ckpt_every: int = 10
    max_steps: int | None = None

    def __post_init__(self):
        if self.arch not in ARCHS:
            raise ValueError(f"arch: must be one of {ARCHS}, got {self.arch!r}")
        k = 8 * 2 ** (len(self.widths) - 1)
        if isinstance(self.resolution, bool) or not isinstance(self.resolution, int) or self.resolution < k \
                or self.resolution % k:
            raise ValueError(f"resolution: needs a positive multiple of {k} for {len(self.widths)} levels, "
                             f"got {self.resolution!r}")
        for name in ("epochs", "batch", "ckpt_every", "n_train", "n_test", "n_points"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: needs a positive int, got {v!r}")
        if not self.lr > 0 or not self.rotate >= 0:
            raise ValueError(f"lr, rotate: need lr > 0 and rotate >= 0, got {self.lr}, {self.rotate}")
        self.widths = tuple(int(w) for w in self.widths)

    @property
    def name(self) -> str:
        """Run name, e.g. ``segmentation-octnet-r64-s0``."""
        return f"segmentation-{self.arch}-r{self.resolution}-s{self.seed}"

    def resume_key(self) -> dict:
        """The fields a checkpoint must share to be resumed (all but epochs, max_steps, ckpt_every)."""
        d = dataclasses.asdict(self)
        for k in ("epochs", "max_steps", "ckpt_every"):
            d.pop(k)
        d["widths"] = list(d["widths"])
        return d


def datasets(cfg: SegConfig, progress: bool = False) -> tuple[FacadeSet, FacadeSet]:
    """Training facades (seeds 0 … n_train-1, rotated) and test facades (seeds from :data:`TEST_SEED0`).

    .. math:: \\mathcal{D}_\\text{train} = \\{s\\}_{s < n_\\text{train}}, \\qquad
              \\mathcal{D}_\\text{test} = \\{10^5 + s\\}_{s < n_\\text{test}}

    Parameters
    ----------
    cfg : SegConfig
    progress : bool

    Returns
    -------
    train_set, test_set : FacadeSet

    Thesis: §4.4.3 ("a defined train/test split")
    """
    train = FacadeSet(range(cfg.n_train), cfg.resolution, cfg.n_points, cfg.rotate, progress)
    test = FacadeSet(range(TEST_SEED0, TEST_SEED0 + cfg.n_test), cfg.resolution, cfg.n_points, 0.0, progress)
    return train, test


def _results(cfg: SegConfig, state: dict, model, interrupted: bool, weights_file: Path, t_wall: float) -> dict:
    """The results dict of a run (also written after every epoch, so a killed run leaves its last epoch)."""
    ev = state.get("final_eval") or {}
    times = np.asarray(state["step_times"][2:] or state["step_times"] or [float("nan")])
    results = dict(run=cfg.name, config=cfg.resume_key() | dict(epochs=cfg.epochs), interrupted=interrupted,
                   epochs_done=state["epoch"], steps=state["global_step"], threads=torch.get_num_threads(),
                   classes=list(facades.CLASSES), parameters=models.parameter_count(model),
                   train_time_s=round(state["train_time_s"], 2), step_time_s_median=float(np.median(times)),
                   history=state["history"], weights=str(weights_file),
                   command=" ".join(sys.argv) if sys.argv else "", torch=torch.__version__,
                   finished_utc=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                   session_wall_s=round(time.perf_counter() - t_wall, 1))
    results.update(ev)
    return results


def run(cfg: SegConfig, train_set: FacadeSet, test_set: FacadeSet, out_dir: str | os.PathLike | None,
        ckpt_dir: str | os.PathLike | None = None, progress: bool = True, log=print) -> dict:
    """Train the U-net (resuming from a checkpoint if there is one), evaluate every epoch, write results.

    .. math:: \\theta^\\star = \\mathrm{Adam}^{E \\lfloor n / B \\rfloor}(\\theta_0), \\qquad
              \\text{results} = \\text{Eq. (4.16)-(4.18)}(f_{\\theta^\\star}, \\text{test})

    Parameters
    ----------
    cfg : SegConfig
    train_set, test_set : FacadeSet
    out_dir : path-like or None
        Where ``<run>.json`` goes (atomically); None: nothing written.
    ckpt_dir : path-like, optional
        Checkpoints and final weights (``<run>.weights.pt``); default
        :func:`thesislib.octree.train.default_ckpt_dir`.
    progress : bool
        tqdm bar per epoch.
    log : callable
        One line per epoch.

    Returns
    -------
    dict
        The results; ``"interrupted": True`` if ``cfg.max_steps`` stopped the run.

    Raises
    ------
    ValueError
        If the training set is smaller than a batch or a checkpoint belongs to another configuration.

    Thesis: §4.4.3 (10 epochs, batch 4, Adam, constant learning rate 10⁻³, per-voxel cross-entropy)
    """
    if len(train_set) < cfg.batch:
        raise ValueError(f"train_set: {len(train_set)} facades, fewer than one batch of {cfg.batch}")
    ckpt_dir = Path(ckpt_dir) if ckpt_dir is not None else default_ckpt_dir()
    ckpt_file, weights_file = ckpt_dir / f"{cfg.name}.ckpt.pt", ckpt_dir / f"{cfg.name}.weights.pt"
    torch.manual_seed(cfg.seed)
    octree = cfg.arch == "octnet"
    model = models.SegmentationUNet(IN_CHANNELS, N_CLASSES, cfg.widths, octree)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    state = new_state()
    resumed = load_checkpoint(ckpt_file, cfg.resume_key(), model, opt)
    if resumed is not None:
        state = resumed
        log(f"[{cfg.name}] resumed at epoch {state['epoch']} step {state['step']} ({ckpt_file})")

    def save_ckpt():
        save_checkpoint(ckpt_file, cfg.resume_key(), model, opt, state)

    n_batches = len(train_set) // cfg.batch
    interrupted = False
    t_wall = time.perf_counter()
    while state["epoch"] < cfg.epochs and not interrupted:
        epoch = state["epoch"]
        order = batch_order(len(train_set), cfg.batch, cfg.seed, epoch)
        model.train()

        def step(t):
            b = collate([train_set.item(i, epoch) for i in order[t]])
            return voxel_loss(model(model_input(b.octree, octree)), b.voxels, b.voxel_labels)

        interrupted = epoch_steps(state, n_batches, step, opt, max_steps=cfg.max_steps, ckpt_every=cfg.ckpt_every,
                                  save=save_ckpt, progress=progress, desc=f"{cfg.name} ep {epoch + 1}/{cfg.epochs}")
        if interrupted:
            save_ckpt()
            break
        te = time.perf_counter()
        ev = evaluate(model, test_set)
        rec = dict(epoch=epoch + 1, train_loss=float(np.mean(state["epoch_losses"])), overall=ev["overall"],
                   average=ev["average"], iou=ev["iou"], eval_s=round(time.perf_counter() - te, 2),
                   train_time_s=round(state["train_time_s"], 2))
        state["history"].append(rec)
        log(f"[{cfg.name}] " + " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in rec.items()))
        end_epoch(state, ev)
        save_ckpt()
        if out_dir is not None and state["epoch"] < cfg.epochs:   # partial results, in case the run is stopped
            atomic_write_bytes(Path(out_dir) / f"{cfg.name}.json", (json.dumps(
                _results(cfg, state, model, True, weights_file, t_wall), indent=1) + "\n").encode())

    results = _results(cfg, state, model, interrupted, weights_file, t_wall)
    if not interrupted:
        atomic_write_bytes(weights_file, _torch_bytes(dict(
            state_dict=model.state_dict(), task="segmentation", resolution=cfg.resolution, arch=cfg.arch,
            classes=list(facades.CLASSES), widths=list(cfg.widths), in_channels=IN_CHANNELS,
            config=cfg.resume_key() | dict(epochs=cfg.epochs))))
    if out_dir is not None:
        atomic_write_bytes(Path(out_dir) / f"{cfg.name}.json", (json.dumps(results, indent=1) + "\n").encode())
    return results


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m thesislib.octree.train_segmentation --res R --arch A --epochs E --out DIR``.

    .. math:: \\text{argv} \\mapsto \\texttt{run}(\\text{SegConfig}(\\ldots))

    Parameters
    ----------
    argv : sequence of str, optional

    Returns
    -------
    int
        Exit status.

    Thesis: §4.4.3 (Experimental Set-Up)
    """
    p = argparse.ArgumentParser(prog="python -m thesislib.octree.train_segmentation",
                                description=__doc__.split("\n")[0])
    d = SegConfig()
    p.add_argument("--res", type=int, required=True)
    p.add_argument("--arch", choices=ARCHS, default="octnet")
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch", type=int, default=d.batch)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--n-train", type=int, default=d.n_train)
    p.add_argument("--n-test", type=int, default=d.n_test)
    p.add_argument("--n-points", type=int, default=d.n_points)
    p.add_argument("--rotate", type=float, default=d.rotate)
    p.add_argument("--widths", type=int, nargs="+", default=list(d.widths))
    p.add_argument("--ckpt-every", type=int, default=d.ckpt_every)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--out", required=True, help="folder of the results JSON")
    p.add_argument("--ckpt-dir", default=None)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    cfg = SegConfig(a.res, a.arch, a.epochs, a.seed, a.batch, a.lr, a.n_train, a.n_test, a.n_points, a.rotate,
                    tuple(a.widths), a.ckpt_every, a.max_steps)
    train_set, test_set = datasets(cfg, progress=not a.no_progress)
    run(cfg, train_set, test_set, a.out, a.ckpt_dir, progress=not a.no_progress, log=lambda s: print(s, flush=True))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
