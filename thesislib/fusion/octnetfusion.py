"""OctNetFusion: coarse-to-fine grid-octree networks with a learned structure (§4.3.2, §4.4.4.1).

The network of Fig. 4.27 is a pyramid of levels :math:`r_0 < r_1 = 2 r_0 < \\dots`. Level
:math:`l` takes the input encoding :math:`X_l` of the depth maps at resolution :math:`r_l`
(together with the features of level :math:`l-1`), runs an encoder–decoder of OctNet layers
(Fig. 4.28) and a single 3³ convolution that predicts the reconstruction :math:`R_l` (a TSDF
or occupancy logits) with a loss at that level. The *structure module* (Fig. 4.11) then
decides the octree of level :math:`l+1`: it unpools :math:`R_l`'s octree (every cell one level
shallower, Eq. 4.14) and splits to the finest level every cell within distance τ of the
surface of :math:`R_l` (Fig. 4.12, :func:`thesislib.octree.fast.split_surface`); the features
are unpooled *guided* into that structure (Fig. 4.10d).

Conventions chosen here (the thesis is silent or the OCR is ambiguous):

* **Coarsest level dense.** Level 0 runs the same layers as ``nn.Conv3d``/``nn.MaxPool3d``
  on a dense tensor (the original OctNetFusion code does the same: at the coarsest level the
  whole volume is near some surface, an octree would be fully split). Its features enter the
  octree world on the fully split structure, where ten2oc is exact. The dense and the octree
  layers have the same parameter names and shapes (:mod:`thesislib.octree.models`), so a
  level's weights initialise the next level (§4.4.4.4: "the other stages are initialized by
  the weights of the previous stage").
* **Structure chain.** :math:`S_0` is the fully split octree at :math:`r_0`;
  :math:`S_{l+1} = \\mathrm{split}_\\tau(\\mathrm{unpool}(\\mathrm{ten2oc}(Y_l, S_l)))` with
  :math:`Y_l = R_l` (prediction, test time) or :math:`Y_l = T_l` (ground truth, *teacher
  forcing* in training). τ is in voxels of level :math:`l+1`; the default τ = 4 is the TSDF
  truncation of Eq. (4.20) ("four voxels"), the value the thesis suggests for TSDF regression
  (§4.3.2: "τ could equal the truncation threshold"), so every voxel whose ground-truth TSDF is
  not truncated lies in a finest cell and the coarse cells hold the constant ±1 region.
* **Between levels** the decoder features (``width`` channels) are unpooled guided into
  :math:`S_{l+1}` and concatenated after the level's input encoding (pooled into
  :math:`S_{l+1}` by ten2oc, average), as the skip of Fig. 4.11 (the original code passes
  only the 1-channel prediction; passing the features is what Fig. 4.11 draws).
* **Encoder–decoder** (Fig. 4.28, widths of the original ``unetcat`` net scaled by ``width``
  = w; the original has w = 16): ``w→2w`` | pool | ``2w→2w→4w`` | pool | ``4w→4w→4w→4w`` |
  guided unpool, concat | ``8w→2w→2w`` | guided unpool, concat | ``4w→w→w``; every
  convolution 3³ followed by a ReLU; ``depth`` (number of poolings, default 2) can be 1 for
  grids too small for two grid poolings.
* **TSDF scale.** Targets and predictions are TSDF values divided by the truncation, i.e. in
  [-1, 1] (negative inside, the sign convention of Eq. 4.24); occupancy targets are {0, 1}.

Thesis: §4.3.2 (Fig. 4.11-4.12), §4.4.4.1 (Fig. 4.27-4.28), §4.4.4.3, §4.4.4.4
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from thesislib._validate import check_int, check_real
from thesislib.octree import fast
from thesislib.octree import nn as onn

OUTPUTS = ("tsdf", "occupancy")
#: Default split distance τ in voxels of the finer level (the TSDF truncation of Eq. 4.20).
TAU = 4.0


# ----------------------------------------------------------------------------- layers
class _Layers:
    """Layer factory of one representation (dense tensors or grid-octrees), same parameter names."""

    def __init__(self, octree: bool):
        self.octree = octree

    def conv(self, ci: int, co: int) -> nn.Module:
        return onn.OctConv3d(ci, co) if self.octree else nn.Conv3d(ci, co, 3, padding=1)

    def relu(self) -> nn.Module:
        return onn.OctReLU() if self.octree else nn.ReLU()

    def pool(self):
        return onn.OctGridPool("max") if self.octree else nn.MaxPool3d(2)


def _cat(a, b):
    if isinstance(a, fast.GridOctree):
        return onn.OctConcat()(a, b)
    return torch.cat([a, b], 1)


def _unpool(x, guide):
    if isinstance(x, fast.GridOctree):
        return onn.OctGridUnpool()(x, guide)
    return F.interpolate(x, scale_factor=2, mode="nearest")


def _cat_conv_relu(layer: "ConvReLU", a: fast.GridOctree, b: fast.GridOctree) -> fast.GridOctree:
    """``layer(cat(a, b))`` on octrees, without the concatenation: the sum of two convolutions.

    .. math:: \\phi\\bigl(W \\star [a, b] + c\\bigr) = \\phi\\bigl(W_{:, :C_a} \\star a + W_{:, C_a:} \\star b + c\\bigr)

    (a 3³ convolution, also the averaged one of Eq. 4.10, is linear in its input channels). The two
    convolutions save their own inputs for backward: ``b`` (the skip) is already kept by its ReLU and
    pooling, so the saved-for-backward set shrinks by the skip's copy in the concatenation (the largest
    tensor of a decoder stage: 2 C_k channels on the finest leaves). Equal to the concatenated
    convolution up to the order of the float sums over input channels; gradients per input channel
    are the same sums. Dense levels concatenate first (:class:`EncoderDecoder`): there the two
    convolutions would keep the dense unpooled features alive through both.

    Thesis: §4.3.1.2, Eq. (4.10) (linearity of the octree convolution); §4.4.4.1, Fig. 4.28 (skip concat)
    """
    fast._require_same_structure(a, b, "decoder skip")
    conv, ca = layer.conv, a.channels
    w = conv.weight.to(a.data.dtype)
    bias = None if conv.bias is None else conv.bias.to(a.data.dtype)
    y = onn.OctConv3dFunction.apply(b.data, w[:, ca:], bias, b)
    y = y + onn.OctConv3dFunction.apply(a.data, w[:, :ca], None, a)
    return layer.relu(fast.GridOctree(b.trees, y, b.prefix_leafs, b.grid))


class ConvReLU(nn.Sequential):
    """A 3³ convolution followed by a ReLU, dense or on grid-octrees.

    .. math:: y = \\max(0, W \\star x + b)

    Parameters
    ----------
    ci, co : int
        Input and output channels.
    layers : _Layers
        Dense (``nn.Conv3d``) or octree (:class:`thesislib.octree.nn.OctConv3d`) layers.

    Thesis: §4.4.4.1 ("All convolutional layers are followed by a ReLU")
    """

    def __init__(self, ci: int, co: int, layers: _Layers):
        super().__init__()
        self.conv = layers.conv(ci, co)
        self.relu = layers.relu()


class EncoderDecoder(nn.Module):
    """The encoder–decoder module of Fig. 4.28 (dense or OctNet layers, same parameter names).

    With widths :math:`c_k = w\\,2^k` and ``depth`` d poolings: ``enc0`` maps
    :math:`w \\to c_1`; encoder stage k = 1..d-1 pools and maps :math:`c_k \\to c_k \\to c_{k+1}`;
    the bottleneck pools and applies three :math:`c_d \\to c_d` convolutions; decoder stage k
    = d-1..0 unpools (guided by the structure of encoder stage k), concatenates the encoder
    features and maps :math:`2c_{k+1} \\to c_k \\to c_k`:

    .. math:: e_0 = \\phi(x), \\quad e_k = \\phi\\phi(\\mathrm{pool}(e_{k-1})), \\quad
              u_k = \\phi\\phi\\bigl([\\mathrm{unpool}_{e_k}(u_{k+1}),\\ e_k]\\bigr), \\quad y = u_0

    (φ = 3³ convolution + ReLU). d = 2, w = 16 is the original OctNetFusion net.

    Parameters
    ----------
    width : int
        w, the channels of the input and the output.
    octree : bool
        OctNet layers on :class:`thesislib.octree.fast.GridOctree` (True) or dense layers on
        (N, w, X, Y, Z) tensors (False).
    depth : int
        Number of 2³ (grid) poolings d >= 1 (default 2 as Fig. 4.28).

    Thesis: §4.4.4.1, Fig. 4.28
    """

    def __init__(self, width: int, octree: bool, depth: int = 2):
        super().__init__()
        self.width = check_int(width, "width", "EncoderDecoder", minimum=1)
        self.depth = check_int(depth, "depth", "EncoderDecoder", minimum=1)
        self.octree = bool(octree)
        L = _Layers(self.octree)
        c = [self.width * 2 ** k for k in range(self.depth + 1)]
        self.pool = L.pool()
        self.enc = nn.ModuleList([ConvReLU(c[0], c[1], L)])
        for k in range(1, self.depth):
            self.enc.append(nn.Sequential(ConvReLU(c[k], c[k], L), ConvReLU(c[k], c[k + 1], L)))
        d = self.depth
        self.bottleneck = nn.Sequential(*(ConvReLU(c[d], c[d], L) for _ in range(3)))
        self.dec = nn.ModuleList([nn.Sequential(ConvReLU(2 * c[k + 1], c[k], L), ConvReLU(c[k], c[k], L))
                                  for k in range(self.depth)])   # dec[k]: stage k

    def forward(self, x):
        skips = [self.enc[0](x)]
        for k in range(1, self.depth):
            skips.append(self.enc[k](self.pool(skips[-1])))
        u = self.bottleneck(self.pool(skips[-1]))
        for k in reversed(range(self.depth)):
            e = skips[k]
            if self.octree:
                first, second = self.dec[k]
                u = second(_cat_conv_relu(first, _unpool(u, e), e))
            else:       # concatenate first: the dense unpooled u must not outlive the cat (2w full volumes)
                u = self.dec[k](_cat(_unpool(u, e), e))
        return u


class FusionLevel(nn.Module):
    """One pyramid level: stem (C_in → w), encoder–decoder, and the 3³ reconstruction head.

    .. math:: F_l = \\mathrm{ED}_l\\bigl(\\phi(W^\\text{stem}_l \\star X_l)\\bigr), \\qquad
              R_l = W^\\text{head}_l \\star F_l + b_l

    (linear head: a TSDF, or occupancy logits whose sigmoid is the probability).

    Parameters
    ----------
    in_channels : int
        Channels of the level's input (encoding, plus the previous level's features).
    width : int
        w.
    octree : bool
        OctNet (True) or dense (False) layers.
    depth : int
        Poolings of the encoder–decoder.

    Thesis: §4.3.2, Fig. 4.11 (reconstruction R by a single convolution); §4.4.4.1, Fig. 4.27
    """

    def __init__(self, in_channels: int, width: int, octree: bool, depth: int = 2):
        super().__init__()
        L = _Layers(octree)
        self.in_channels = check_int(in_channels, "in_channels", "FusionLevel", minimum=1)
        self.octree = bool(octree)
        self.stem = ConvReLU(self.in_channels, width, L)
        self.body = EncoderDecoder(width, octree, depth)
        self.head = L.conv(width, 1)

    def forward(self, x):
        f = self.body(self.stem(x))
        return f, self.head(f)


def he_init_(module: nn.Module) -> nn.Module:
    """He initialisation of every 3³ convolution (normal, std √(2/(27·C_out)), zero bias), in place.

    .. math:: W \\sim \\mathcal{N}\\Bigl(0, \\frac{2}{k^3 C_\\text{out}}\\Bigr), \\qquad b = 0

    (the fan-out form of [103], as the original OctNetFusion code's ``net_he_init``).

    Parameters
    ----------
    module : nn.Module

    Returns
    -------
    nn.Module
        ``module``.

    Thesis: §4.4.4.4 ("initialize the first stage randomly according to the scheme proposed in [103]")
    """
    for m in module.modules():
        if isinstance(m, (nn.Conv3d, onn.OctConv3d)):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    return module


# ----------------------------------------------------------------------------- structure module
def full_structure(n: int, resolution: int) -> fast.GridOctree:
    """The fully split grid-octree (every cell a voxel) of N samples at resolution r.

    .. math:: \\Omega = \\{\\{v\\} : v \\in \\{0..r-1\\}^3\\}, \\qquad |\\Omega| = N r^3

    Parameters
    ----------
    n : int
        N.
    resolution : int
        r, a multiple of 8.

    Returns
    -------
    GridOctree
        float32 zero data with 1 channel.

    Raises
    ------
    ValueError
        If r is not a positive multiple of 8.

    Thesis: §4.3.1.1 (a shallow octree split to depth 3 is a dense 8³ block)
    """
    n = check_int(n, "n", "full_structure", minimum=1)
    r = check_int(resolution, "resolution", "full_structure", minimum=8)
    if r % 8:
        raise ValueError(f"full_structure: resolution must be a multiple of 8, got {r}")
    return fast.structure_from_finest_mask(torch.ones(n, r, r, r, dtype=torch.bool), 1)


def _surface_kind(output: str) -> tuple[str, float]:
    return ("tsdf", 0.0) if output == "tsdf" else ("occupancy", 0.5)


def next_structure(values: torch.Tensor, structure: fast.GridOctree, tau: float = TAU,
                   output: str = "tsdf") -> fast.GridOctree:
    """The structure module's split (Fig. 4.11-4.12): the octree of the next, twice finer level.

    .. math:: S_{l+1} = \\texttt{split\\_surface}_\\tau\\bigl(\\mathrm{unpool}(\\mathrm{ten2oc}(Y_l, S_l))\\bigr),
              \\qquad \\mathrm{mask}_v = [\\operatorname{dist}(v, \\partial Y_l) \\le \\tau]

    Unpooling makes every cell of :math:`S_l` one level shallower on the doubled grid
    (Eq. 4.14); every cell within Euclidean distance τ (voxels of level l+1) of the surface of
    :math:`Y_l` (the band of :func:`thesislib.octree.fast.split_surface`, computed without its dense
    distance transform) — its zero level set for a TSDF, the 0.5 level of the occupancy probability
    (``output="occupancy"``; pass probabilities) — is split to the finest level. With the
    ground truth :math:`Y_l = T_l` this is the teacher-forced structure, with the prediction
    :math:`Y_l = R_l` the test-time one. Not differentiable (a discrete decision).

    Parameters
    ----------
    values : Tensor, shape (N, 1, r, r, r) or (N, r, r, r)
        :math:`Y_l` on the dense grid of level l.
    structure : GridOctree
        :math:`S_l`, grid (N, r/8, r/8, r/8).
    tau : float
        τ >= 0 in voxels of level l+1.
    output : {"tsdf", "occupancy"}

    Returns
    -------
    GridOctree
        :math:`S_{l+1}` with grid (N, r/4, r/4, r/4) carrying the unpooled values (1 channel).

    Raises
    ------
    ValueError
        On shapes that do not match the structure, a negative τ or an unknown ``output``.

    Thesis: §4.3.2, Fig. 4.11-4.12 (split mask within distance τ of the surface)
    """
    tau = check_real(tau, "tau", "next_structure", nonneg=True)
    if output not in OUTPUTS:
        raise ValueError(f"next_structure: output must be one of {OUTPUTS}, got {output!r}")
    fast._check_octree(structure, "structure")
    y = _dense5(values, "values", "next_structure", structure.dense_shape[0], structure.dense_shape[2])
    if y.shape[1] != 1:
        raise ValueError(f"next_structure: values needs 1 channel, got {y.shape[1]}")
    o = fast.grid_unpool(fast.ten2oc(y.detach().to(torch.float32).contiguous(), structure, "avg"))
    kind, thr = _surface_kind(output)
    band = _surface_band(fast.to_dense(o)[:, 0].numpy(), tau, kind, thr)
    return fast.split_by_mask(o, torch.from_numpy(band))


def _surface_band(values, tau: float, kind: str, threshold: float):
    """``reference.surface_band`` (voxels within Euclidean distance τ of a surface voxel) without a
    distance transform: the OR of the surface mask shifted by every integer offset of norm <= τ.

    The same set as scipy's ``distance_transform_edt(~surface) <= tau`` (the distance between voxel
    centres is the norm of an integer offset; the test is the same float ``sqrt(|o|^2) <= tau``), in
    bool arrays: at 128³ about 10 MB instead of the transform's 130 MB (float64 distances and indices),
    the largest transient of an OctNetFusion training step.
    """
    import numpy as np

    from thesislib.octree.reference.structure import surface_mask

    surf = surface_mask(values, kind, threshold)
    band = np.zeros_like(surf)
    t = int(np.floor(tau))
    n = surf.shape[1:]

    def sl(d: int, size: int, dst: bool) -> slice:
        return slice(max(0, -d), size - max(0, d)) if dst else slice(max(0, d), size - max(0, -d))

    for dz in range(-t, t + 1):
        for dy in range(-t, t + 1):
            for dx in range(-t, t + 1):
                if np.sqrt(float(dz * dz + dy * dy + dx * dx)) > tau:
                    continue
                d = (dz, dy, dx)
                dst = (slice(None),) + tuple(sl(o, m, True) for o, m in zip(d, n))
                src = (slice(None),) + tuple(sl(o, m, False) for o, m in zip(d, n))
                band[dst] |= surf[src]
    return band


def _dense5(x, name: str, func: str, n: int | None = None, r: int | None = None) -> torch.Tensor:
    """A dense level tensor as (N, C, r, r, r), checked (finite, float, cubic, matching N and r)."""
    if isinstance(x, fast.GridOctree):
        x = fast.to_dense(x)
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{func}: {name} must be a torch.Tensor or GridOctree, got {type(x).__name__}")
    if x.dim() == 4:
        x = x[:, None]
    if x.dim() != 5 or not (x.shape[2] == x.shape[3] == x.shape[4]):
        raise ValueError(f"{func}: {name} needs shape (N, C, r, r, r) or (N, r, r, r), got {tuple(x.shape)}")
    if not x.is_floating_point():
        raise TypeError(f"{func}: {name} needs a floating dtype, got {x.dtype}")
    if n is not None and x.shape[0] != n:
        raise ValueError(f"{func}: {name} has batch size {x.shape[0]}, expected {n}")
    if r is not None and x.shape[2] != r:
        raise ValueError(f"{func}: {name} has resolution {x.shape[2]}, expected {r}")
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{func}: {name} contains NaN or inf values")
    return x


# ----------------------------------------------------------------------------- the network
@dataclass
class LevelOutput:
    """What one pyramid level returns.

    .. math:: R_l \\in \\mathbb{R}^{N \\times 1 \\times r_l^3}, \\quad R_l \\text{ piecewise constant on } S_l

    Attributes
    ----------
    resolution : int
        :math:`r_l`.
    octree : GridOctree
        :math:`R_l` on the level's structure :math:`S_l` (fully split at level 0); its data
        carries the autograd graph.
    dense : Tensor, shape (N, 1, r_l, r_l, r_l)
        oc2ten(:math:`R_l`), the TSDF (or occupancy logits) the loss and the metrics see.
    teacher_forced : bool
        Whether :math:`S_l` came from the ground truth of level l-1.

    Thesis: §4.3.2, Fig. 4.11 (the reconstruction R at the resolution of O)
    """

    resolution: int
    octree: fast.GridOctree
    dense: torch.Tensor
    teacher_forced: bool = False

    @property
    def structure(self) -> fast.GridOctree:
        """:math:`S_l` (the octree; its data is the prediction)."""
        return self.octree


@dataclass
class FusionOutput:
    """Per-level outputs of :class:`OctNetFusion`, coarse to fine.

    .. math:: (R_0, S_0), (R_1, S_1), \\dots, (R_{L-1}, S_{L-1})

    Attributes
    ----------
    levels : list of LevelOutput

    Thesis: §4.4.4.1, Fig. 4.27 (a loss at every pyramid level)
    """

    levels: list[LevelOutput] = field(default_factory=list)

    @property
    def final(self) -> LevelOutput:
        """The finest level computed."""
        return self.levels[-1]


class OctNetFusion(nn.Module):
    """The coarse-to-fine OctNetFusion network of Fig. 4.27 with the structure module of Fig. 4.11.

    Level 0 (dense): :math:`(F_0, R_0) = \\mathrm{level}_0(X_0)`, :math:`S_0` fully split.
    Level l >= 1 (OctNet on :math:`S_l`):

    .. math:: S_l = \\mathrm{split}_\\tau(\\mathrm{unpool}(Y_{l-1})), \\quad
              (F_l, R_l) = \\mathrm{level}_l\\bigl([\\mathrm{ten2oc}(X_l, S_l),\\
              \\mathrm{unpool}_{S_l}(F_{l-1})]\\bigr)

    with :math:`Y_{l-1}` the ground truth :math:`T_{l-1}` (teacher forcing) or the prediction
    :math:`R_{l-1}` (:func:`next_structure`), and the loss of Eq. (§4.4.4.3)

    .. math:: \\mathcal{L} = \\sum_{l} \\frac{1}{N r_l^3} \\sum_v |R_{l,v} - T_{l,v}| \\ \\text{(TSDF)}, \\qquad
              \\mathcal{L} = \\sum_l \\mathrm{BCE}(\\sigma(R_l), T_l) \\ \\text{(occupancy)}

    Parameters
    ----------
    resolutions : sequence of int
        :math:`r_0 < r_1 < \\dots`, each twice the previous; :math:`r_0` a multiple of
        :math:`8` and of :math:`2^\\text{depth}`, :math:`r_l / 8` a multiple of
        :math:`2^\\text{depth}` for l >= 1 (e.g. (16, 32, 64); the thesis: (64, 128, 256)).
    in_channels : int
        Channels :math:`C_\\text{in}` of the input encoding (1 occupancy or TSDF, 2 TDF + occupancy,
        10 histogram; §4.4.4.2).
    width : int
        w of the encoder–decoder (the original: 16).
    depth : int
        Poolings per encoder–decoder (default 2, Fig. 4.28).
    output : {"tsdf", "occupancy"}
        TSDF regression with ℓ1 (fusion) or occupancy with binary cross-entropy (completion).
    tau : float
        Split distance τ in voxels of the finer level (default 4 = the truncation).

    Thesis: §4.3.2 (Fig. 4.11), §4.4.4.1 (Fig. 4.27-4.28), §4.4.4.3
    """

    def __init__(self, resolutions: Sequence[int] = (16, 32, 64), in_channels: int = 1, width: int = 8,
                 depth: int = 2, output: str = "tsdf", tau: float = TAU):
        super().__init__()
        res = [check_int(r, "resolutions[i]", "OctNetFusion", minimum=8) for r in resolutions]
        if not res:
            raise ValueError("OctNetFusion: resolutions must name at least one level")
        self.width = check_int(width, "width", "OctNetFusion", minimum=1)
        self.depth = check_int(depth, "depth", "OctNetFusion", minimum=1)
        self.in_channels = check_int(in_channels, "in_channels", "OctNetFusion", minimum=1)
        if output not in OUTPUTS:
            raise ValueError(f"OctNetFusion: output must be one of {OUTPUTS}, got {output!r}")
        self.output = output
        self.tau = check_real(tau, "tau", "OctNetFusion", nonneg=True)
        if res[0] % 8 or res[0] % 2 ** self.depth:
            raise ValueError(f"OctNetFusion: resolutions[0] must be a multiple of 8 and of 2^depth = "
                             f"{2 ** self.depth}, got {res[0]}")
        for a, b in zip(res, res[1:]):
            if b != 2 * a:
                raise ValueError(f"OctNetFusion: each resolution must be twice the previous, got {res}")
        for r in res[1:]:
            if (r // 8) % 2 ** self.depth:
                raise ValueError(f"OctNetFusion: octree level {r}^3 has a grid of {r // 8}^3 shallow octrees, "
                                 f"not divisible by 2^depth = {2 ** self.depth} (grid pooling); use depth="
                                 f"{max(1, (r // 8).bit_length() - 1)} or a finer level")
        self.resolutions = tuple(res)
        self.levels = nn.ModuleList(
            [FusionLevel(self.in_channels + (self.width if l else 0), self.width, octree=l > 0, depth=self.depth)
             for l in range(len(res))])
        he_init_(self)

    # ------------------------------------------------------------------ helpers
    def config(self) -> dict:
        """Constructor arguments (for checkpoints and the weight card)."""
        return dict(resolutions=list(self.resolutions), in_channels=self.in_channels, width=self.width,
                    depth=self.depth, output=self.output, tau=self.tau)

    def init_level_from_previous(self, level: int) -> None:
        """Initialise level ``level`` with the weights of level ``level - 1`` (stage-wise training).

        Tensors of equal shape are copied; the stem of level 1 (which has ``width`` more input
        channels than level 0's) gets level 0's weights on the encoding channels, and keeps its
        own initialisation on the feature channels.

        .. math:: \\theta_l \\leftarrow \\theta_{l-1}

        Parameters
        ----------
        level : int
            1 <= level < number of levels.

        Thesis: §4.4.4.4 ("the other stages are initialized by the weights of the previous stage")
        """
        level = check_int(level, "level", "init_level_from_previous", minimum=1)
        if level >= len(self.levels):
            raise ValueError(f"init_level_from_previous: level must be < {len(self.levels)}, got {level}")
        src, dst = self.levels[level - 1].state_dict(), self.levels[level].state_dict()
        with torch.no_grad():
            for k, v in dst.items():
                s = src[k]
                if s.shape == v.shape:
                    v.copy_(s)
                elif k == "stem.conv.weight":
                    v[:, :s.shape[1]].copy_(s)
        self.levels[level].load_state_dict(dst)

    def _check_inputs(self, inputs, name: str, n_levels: int, channels: int | None) -> list[torch.Tensor]:
        if isinstance(inputs, (torch.Tensor, fast.GridOctree)):
            inputs = [inputs]
        inputs = list(inputs)
        if len(inputs) < n_levels:
            raise ValueError(f"OctNetFusion: {name} needs one tensor per level ({n_levels} for resolutions "
                             f"{self.resolutions[:n_levels]}), got {len(inputs)}")
        out, n = [], None
        for l in range(n_levels):
            x = _dense5(inputs[l], f"{name}[{l}]", "OctNetFusion", n, self.resolutions[l])
            if channels is not None and x.shape[1] != channels:
                raise ValueError(f"OctNetFusion: {name}[{l}] needs {channels} channels, got {x.shape[1]}")
            n = x.shape[0]
            out.append(x)
        return out

    def _dtype(self) -> torch.dtype:
        return next(self.parameters()).dtype

    def surface_values(self, r: torch.Tensor) -> torch.Tensor:
        """What the split sees of a prediction: the TSDF itself, or the occupancy probability σ(R).

        .. math:: Y = R \\ (\\text{TSDF}), \\qquad Y = \\sigma(R) \\ (\\text{occupancy})

        Parameters
        ----------
        r : Tensor
            Predictions (TSDF or logits).

        Thesis: §4.3.2 (optionally followed by a sigmoid non-linearity)
        """
        return r if self.output == "tsdf" else torch.sigmoid(r)

    # ------------------------------------------------------------------ forward
    def forward(self, inputs, targets=None, teacher_forcing: bool | None = None,
                n_levels: int | None = None) -> FusionOutput:
        """Run levels 0..n_levels-1 coarse to fine.

        Parameters
        ----------
        inputs : sequence of Tensor (N, C_in, r_l, r_l, r_l) or GridOctree
            :math:`X_l`, the input encoding at every level (§4.4.4.2).
        targets : sequence of Tensor (N, 1, r_l, r_l, r_l), optional
            :math:`T_l`; needed for teacher forcing (only levels < n_levels - 1 are read).
        teacher_forcing : bool, optional
            Structures from the ground truth (default: ``self.training and targets is not None``).
        n_levels : int, optional
            Levels to run (stage-wise training); default all.

        Returns
        -------
        FusionOutput

        Raises
        ------
        ValueError, TypeError
            Wrong number of levels, mismatched resolutions or batch sizes, wrong channels,
            NaN/inf values, or teacher forcing without targets.

        Thesis: §4.4.4.1, Fig. 4.27; §4.3.2, Fig. 4.11
        """
        L = len(self.levels) if n_levels is None else check_int(n_levels, "n_levels", "OctNetFusion", minimum=1)
        if L > len(self.levels):
            raise ValueError(f"OctNetFusion: n_levels must be <= {len(self.levels)}, got {L}")
        xs = self._check_inputs(inputs, "inputs", L, self.in_channels)
        if teacher_forcing is None:
            teacher_forcing = self.training and targets is not None
        ts = None
        if teacher_forcing:
            if targets is None:
                raise ValueError("OctNetFusion: teacher_forcing needs the targets")
            ts = self._check_inputs(targets, "targets", max(L - 1, 0), 1)
            for l, t in enumerate(ts):
                if t.shape[0] != xs[0].shape[0]:
                    raise ValueError(f"OctNetFusion: targets[{l}] has batch size {t.shape[0]}, inputs {xs[0].shape[0]}")
        dtype = self._dtype()
        n = xs[0].shape[0]
        out = FusionOutput()
        # level 0: dense
        f, r = self.levels[0](xs[0].to(dtype))
        s = full_structure(n, self.resolutions[0])
        feat = onn.DenseToOct("avg")(f, s)
        r_oct = onn.DenseToOct("avg")(r, s)
        out.levels.append(LevelOutput(self.resolutions[0], r_oct, r, False))
        for l in range(1, L):
            y = ts[l - 1] if teacher_forcing else self.surface_values(out.levels[-1].dense)
            s = next_structure(y, out.levels[-1].octree, self.tau, self.output)
            s = s.with_data(s.data.to(dtype))
            x = onn.DenseToOct("avg")(xs[l].to(dtype).contiguous(), s)
            h = onn.OctConcat()(x, onn.OctGridUnpool()(feat, s))
            feat, r_oct = self.levels[l](h)
            out.levels.append(LevelOutput(self.resolutions[l], r_oct, onn.OctToDense()(r_oct), bool(teacher_forcing)))
        return out

    def loss(self, out: FusionOutput, targets, levels: Sequence[int] | None = None) -> torch.Tensor:
        """The training objective: ℓ1 on the TSDF (or BCE on occupancy), summed over levels.

        .. math:: \\mathcal{L} = \\sum_{l \\in \\Lambda} \\frac{1}{N r_l^3} \\sum_{n, v} |R_{l,nv} - T_{l,nv}|

        Parameters
        ----------
        out : FusionOutput
        targets : sequence of Tensor (N, 1, r_l, r_l, r_l)
            :math:`T_l` (TSDF / truncation in [-1, 1], or occupancy in {0, 1}).
        levels : sequence of int, optional
            Λ (default: every level in ``out``).

        Returns
        -------
        Tensor
            Scalar loss.

        Thesis: §4.4.4.3 (ℓ1 for fusion, binary cross-entropy for completion), §4.4.4.4
        """
        ts = self._check_inputs(targets, "targets", len(out.levels), 1)
        levels = range(len(out.levels)) if levels is None else levels
        total = 0.0
        for l in levels:
            pred, t = out.levels[l].dense, ts[l].to(out.levels[l].dense.dtype)
            if self.output == "tsdf":
                total = total + (pred - t).abs().mean()
            else:
                total = total + F.binary_cross_entropy_with_logits(pred, t)
        return total

    def reconstruction(self, r: torch.Tensor) -> torch.Tensor:
        """The reconstruction a prediction stands for: the TSDF projected onto [-1, 1], or σ(R).

        .. math:: \\hat T = \\mathrm{clip}(R, -1, 1) \\ (\\text{TSDF}), \\qquad \\hat o = \\sigma(R) \\ (\\text{occupancy})

        Training uses the linear output (§4.4.4.3); a truncated distance lies in [-τ, τ] by
        definition, so the evaluation and :func:`fuse` clip to it (the projection onto the set of
        admissible values, which can only lower every voxel's error).

        Parameters
        ----------
        r : Tensor
            Predictions in units of the truncation (or logits).

        Thesis: §4.4.4.3 (TSDF output with a linear activation), Eq. (4.20) (truncation)
        """
        return r.clamp(-1.0, 1.0) if self.output == "tsdf" else torch.sigmoid(r)

    @torch.no_grad()
    def predict(self, inputs, n_levels: int | None = None) -> FusionOutput:
        """Test-time inference: predicted structures, no gradients, eval mode restored after.

        .. math:: S_{l+1} = \\mathrm{split}_\\tau(\\mathrm{unpool}(R_l))

        Parameters
        ----------
        inputs : sequence of Tensor
            As :meth:`forward`.
        n_levels : int, optional

        Returns
        -------
        FusionOutput
            For occupancy the dense outputs are logits (apply :meth:`surface_values`).

        Thesis: §4.4.4.1 (at test time the structure is predicted level by level)
        """
        was = self.training
        self.eval()
        try:
            return self.forward(inputs, None, False, n_levels)
        finally:
            self.train(was)


def structure_stats(o: fast.GridOctree) -> dict:
    """Leaves of an octree against the voxels of its dense grid, and the histogram of cell sizes.

    .. math:: \\rho = \\frac{|\\Omega|}{N\\,(8D)(8H)(8W)}, \\qquad
              \\text{voxels}_s = \\sum_{\\ell : s_\\ell = s} s^3

    Parameters
    ----------
    o : GridOctree

    Returns
    -------
    dict
        ``leaves``, ``voxels``, ``ratio`` (ρ) and ``cells`` (number of cells of side 1, 2, 4, 8).

    Thesis: §4.3.1.1 (memory of the grid-octree); §4.4.4.5 / original ``create_level_data``
    (ratio of leaves to dense voxels)
    """
    fast._check_octree(o)
    sizes = fast.leaf_sizes(o)
    n, d, h, w = o.grid
    vox = n * 512 * d * h * w
    return dict(leaves=int(o.n_leaves), voxels=int(vox), ratio=o.n_leaves / vox,
                cells={int(s): int((sizes == s).sum()) for s in (1, 2, 4, 8)})


# ----------------------------------------------------------------------------- shipped weights, evaluate_mesh hook
#: Shipped networks: name -> registered weight file (``thesislib.data``, sha256 in data/MANIFEST.md);
#: cards ``data/fusion/<name>.md``.
PRETRAINED: dict[str, str] = {"octnetfusion-32": "fusion/octnetfusion-32.pt",
                              "octnetfusion-64": "fusion/octnetfusion-64.pt",
                              "octnetfusion-64-v2": "fusion/octnetfusion-64-v2.pt"}

#: The finest training level of each shipped network (the number in its name).
TRAINED_AT: dict[str, int] = {name: int(name.split("-")[1]) for name in PRETRAINED}

#: The networks :func:`default_name` chooses from (one per finest level). ``octnetfusion-64-v2``
#: (``octnetfusion-64`` fine-tuned, card ``data/fusion/octnetfusion-64-v2.md``) is not among them:
#: the committed Table 4.4/4.6/4.8 rows were computed with ``octnetfusion-64``.
DEFAULTS: tuple[str, ...] = ("octnetfusion-32", "octnetfusion-64")


def default_name(resolution: int) -> str:
    r"""The shipped network :func:`fuse` uses at a resolution R.

    Among :data:`DEFAULTS`, the one trained at the largest finest level not above R (below every
    trained level, the smallest: ``octnetfusion-32``).

    .. math:: n(R) = \arg\max_{n \,:\, R_n \le R} R_n \quad (\text{else } \arg\min_n R_n)

    Parameters
    ----------
    resolution : int
        R of the finest level.

    Returns
    -------
    str
        A key of :data:`PRETRAINED` (``"octnetfusion-64"`` for R >= 64, ``"octnetfusion-32"`` below).

    Thesis: §4.4.4.4 (a network per output resolution, stage-wise trained)
    """
    below = [n for n in DEFAULTS if TRAINED_AT[n] <= resolution]
    pool = below or list(DEFAULTS)
    return (max if below else min)(pool, key=TRAINED_AT.get)


def pretrained(name: str = "octnetfusion-32") -> OctNetFusion:
    """A shipped OctNetFusion in eval mode, its weights verified by sha256 through the data registry.

    .. math:: f_{\\theta^\\star}, \\qquad \\theta^\\star = \\text{weights of } \\texttt{name}

    Parameters
    ----------
    name : str
        One of :data:`PRETRAINED`.

    Returns
    -------
    OctNetFusion
        With ``.train_config`` (the training run's settings, e.g. the input ``encoding``).

    Raises
    ------
    ValueError
        For an unknown name.
    thesislib.data.MissingDataError, thesislib.data.CorruptDataError
        If the file is missing or its sha256 differs from the manifest.

    Thesis: §4.4.4.4 (the trained fusion network)
    """
    from thesislib import data as _data

    if name not in PRETRAINED:
        raise ValueError(f"name: unknown pretrained OctNetFusion {name!r}; known: {sorted(PRETRAINED)}")
    ck = torch.load(_data.path(PRETRAINED[name]), map_location="cpu", weights_only=True)
    m = OctNetFusion(**ck["model"])
    m.load_state_dict(ck["state_dict"])
    m.train_config = ck["train"]
    return m.eval()


_CACHE: dict[str, OctNetFusion] = {}


def fuse_levels(depths, cameras, resolution: int, model: OctNetFusion | None = None) -> tuple[OctNetFusion, FusionOutput]:
    """OctNetFusion's test-time pass on depth maps, every level: the network used and its outputs.

    The input pipeline of :func:`fuse` (encoding at :math:`R`, distances / τ, 2³ average pools
    for the coarser levels, the shipped pyramid shifted to end at :math:`R`), returning the
    per-level predictions and predicted structures :math:`(R_l, S_l)` of Fig. 4.27 instead of the
    finest TSDF only:

    .. math:: (R_l, S_l)_{l=0}^{L-1}, \\qquad S_{l+1} = \\mathrm{split}_\\tau(\\mathrm{unpool}(R_l))

    Parameters
    ----------
    depths : ndarray or Tensor, shape (V, H, W)
        z-depth maps in metres, 0 = no surface.
    cameras : sequence of Camera
    resolution : int
        R of the finest level.
    model : OctNetFusion, optional
        Default :func:`pretrained` ``(default_name(resolution))``: ``"octnetfusion-64"`` (trained on
        32³ → 64³) for R >= 64, ``"octnetfusion-32"`` (16³ → 32³) below.

    Returns
    -------
    (OctNetFusion, FusionOutput)
        The network on the pyramid ending at R (the shifted one) and its outputs (batch 1).

    Raises
    ------
    ValueError
        On a resolution the pyramid cannot reach, or as the encodings for bad depth maps.

    Thesis: §4.4.4.1, Fig. 4.27; §4.3.2, Fig. 4.11 (structures predicted at test time)
    """
    from thesislib.fusion import encodings as _enc
    from thesislib.fusion import grid as _grid
    from thesislib.fusion.train import _pyramid, normalize_encoding

    r = _grid.check_resolution(resolution)
    if model is None:
        name = default_name(r)
        if name not in _CACHE:
            _CACHE[name] = pretrained(name)
        model = _CACHE[name]
    n_lev = len(model.resolutions)
    levels = [r // 2 ** (n_lev - 1 - l) for l in range(n_lev)]
    if levels[0] * 2 ** (n_lev - 1) != r or levels[0] < 8 or levels[0] % 2 ** model.depth:
        raise ValueError(f"resolution: {r} is not reachable by a {n_lev}-level pyramid "
                         f"(coarsest level {r / 2 ** (n_lev - 1):g} must be a multiple of 8 and of {2 ** model.depth})")
    net = model if tuple(levels) == model.resolutions else _shifted(model, levels)
    enc = getattr(model, "train_config", {}).get("encoding", "tsdf")
    x = normalize_encoding(_enc.encode(depths, cameras, r, enc), enc, _grid.truncation(r))
    xs = _pyramid({r: x}, levels)
    return net, net.predict([v[None] for v in xs])


def fuse(depths, cameras, resolution: int, model: OctNetFusion | None = None) -> torch.Tensor:
    """OctNetFusion as a fusion method of :func:`thesislib.fusion.evaluate.evaluate_mesh`.

    Encodes the depth maps at the finest level :math:`R` (:func:`thesislib.fusion.encodings.encode`,
    the encoding the network was trained on), normalises them (distances / τ) and builds the
    coarser levels by 2³ average pooling, as in training; the pyramid is the shipped one's
    shifted to end at :math:`R` (the network is fully convolutional and its TSDF is in units of
    the truncation, 4 voxels of each level, so the same weights apply to (R/2, R); the shipped
    networks were trained with R = 32 and R = 64, :func:`default_name`). Returns the finest prediction, clipped to the truncation
    range (:meth:`OctNetFusion.reconstruction`), in metres:

    .. math:: f = \\tau_R \\, \\mathrm{clip}\\bigl(R_{L-1}(X_0, \\dots, X_{L-1}), -1, 1\\bigr) \\in [-\\tau_R, \\tau_R]^{R^3}

    Parameters
    ----------
    depths : ndarray or Tensor, shape (V, H, W)
        z-depth maps in metres, 0 = no surface.
    cameras : sequence of Camera
    resolution : int
        R; R / 2^(L-1) must be a valid coarsest level (multiple of 8 and of 2^depth).
    model : OctNetFusion, optional
        Default :func:`pretrained` ``(default_name(resolution))``.

    Returns
    -------
    Tensor float64, shape (R, R, R)
        TSDF in metres (grid convention of :mod:`thesislib.fusion.grid`).

    Raises
    ------
    ValueError
        On a resolution the pyramid cannot reach, or as the encodings for bad depth maps.

    Thesis: §4.4.4.4, Table 4.2 (OctNetFusion beside VolFus and TV-L1)
    """
    from thesislib.fusion import grid as _grid

    net, out = fuse_levels(depths, cameras, resolution, model)
    return net.reconstruction(out.final.dense[0, 0]).double() * _grid.truncation(resolution)


def _shifted(model: OctNetFusion, levels) -> OctNetFusion:
    """The same weights on another pyramid of resolutions (fully convolutional)."""
    cfg = model.config()
    cfg["resolutions"] = list(levels)
    net = OctNetFusion(**cfg)
    net.load_state_dict(model.state_dict())
    net.train_config = getattr(model, "train_config", {})
    return net.eval()
