"""The OctNet ResNet of Fig. 4.13 and its dense twin, for classification and orientation (§4.4.1-4.4.2).

One class builds both networks: ``octree=True`` uses the layers of :mod:`thesislib.octree.nn`
and takes a :class:`thesislib.octree.fast.GridOctree`, ``octree=False`` uses ``nn.Conv3d``,
``nn.BatchNorm3d``, ``nn.MaxPool3d`` on the dense occupancy tensor (N, 1, R, R, R). The
parameters and buffers have the same names and shapes, so one ``state_dict`` loads into both
(:func:`dense_twin`).

**Fixed parameter count at every resolution (the thesis's set-up for Fig. 4.17).** §4.4.1:
"we keep the number of network parameters constant but change the number of pooling
operations"; Fig. 4.13: the last pooling has stride 4 at 256³ and 2 at 128³, and each halving
of the input resolution removes one pooling layer. So the last feature grid is 8³ at every
input resolution R = 8·2^k, and the layers after it see the same grid and channels. Here:
a stem 3³ conv 1 → 8, four stages of 8, 16, 32, 64 channels (a 3³ conv where the width
changes, then one residual unit, Fig. 4.13a), a 2³ max pooling after each of the first k
stages (k = log2(R/8); at 256³ the last stage pools twice, i.e. stride 4), then a global
pooling over the 8³ grid and one linear layer. No layer's size depends on R, so
:func:`parameter_count` is the same (378,794 for 10 classes) from 8³ to 256³.
Where this differs from the thesis: OctNet's classifiers flatten the final 8³ grid into
fully connected layers; this companion pools it globally (max, :class:`~thesislib.octree.nn.OctGlobalPool`),
which keeps the count fixed as well, with ~10x fewer parameters for the 800 training shapes
of the ModelNet10 subset used here.

Orientation (§4.4.2, Eq. 4.15): :class:`OrientationResNet` is the same network with 4
outputs normalised to a unit quaternion, trained with the mean squared error.

Segmentation (§4.4.3, Fig. 4.24): :class:`SegmentationUNet` is the U-shaped OctNet (encoder with
grid pooling, decoder with guided unpooling into the encoder's structure and skip connections),
with its dense twin through :func:`dense_twin`; :func:`leaf_lookup` reads each point's leaf value
(the back-projection of per-voxel outputs to the points).

Thesis: §4.4.1 (Fig. 4.13, Fig. 4.17), §4.4.2.1 (Eq. 4.15), §4.4.3 (Fig. 4.24)
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from thesislib.octree import fast
from thesislib.octree import nn as onn

STAGES = (8, 16, 32, 64)
N_CLASSES = 10
TASKS = ("classification", "orientation")


# ----------------------------------------------------------------------------- layers
class _Layers:
    """The layer types of one representation (dense or octree), so one class builds both nets."""

    def __init__(self, octree: bool):
        self.octree = octree
        self.conv = onn.OctConv3d if octree else (lambda ci, co: nn.Conv3d(ci, co, 3, padding=1))
        self.bn = onn.OctBatchNorm if octree else nn.BatchNorm3d
        self.relu = onn.OctReLU if octree else nn.ReLU
        self.pool = (lambda: onn.OctGridPool("max")) if octree else (lambda: nn.MaxPool3d(2))


def _add(a, b):
    if isinstance(a, fast.GridOctree):
        return fast.GridOctree(a.trees, a.data + b.data, a.prefix_leafs, a.grid)
    return a + b


class ResidualUnit(nn.Module):
    """conv-bn-relu-conv-bn + identity, relu (Fig. 4.13a); dense or octree layers.

    .. math:: y = \\mathrm{relu}\\bigl(x + \\mathrm{bn}_2(W_2 \\star \\mathrm{relu}(\\mathrm{bn}_1(W_1 \\star x)))\\bigr)

    Parameters
    ----------
    c : int
        Channels (input = output).
    layers : _Layers
        Which layer types to use (octree or dense).

    Thesis: §4.4.1, Fig. 4.13a
    """

    def __init__(self, c: int, layers: _Layers):
        super().__init__()
        self.conv1, self.bn1, self.relu1 = layers.conv(c, c), layers.bn(c), layers.relu()
        self.conv2, self.bn2, self.relu2 = layers.conv(c, c), layers.bn(c), layers.relu()

    def forward(self, x):
        y = self.bn2(self.conv2(self.relu1(self.bn1(self.conv1(x)))))
        return self.relu2(_add(y, x))


class _DenseGlobalPool(nn.Module):
    def __init__(self, mode: str):
        super().__init__()
        self.mode = mode

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.amax(x, dim=(2, 3, 4)) if self.mode == "max" else x.mean(dim=(2, 3, 4))


def pool_schedule(resolution: int) -> tuple[int, ...]:
    """Number of 2³ max poolings after each of the four stages, so that the last grid is 8³.

    .. math:: k = \\log_2(R / 8), \\qquad p_i = [k \\ge i] \\ (i = 1, 2, 3), \\qquad
              p_4 = \\max(k - 3, 0), \\qquad R / 2^{\\sum_i p_i} = 8

    Parameters
    ----------
    resolution : int
        Input grid size R = 8·2^k (8, 16, ..., 256, ...).

    Returns
    -------
    tuple of int
        Poolings per stage, e.g. (1, 1, 0, 0) at 32³ and (1, 1, 1, 2) at 256³ (stride 4 in the
        last stage, as Fig. 4.13b).

    Raises
    ------
    ValueError
        If R is not 8 times a power of two.

    Thesis: §4.4.1, Fig. 4.13b-g (one pooling less per halving of the resolution)
    """
    if isinstance(resolution, bool) or not isinstance(resolution, int) or resolution < 8 \
            or resolution % 8 or (resolution // 8) & (resolution // 8 - 1):
        raise ValueError(f"resolution: needs 8 times a power of two (8, 16, 32, ...), got {resolution!r}")
    k = int(math.log2(resolution // 8))
    return tuple(1 if k > i else 0 for i in range(3)) + (max(k - 3, 0),)


class ShapeResNet(nn.Module):
    """The ResNet of Fig. 4.13 with the same parameter count at every input resolution.

    Stem 3³ conv 1 → 8, four stages (8, 16, 32, 64 channels: a 3³ conv where the width changes
    and one residual unit), 2³ max poolings per :func:`pool_schedule` (last grid 8³), global
    pooling and a linear layer to ``n_outputs`` logits:

    .. math:: z = W_\\text{fc}\\, \\mathrm{pool}_{8^3}\\bigl(f_4 \\circ \\cdots \\circ f_1(W_0 \\star x)\\bigr) + b_\\text{fc}

    Parameters
    ----------
    resolution : int
        Input grid size R (8·2^k).
    octree : bool
        True: OctNet (input a GridOctree with C = 1); False: the dense twin (input a tensor
        (N, 1, R, R, R)), same parameter names.
    n_outputs : int
        Logits (10 classes for ModelNet10).
    global_pool : {"max", "avg"}
        Pooling over the last 8³ grid (:class:`thesislib.octree.nn.OctGlobalPool`).

    Thesis: §4.4.1, Fig. 4.13
    """

    task = "classification"

    def __init__(self, resolution: int, octree: bool = True, n_outputs: int = N_CLASSES,
                 global_pool: str = "max"):
        super().__init__()
        schedule = pool_schedule(resolution)
        if isinstance(n_outputs, bool) or not isinstance(n_outputs, int) or n_outputs < 1:
            raise ValueError(f"n_outputs: needs a positive int, got {n_outputs!r}")
        fast._mode(global_pool, fast.POOL_MODES)
        L = _Layers(octree)
        self.resolution, self.octree, self.n_outputs, self.global_pool = resolution, octree, n_outputs, global_pool
        self.stem = L.conv(1, STAGES[0])
        blocks, c_prev = [], STAGES[0]
        for c, n_pool in zip(STAGES, schedule):
            mods = [] if c == c_prev else [L.conv(c_prev, c)]
            mods.append(ResidualUnit(c, L))
            mods.extend(L.pool() for _ in range(n_pool))
            blocks.append(nn.Sequential(*mods))
            c_prev = c
        self.stages = nn.Sequential(*blocks)
        self.pool = onn.OctGlobalPool(global_pool) if octree else _DenseGlobalPool(global_pool)
        self.fc = nn.Linear(STAGES[-1], n_outputs)

    def _check_input(self, x) -> None:
        r = self.resolution
        if self.octree:
            if not isinstance(x, fast.GridOctree):
                raise TypeError(f"x: the OctNet needs a GridOctree, got {type(x).__name__}")
            if x.grid[1:] != (r // 8,) * 3 or x.channels != 1:
                raise ValueError(f"x: needs a GridOctree of grid (N, {r // 8}, {r // 8}, {r // 8}) with 1 "
                                 f"channel (R = {r}), got grid {x.grid} with {x.channels} channels")
        else:
            if not isinstance(x, torch.Tensor):
                raise TypeError(f"x: the dense twin needs a tensor (N, 1, {r}, {r}, {r}), got {type(x).__name__}")
            if x.dim() != 5 or tuple(x.shape[1:]) != (1, r, r, r):
                raise ValueError(f"x: needs shape (N, 1, {r}, {r}, {r}), got {tuple(x.shape)}")

    def features(self, x) -> torch.Tensor:
        """Globally pooled features (N, 64) of the last 8³ grid."""
        self._check_input(x)
        return self.pool(self.stages(self.stem(x)))

    def forward(self, x) -> torch.Tensor:
        return self.fc(self.features(x))


class OrientationResNet(ShapeResNet):
    """Fig. 4.13's network with 4 outputs normalised to a unit quaternion (orientation, §4.4.2).

    .. math:: \\hat q = \\frac{z}{\\lVert z \\rVert_2}, \\qquad z = \\mathrm{ShapeResNet}(x) \\in \\mathbb{R}^4,
              \\qquad L = \\frac{1}{N} \\sum_n \\lVert \\hat q_n - q_n \\rVert_2^2

    Quaternions are (w, x, y, z) with w ≥ 0 for the targets; for rotations within ±15° per
    axis the MSE approximates the angle of Eq. (4.15)
    (:func:`thesislib.octree.modelnet.angular_error`).

    Parameters
    ----------
    resolution : int
        Input grid size R.
    octree : bool
        OctNet or dense twin.
    global_pool : {"max", "avg"}
        As :class:`ShapeResNet`.

    Thesis: §4.4.2.1, Eq. (4.15), Fig. 4.20
    """

    task = "orientation"

    def __init__(self, resolution: int, octree: bool = True, global_pool: str = "max"):
        super().__init__(resolution, octree, 4, global_pool)

    def forward(self, x) -> torch.Tensor:
        return F.normalize(super().forward(x), dim=1, eps=1e-12)


def build(task: str, resolution: int, octree: bool = True) -> ShapeResNet:
    """The network of a task: :class:`ShapeResNet` (10 classes) or :class:`OrientationResNet`.

    .. math:: f_\\theta : x \\mapsto z \\in \\mathbb{R}^{10} \\text{ (logits) or } \\hat q \\in S^3

    Parameters
    ----------
    task : {"classification", "orientation"}
    resolution : int
        R.
    octree : bool
        OctNet or dense twin.

    Returns
    -------
    ShapeResNet

    Thesis: §4.4.1 (Fig. 4.13), §4.4.2.1
    """
    if task not in TASKS:
        raise ValueError(f"task: must be one of {TASKS}, got {task!r}")
    return ShapeResNet(resolution, octree) if task == "classification" else OrientationResNet(resolution, octree)


def dense_twin(model: ShapeResNet) -> ShapeResNet:
    """The other representation's network with the same weights (OctNet ↔ dense twin).

    .. math:: \\theta_\\text{dense} = \\theta_\\text{oct} \\quad (\\text{one state\\_dict})

    Parameters
    ----------
    model : ShapeResNet or SegmentationUNet
        An OctNet or dense network.

    Returns
    -------
    ShapeResNet or SegmentationUNet
        Same class, resolution and weights, ``octree`` flipped, same train/eval mode and dtype.

    Thesis: §4.4.1 (OctNet vs DenseNet at equal parameters, Fig. 4.15-4.17)
    """
    if isinstance(model, SegmentationUNet):
        return _unet_twin(model)
    if not isinstance(model, ShapeResNet):
        raise TypeError(f"model: needs a ShapeResNet or SegmentationUNet, got {type(model).__name__}")
    kw = dict(resolution=model.resolution, octree=not model.octree, global_pool=model.global_pool)
    twin = OrientationResNet(**kw) if isinstance(model, OrientationResNet) else ShapeResNet(n_outputs=model.n_outputs, **kw)
    p = next(model.parameters())
    twin.to(p.dtype)
    twin.load_state_dict(model.state_dict())
    return twin.train(model.training)


def parameter_count(model: nn.Module) -> int:
    """Number of trainable parameters :math:`|\\theta| = \\sum_p \\mathrm{numel}(p)`.

    Parameters
    ----------
    model : nn.Module

    Returns
    -------
    int

    Thesis: §4.4.1 (the number of network parameters is fixed across resolutions)
    """
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def model_input(batch: fast.GridOctree, octree: bool):
    """The input a network of either kind takes from a collated batch of grid-octrees.

    .. math:: x = O \\ (\\text{OctNet}), \\qquad x = \\mathrm{oc2ten}(O) \\ (\\text{dense twin})

    Parameters
    ----------
    batch : GridOctree
        N occupancy octrees with C = 1 (e.g. from ``modelnet.collate``).
    octree : bool
        True: return ``batch``; False: its dense tensor (N, 1, R, R, R).

    Returns
    -------
    GridOctree or Tensor

    Thesis: §4.3.1.2, Eq. (4.6) (oc2ten); §4.4.1 (the same occupancy grids for both nets)
    """
    if not isinstance(batch, fast.GridOctree):
        raise TypeError(f"batch: needs a GridOctree, got {type(batch).__name__}")
    return batch if octree else fast.to_dense(batch)


# ----------------------------------------------------------------------------- synchronised BN (DDP)
class _AllReduceSum(torch.autograd.Function):
    """Sum over the ranks; its adjoint is again the sum over the ranks (of the upstream gradients)."""

    @staticmethod
    def forward(ctx, t):
        import torch.distributed as dist

        t = t.clone()
        dist.all_reduce(t)
        return t

    @staticmethod
    def backward(ctx, g):
        import torch.distributed as dist

        g = g.clone().contiguous()
        dist.all_reduce(g)
        return g


def _sync_moments(x: torch.Tensor, vol: torch.Tensor | None):
    """All-reduced (Σ w, Σ w x, Σ w x²) over every rank's rows of x (M, C), autograd-aware."""
    c = x.shape[1]
    if vol is None:
        s = torch.cat([x.new_tensor([float(x.shape[0])]), x.sum(0), (x * x).sum(0)])
    else:
        w = vol[:, None]
        s = torch.cat([vol.sum().reshape(1), (w * x).sum(0), (w * x * x).sum(0)])
    s = _AllReduceSum.apply(s)
    m = s[0]
    mean = s[1:1 + c] / m
    return m, mean, s[1 + c:] / m - mean * mean


def _distributed() -> bool:
    import torch.distributed as dist

    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def _update_running(bn, m, mean, var) -> None:
    with torch.no_grad():
        bn.num_batches_tracked += 1
        unbiased = var * (m / (m - 1)) if m > 1 else var
        bn.running_mean.mul_(1 - bn.momentum).add_(bn.momentum * mean.to(bn.running_mean.dtype))
        bn.running_var.mul_(1 - bn.momentum).add_(bn.momentum * unbiased.to(bn.running_var.dtype))


class OctSyncBatchNorm(onn.OctBatchNorm):
    """:class:`~thesislib.octree.nn.OctBatchNorm` with statistics over the global batch of all DDP ranks.

    .. math:: \\mu_c = \\frac{\\sum_r \\sum_{\\ell \\in r} |\\Omega_\\ell| O_{\\ell c}}{\\sum_r \\sum_{\\ell \\in r} |\\Omega_\\ell|},
              \\qquad \\sigma_c^2 = \\frac{\\sum_r \\sum_{\\ell} |\\Omega_\\ell| O_{\\ell c}^2}{\\sum_r \\sum_\\ell |\\Omega_\\ell|} - \\mu_c^2

    Without an initialised process group of more than one rank it is OctBatchNorm.

    Thesis: §4.4.1 (batch normalisation in the OctNet ResNet, Fig. 4.13; the batch split over processes)
    """

    def forward(self, o):
        if not (self.training and _distributed()):
            return super().forward(o)
        x = o.data
        m, mean, var = _sync_moments(x, fast.leaf_sizes(o).to(x.dtype).pow(3))
        _update_running(self, m, mean, var)
        y = (x - mean) / torch.sqrt(var + self.eps) * self.weight.to(x.dtype) + self.bias.to(x.dtype)
        return fast.GridOctree(o.trees, y.contiguous(), o.prefix_leafs, o.grid)


class DenseSyncBatchNorm3d(nn.BatchNorm3d):
    """``nn.BatchNorm3d`` with statistics over all DDP ranks on CPU (``nn.SyncBatchNorm`` needs a GPU).

    .. math:: \\mu_c = \\frac{\\sum_r \\sum_{n,v} x_{ncv}}{\\sum_r N_r V}, \\qquad
              \\sigma_c^2 = \\frac{\\sum_r \\sum_{n,v} x_{ncv}^2}{\\sum_r N_r V} - \\mu_c^2

    Thesis: §4.4.1 (batch normalisation of the dense twin, Fig. 4.13)
    """

    def forward(self, x):
        if not (self.training and _distributed()):
            return super().forward(x)
        c = x.shape[1]
        flat = x.transpose(0, 1).reshape(c, -1).T
        m, mean, var = _sync_moments(flat, None)
        _update_running(self, m, mean, var)
        shape = (1, c, 1, 1, 1)
        return (x - mean.view(shape)) / torch.sqrt(var.view(shape) + self.eps) * self.weight.view(shape) \
            + self.bias.view(shape)


def convert_sync_batchnorm(model: nn.Module) -> nn.Module:
    """Replace every OctBatchNorm / BatchNorm3d of ``model`` (in place) by its synchronised twin.

    .. math:: \\mathrm{BN}_\\text{local} \\mapsto \\mathrm{BN}_\\text{global batch}

    Parameters
    ----------
    model : nn.Module

    Returns
    -------
    nn.Module
        ``model``, with the same state_dict.

    Thesis: §4.4.1 (batch normalisation over the mini-batch, Fig. 4.13)
    """
    for name, child in model.named_children():
        if isinstance(child, (OctSyncBatchNorm, DenseSyncBatchNorm3d)):
            continue
        if isinstance(child, onn.OctBatchNorm):
            new = OctSyncBatchNorm(child.num_features, child.eps, child.momentum)
        elif isinstance(child, nn.BatchNorm3d):
            new = DenseSyncBatchNorm3d(child.num_features, child.eps, child.momentum)
        else:
            convert_sync_batchnorm(child)
            continue
        new.to(child.weight.dtype)
        new.load_state_dict(child.state_dict())
        new.train(child.training)
        setattr(model, name, new)
    return model


# ----------------------------------------------------------------------------- shipped weights
#: The shipped networks: name -> registered weight file (``thesislib.data``, sha256 in data/MANIFEST.md),
#: task, resolution and architecture. Cards: ``data/octnet/<name>.md``.
PRETRAINED: dict[str, dict] = {
    "modelnet10-32": dict(file="octnet/modelnet10-32.pt", task="classification", resolution=32, arch="octnet"),
    "modelnet10-chair-orientation-16": dict(file="octnet/modelnet10-chair-orientation-16.pt", task="orientation",
                                            resolution=16, arch="octnet"),
    "modelnet10-chair-orientation-32": dict(file="octnet/modelnet10-chair-orientation-32.pt", task="orientation",
                                            resolution=32, arch="octnet"),
    "modelnet10-chair-orientation-64": dict(file="octnet/modelnet10-chair-orientation-64.pt", task="orientation",
                                            resolution=64, arch="octnet"),
    "facade-unet-64": dict(file="octnet/facade-unet-64.pt", task="segmentation", resolution=64, arch="octnet"),
}


def pretrained(name: str) -> ShapeResNet:
    """A shipped network in eval mode, its weights verified by sha256 through the data registry.

    .. math:: f_{\\theta^\\star}, \\qquad \\theta^\\star = \\text{weights of } \\texttt{name}

    Parameters
    ----------
    name : str
        One of :data:`PRETRAINED` (e.g. ``"modelnet10-32"``).

    Returns
    -------
    ShapeResNet or SegmentationUNet
        In eval mode; ``model.classes`` holds the class names of a classifier (or the labels of
        the facade segmentation U-net, whose input resolution is ``model.resolution``).

    Raises
    ------
    ValueError
        For an unknown name (the message lists the known ones).
    thesislib.data.MissingDataError, thesislib.data.CorruptDataError
        If the weight file is missing or its sha256 differs from the manifest.

    Thesis: §4.4.1 (the trained ModelNet10 classifier, Fig. 4.17), §4.4.2.1, §4.4.3 (the facade U-net)
    """
    from thesislib import data as _data

    if name not in PRETRAINED:
        raise ValueError(f"name: unknown pretrained model {name!r}; known: {sorted(PRETRAINED)}")
    spec = PRETRAINED[name]
    return from_checkpoint(torch.load(_data.path(spec["file"]), map_location="cpu", weights_only=True))


def from_checkpoint(ck: dict) -> ShapeResNet:
    r"""The network of a weights dict written by the trainers (``<run>.weights.pt``), in eval mode.

    .. math:: (\text{task}, R, \text{arch}, \theta) \mapsto f_\theta

    Parameters
    ----------
    ck : dict
        Keys ``state_dict``, ``task``, ``resolution``, ``arch`` (``"octnet"`` or ``"dense"``),
        ``classes`` (optional for classifiers and orientation nets; segmentation also needs
        ``in_channels`` and ``widths``).

    Returns
    -------
    ShapeResNet or SegmentationUNet
        Weights loaded, eval mode, ``model.classes`` from ``ck`` (if it has them).

    Thesis: §4.4.1-§4.4.3 (the trained networks)
    """
    if ck["task"] == "segmentation":
        model = SegmentationUNet(int(ck["in_channels"]), len(ck["classes"]), tuple(ck["widths"]), ck["arch"] == "octnet")
        model.resolution = int(ck["resolution"])
    else:
        model = build(ck["task"], int(ck["resolution"]), ck["arch"] == "octnet")
    model.load_state_dict(ck["state_dict"])
    if "classes" in ck:
        model.classes = tuple(ck["classes"])
    return model.eval()


@torch.no_grad()
def classify(model: ShapeResNet, meshes, batch: int = 16) -> list[str]:
    """Class names for meshes in any pose and scale, through the training's input pipeline.

    Every mesh is normalised into the grid (bounding box centred, longest side R(1 - 1/16)),
    voxelized to surface occupancy and turned into a grid-octree
    (:func:`thesislib.octree.modelnet.preprocess`), then classified in eval mode:

    .. math:: \\hat y = \\arg\\max_k f_\\theta(O(\\mathcal{M}))_k

    Parameters
    ----------
    model : ShapeResNet
        A classifier (OctNet or dense twin), e.g. ``pretrained("modelnet10-32")``.
    meshes : trimesh.Trimesh or sequence of trimesh.Trimesh
        z is up (ModelNet's convention); any units.
    batch : int
        Meshes per forward pass.

    Returns
    -------
    list of str
        One of ``model.classes`` (default: :data:`thesislib.octree.modelnet.CLASSES`) per mesh.

    Raises
    ------
    TypeError
        If ``model`` is not a classifier or a mesh is not a ``trimesh.Trimesh``.
    ValueError
        As :func:`thesislib.octree.modelnet.preprocess` (e.g. empty or non-finite meshes).

    Thesis: §4.4.1 (3D shape classification)
    """
    import trimesh

    from thesislib.octree import modelnet

    if not isinstance(model, ShapeResNet) or isinstance(model, OrientationResNet):
        raise TypeError(f"model: needs a classification ShapeResNet, got {type(model).__name__}")
    classes = tuple(getattr(model, "classes", modelnet.CLASSES))
    if model.n_outputs != len(classes):
        raise TypeError(f"model: has {model.n_outputs} outputs but {len(classes)} class names")
    if isinstance(meshes, trimesh.Trimesh):
        meshes = [meshes]
    meshes = list(meshes)
    for i, m in enumerate(meshes):
        if not isinstance(m, trimesh.Trimesh):
            raise TypeError(f"meshes[{i}]: needs a trimesh.Trimesh, got {type(m).__name__}")
    dtype = next(model.parameters()).dtype
    was = model.training
    model.eval()
    out: list[str] = []
    try:
        for s in range(0, len(meshes), batch):
            o = modelnet.batch_octrees([modelnet.preprocess(m, model.resolution) for m in meshes[s:s + batch]])
            o = o.with_data(o.data.to(dtype))
            out.extend(classes[int(k)] for k in model(model_input(o, model.octree)).argmax(1))
    finally:
        model.train(was)
    return out


# ----------------------------------------------------------------------------- segmentation U-net (§4.4.3)
#: Channels per level of the segmentation U-net (level 0 = input resolution).
SEG_WIDTHS = (16, 32, 64)


class ConvBlock(nn.Module):
    """Two 3³ convolutions, each followed by batch normalisation and a ReLU (one U-net block).

    .. math:: y = \\mathrm{relu}(\\mathrm{bn}_2(W_2 \\star \\mathrm{relu}(\\mathrm{bn}_1(W_1 \\star x))))

    Parameters
    ----------
    c_in, c_out : int
        Input and output channels.
    layers : _Layers
        Which layer types to use (octree or dense).

    Thesis: §4.4.3, Fig. 4.24 ("each block comprises two convolution layers")
    """

    def __init__(self, c_in: int, c_out: int, layers: _Layers):
        super().__init__()
        self.conv1, self.bn1, self.relu1 = layers.conv(c_in, c_out), layers.bn(c_out), layers.relu()
        self.conv2, self.bn2, self.relu2 = layers.conv(c_out, c_out), layers.bn(c_out), layers.relu()

    def forward(self, x):
        return self.relu2(self.bn2(self.conv2(self.relu1(self.bn1(self.conv1(x))))))


class SegmentationUNet(nn.Module):
    """U-shaped OctNet for per-voxel labels: encoder with pooling, guided unpooling, skip connections.

    Level i (i = 0 … L-1, L = ``len(widths)``) runs a :class:`ConvBlock` with ``widths[i]``
    channels; the encoder pools 2³ after every level but the last; the decoder unpools with
    the *guide* of the encoder's feature octree at that level (so the output has exactly its
    structure, Fig. 4.10d), concatenates that skip feature map, and runs a block; a last 3³
    convolution gives ``n_classes`` logits per leaf of the input's structure:

    .. math:: e_0 = B^e_0(x), \\quad e_i = B^e_i(\\mathrm{pool}(e_{i-1})), \\quad
              d_{L-1} = e_{L-1}, \\quad d_i = B^d_i\\bigl([e_i, \\mathrm{unpool}_{e_i}(d_{i+1})]\\bigr), \\quad
              z = W_\\text{head} \\star d_0

    The dense twin (``octree=False``) uses ``Conv3d``/``BatchNorm3d``/``MaxPool3d``, nearest
    up-sampling and ``torch.cat`` with the same parameter names. On an octree whose every
    voxel is a finest-level leaf the two compute the same function.

    Where this differs from the thesis (Fig. 4.24: four encoder blocks with pooling): the
    default has L = 3 levels (two poolings) so that the architecture is the same at every input
    resolution from 32³ up (a 32³ grid-octree has a 4³ grid of shallow octrees, which can be
    grid-pooled twice); the thesis's height feature supplies the vertical context a deeper
    network would see. Widths (16, 32, 64) are sized for CPU training.

    Parameters
    ----------
    in_channels : int
        Input features per voxel (colour, normal, height and the occupancy indicator: 8).
    n_classes : int
        |L| logits per voxel.
    widths : sequence of int
        Channels per level; L = len(widths) >= 1 levels, L - 1 poolings.
    octree : bool
        True: OctNet on a GridOctree (grid divisible by 2^(L-1)); False: the dense twin on
        (N, C, R_d, R_h, R_w) with sides divisible by 2^(L-1).

    Raises
    ------
    ValueError
        For non-positive channel counts or an empty ``widths``.

    Thesis: §4.4.3, Fig. 4.24 (U-shaped network with guided unpooling and skip connections);
    §4.3.1.2, Eq. (4.13)-(4.14)
    """

    task = "segmentation"

    def __init__(self, in_channels: int = 8, n_classes: int = 6, widths: Sequence[int] = SEG_WIDTHS,
                 octree: bool = True):
        super().__init__()
        widths = tuple(widths)
        for name, v in (("in_channels", in_channels), ("n_classes", n_classes)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: needs a positive int, got {v!r}")
        if not widths or any(isinstance(w, bool) or not isinstance(w, int) or w < 1 for w in widths):
            raise ValueError(f"widths: needs a non-empty sequence of positive ints, got {widths!r}")
        L = _Layers(octree)
        self.in_channels, self.n_classes, self.widths, self.octree = in_channels, n_classes, widths, octree
        self.enc = nn.ModuleList([ConvBlock(c_in, c, L) for c_in, c in zip((in_channels,) + widths[:-1], widths)])
        self.dec = nn.ModuleList([ConvBlock(widths[i] + widths[i + 1], widths[i], L) for i in range(len(widths) - 1)])
        self.pool = L.pool()
        self.head = L.conv(widths[0], n_classes)

    @property
    def levels(self) -> int:
        """Number of resolution levels L (poolings: L - 1)."""
        return len(self.widths)

    def _check_input(self, x) -> None:
        k = 2 ** (self.levels - 1)
        if self.octree:
            if not isinstance(x, fast.GridOctree):
                raise TypeError(f"x: the OctNet U-net needs a GridOctree, got {type(x).__name__}")
            if x.channels != self.in_channels or any(g % k for g in x.grid[1:]):
                raise ValueError(f"x: needs {self.in_channels} channels and a grid (N, D, H, W) with D, H, W "
                                 f"divisible by {k}, got {x.channels} channels and grid {x.grid}")
        else:
            if not isinstance(x, torch.Tensor):
                raise TypeError(f"x: the dense U-net needs a tensor (N, C, D, H, W), got {type(x).__name__}")
            if x.dim() != 5 or x.shape[1] != self.in_channels or any(s % k for s in x.shape[2:]):
                raise ValueError(f"x: needs shape (N, {self.in_channels}, D, H, W) with sides divisible by {k}, "
                                 f"got {tuple(x.shape)}")

    def _unpool_cat(self, x, skip):
        if self.octree:
            data, trees, prefix = onn.GridUnpoolFunction.apply(x.data, x, skip)
            return fast.GridOctree(skip.trees, torch.cat([skip.data, data], 1), skip.prefix_leafs, skip.grid)
        return torch.cat([skip, F.interpolate(x, scale_factor=2, mode="nearest")], 1)

    def forward(self, x):
        self._check_input(x)
        skips = []
        for i, block in enumerate(self.enc):
            x = block(x)
            if i < self.levels - 1:
                skips.append(x)
                x = self.pool(x)
        for i in reversed(range(self.levels - 1)):
            x = self.dec[i](self._unpool_cat(x, skips[i]))
        return self.head(x)


def _unet_twin(model: SegmentationUNet) -> SegmentationUNet:
    twin = SegmentationUNet(model.in_channels, model.n_classes, model.widths, not model.octree)
    twin.to(next(model.parameters()).dtype)
    twin.load_state_dict(model.state_dict())
    return twin.train(model.training)


def _check_coords(coords, grid) -> torch.Tensor:
    """Voxel coordinates (P, 4) int64 (n, d, h, w) inside a grid (N, 8D, 8H, 8W); (P, 3) means n = 0."""
    c = torch.as_tensor(coords)
    if c.dtype.is_floating_point or c.dtype == torch.bool or c.dim() != 2 or c.shape[1] not in (3, 4):
        raise ValueError(f"coords: needs integer voxel coordinates of shape (P, 4) (n, d, h, w) or (P, 3), "
                         f"got {c.dtype} {tuple(c.shape)}")
    c = c.to(torch.int64)
    if c.shape[1] == 3:
        c = torch.cat([torch.zeros(len(c), 1, dtype=torch.int64), c], 1)
    n, d, h, w = grid
    hi = torch.tensor([n, 8 * d, 8 * h, 8 * w])
    bad = ((c < 0) | (c >= hi)).any(1)
    if bad.any():
        i = int(torch.nonzero(bad)[0])
        raise ValueError(f"coords: {int(bad.sum())} voxels lie outside the grid (N, 8D, 8H, 8W) = "
                         f"{tuple(hi.tolist())}, e.g. row {i} = {c[i].tolist()}")
    return c.contiguous()


def leaf_rows(o: fast.GridOctree, coords) -> torch.Tensor:
    """Data row of the leaf containing each voxel: the leaf lookup of OctNet's back-projection.

    .. math:: \\mathrm{row}(n, d, h, w) = \\mathrm{data\\_idx}(\\text{leaf of tree } (n, \\lfloor d/8 \\rfloor,
              \\lfloor h/8 \\rfloor, \\lfloor w/8 \\rfloor) \\text{ containing } (d, h, w) \\bmod 8)

    Parameters
    ----------
    o : GridOctree
        Grid (N, D, H, W).
    coords : Tensor or ndarray, shape (P, 4) or (P, 3)
        Integer voxel coordinates (n, d, h, w) in [0, N) x [0, 8D) x [0, 8H) x [0, 8W); (P, 3)
        means n = 0.

    Returns
    -------
    Tensor (P,) int64

    Raises
    ------
    TypeError
        If ``o`` is not a GridOctree.
    ValueError
        For float or mis-shaped coordinates, or voxels outside the grid (the first is named).

    Thesis: §4.3.1.1, Eq. (4.3) (data index of a cell); §4.4.3 (back-projection to the points)
    """
    if not isinstance(o, fast.GridOctree):
        raise TypeError(f"o: needs a GridOctree, got {type(o).__name__}")
    c = _check_coords(coords, o.grid)
    return fast._ext.voxel_rows(o.trees, o.prefix_leafs, list(o.grid), c)


def leaf_lookup(out, coords) -> torch.Tensor:
    """The value of each voxel's cell: per-point output of an OctNet (or a dense tensor's gather).

    .. math:: y_p = O[n_p, d_p, h_p, w_p] = O_{\\mathrm{row}(p)} \\ (\\text{GridOctree}), \\qquad
              y_p = T_{n_p, :, d_p, h_p, w_p} \\ (\\text{dense})

    Differentiable in ``out`` (an index into the leaf data or the tensor).

    Parameters
    ----------
    out : GridOctree or Tensor (N, C, D', H', W')
        Per-leaf values (e.g. the U-net's logits) or the dense twin's output.
    coords : Tensor or ndarray, shape (P, 4) or (P, 3)
        Integer voxel coordinates (n, d, h, w).

    Returns
    -------
    Tensor (P, C)

    Raises
    ------
    TypeError
        If ``out`` is neither a GridOctree nor a 5-d tensor.
    ValueError
        As :func:`leaf_rows`.

    Thesis: §4.4.3 ("we back-project the per-voxel semantic class estimates to the input 3D point cloud")
    """
    if isinstance(out, fast.GridOctree):
        return out.data[leaf_rows(out, coords)]
    if not isinstance(out, torch.Tensor) or out.dim() != 5:
        raise TypeError(f"out: needs a GridOctree or a tensor (N, C, D, H, W), got "
                        f"{getattr(out, 'shape', type(out).__name__)}")
    n, _, d, h, w = out.shape
    c = _check_coords(coords, (n, d / 8, h / 8, w / 8))
    return out[c[:, 0], :, c[:, 1], c[:, 2], c[:, 3]]
