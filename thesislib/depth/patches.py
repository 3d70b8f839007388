"""Training pairs for the SR networks: random patches, degraded as the benchmark (§3.4.1).

Per epoch, every training map gives ``per_map`` (the thesis: 4) random
:math:`128\\times 128` high-resolution patches :math:`t`; the input is
:math:`s = \\mathrm{degrade}(t)` (MATLAB bicubic down-sampling, the benchmark's noise
:math:`\\sigma = 651/d`, rounded to integers as the 8-bit benchmark files are;
:func:`thesislib.depth.degradation.degrade`).  Everything random is drawn from a generator
seeded by ``(seed, epoch, index)``, so a patch does not depend on the order it is made in,
on the number of processes, or on whether the run was resumed.

The network sees disparities through a fixed affine map (:class:`DepthScaling`, §3.4.1:
"scaled to have a value range of [0, 1] for the network training only"); the map is stored
with every checkpoint and read back by :func:`thesislib.depth.inference.super_resolve`.

Thesis: §3.4.1 (Experimental set-up), §3.3.3
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .degradation import degrade

__all__ = ["DepthScaling", "DEFAULT_SCALING", "BENCHMARK_DEGRADATION", "load_maps", "patch_rng",
           "make_patches"]


@dataclass(frozen=True)
class DepthScaling:
    """The affine map between data units (disparity pixels) and the network's [0, 1] scale.

    .. math:: x = \\frac{d - o}{c}, \\qquad d = c\\,x + o

    ``train_range`` records the range of the training disparities :math:`[d_{lo}, d_{hi}]`, so
    that inference can bring data of another range into it.

    Parameters
    ----------
    offset : float
        :math:`o` (data units).
    scale : float
        :math:`c` > 0 (data units per network unit); 255 maps 8-bit full-size Middlebury
        disparities onto [0, 1], and the thesis's Huber :math:`\\epsilon = 0.004` is then
        1.02 disparity pixels.
    train_range : tuple of float
        :math:`(d_{lo}, d_{hi})`, the training data's disparity range.

    Thesis: §3.4.1 ("scaled to have a value range of [0, 1]"), §3.4.2 (Huber ε)
    """

    offset: float = 0.0
    scale: float = 255.0
    train_range: tuple[float, float] = (70.0, 220.0)

    def __post_init__(self):
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"DepthScaling: scale must be finite and > 0, got {self.scale!r}")
        if not np.isfinite(self.offset):
            raise ValueError(f"DepthScaling: offset must be finite, got {self.offset!r}")
        lo, hi = self.train_range
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f"DepthScaling: train_range must be finite with lo < hi, "
                             f"got {self.train_range!r}")
        object.__setattr__(self, "train_range", (float(lo), float(hi)))

    def to_net(self, d):
        """Data units to network units, :math:`x = (d - o)/c`.

        Parameters
        ----------
        d : ndarray or Tensor

        Returns
        -------
        same type as ``d``

        Thesis: §3.4.1
        """
        return (d - self.offset) / self.scale

    def from_net(self, x):
        """Network units to data units, :math:`d = c x + o`.

        Parameters
        ----------
        x : ndarray or Tensor

        Returns
        -------
        same type as ``x``

        Thesis: §3.4.1
        """
        return x * self.scale + self.offset

    def to_dict(self) -> dict:
        """Plain dict for checkpoints and cards.

        Returns
        -------
        dict

        Thesis: §3.4.1
        """
        d = asdict(self)
        d["train_range"] = list(self.train_range)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "DepthScaling":
        """Inverse of :meth:`to_dict`.

        Parameters
        ----------
        d : dict
            With keys ``offset``, ``scale``, ``train_range``.

        Returns
        -------
        DepthScaling

        Thesis: §3.4.1
        """
        if not isinstance(d, dict) or not {"offset", "scale", "train_range"} <= set(d):
            raise ValueError(f"DepthScaling.from_dict: need a dict with offset, scale and "
                             f"train_range, got {d!r}")
        return cls(float(d["offset"]), float(d["scale"]), tuple(d["train_range"]))


#: The scaling of the shipped networks: full-size disparity pixels / 255.
DEFAULT_SCALING = DepthScaling()


def load_maps(paths) -> list[tuple[np.ndarray, np.ndarray]]:
    """Read training maps (``disparity``, ``valid``) from ``.npz`` files of the renderer.

    .. math:: t_i \\in \\mathbb{R}_{>0}^{H\\times W}, \\quad v_i \\in \\{0, 1\\}^{H\\times W}

    Parameters
    ----------
    paths : sequence of path-like
        Files written by :mod:`thesislib.depth.render` (keys ``disparity``, float, full-size
        disparity pixels, and ``valid``, bool; ``valid`` optional, default all True).

    Returns
    -------
    list of (disparity float32 (H, W), valid bool (H, W))

    Raises
    ------
    ValueError
        If a file lacks ``disparity``, is not 2-D, or has non-finite or non-positive values
        where valid (the noise model needs :math:`d > 0`).

    Thesis: §3.3.3, §3.4.1
    """
    out = []
    for p in paths:
        p = Path(os.fspath(p))
        with np.load(p, allow_pickle=False) as z:
            if "disparity" not in z:
                raise ValueError(f"load_maps: {p} has no 'disparity' array (keys: {list(z)})")
            d = np.asarray(z["disparity"], dtype=np.float32)
            v = np.asarray(z["valid"], dtype=bool) if "valid" in z else np.ones(d.shape, bool)
        if d.ndim != 2 or v.shape != d.shape:
            raise ValueError(f"load_maps: {p}: disparity must be (H, W) with valid of the same "
                             f"shape, got {d.shape} and {v.shape}")
        if not np.all(np.isfinite(d[v])) or not np.all(d[v] > 0):
            raise ValueError(f"load_maps: {p}: disparity must be finite and > 0 where valid")
        out.append((d, v))
    return out


def patch_rng(seed: int, epoch: int, index: int) -> np.random.Generator:
    """The generator of patch ``index`` in ``epoch``: independent of order and process.

    .. math:: \\text{rng} = \\text{PCG64}(\\text{SeedSequence}(\\text{seed}, e, i))

    Parameters
    ----------
    seed : int
        Run seed.
    epoch : int
        Epoch :math:`e` (0-based).
    index : int
        Patch index :math:`i = m \\cdot \\text{per\\_map} + k` of map :math:`m`.

    Returns
    -------
    numpy.random.Generator

    Thesis: §3.4.1 (4 random patches per map per epoch)
    """
    return np.random.default_rng([int(seed), int(epoch), int(index)])


#: The benchmark's degradation (Table 3.7): bicubic down-sampling, then the benchmark noise.
BENCHMARK_DEGRADATION = ({"method": "bicubic", "noise": "benchmark", "weight": 1.0},)


def _check_mix(mix) -> tuple[list[dict], np.ndarray]:
    items = list(mix)
    ok = bool(items) and all(isinstance(m, dict) and m.get("method") in
                             ("bicubic", "nearest", "bilinear") and
                             m.get("noise") in ("benchmark", "multiplicative", None) and
                             float(m.get("weight", 1.0)) >= 0 for m in items)
    w = np.array([float(m.get("weight", 1.0)) for m in items]) if ok else np.zeros(1)
    if not ok or not w.sum() > 0:
        raise ValueError(f"make_patches: degradations must be a non-empty list of "
                         f"{{'method': bicubic|nearest|bilinear, 'noise': benchmark|"
                         f"multiplicative|None, 'weight': >= 0}} with positive total weight, "
                         f"got {mix!r}")
    return items, np.cumsum(w / w.sum())


def make_patches(maps, indices, *, epoch: int, seed: int, factor: int, per_map: int = 4,
                 size: int = 128, degradations=BENCHMARK_DEGRADATION, quantize: bool = True,
                 guides=None):
    """Cut and degrade the training pairs with the given indices.

    Patch :math:`i` comes from map :math:`m = \\lfloor i / \\text{per\\_map} \\rfloor` at a random
    position (flipped/transposed at random, the 8 symmetries of the square); then

    .. math:: s_i = \\mathrm{round}\\big(\\downarrow_f t_i + \\tfrac{651}{\\downarrow_f t_i}\\,
              \\eta\\big), \\qquad \\eta \\sim \\mathcal N(0, 1)

    for the benchmark degradation; with several ``degradations`` each patch draws one
    (down-sampling kernel and noise model) with the given weights.  Invalid target pixels are
    filled with the nearest valid value along the row before degrading, and masked in the
    loss through the returned ``valid``.

    Parameters
    ----------
    maps : list of (ndarray, ndarray)
        From :func:`load_maps`; each at least ``size`` on both sides.
    indices : sequence of int
        Patch indices in ``[0, len(maps) * per_map)``.
    epoch, seed : int
        Select the random draw (:func:`patch_rng`).
    factor : {2, 4, 8, 16}
        Up-sampling factor :math:`f`; ``size`` must be a multiple.
    per_map : int
        Patches per map per epoch (4 in the thesis).
    size : int
        High-resolution patch side (128 in the thesis).
    degradations : sequence of dict
        ``{"method": "bicubic"|"nearest"|"bilinear", "noise": "benchmark"|"multiplicative"|None,
        "weight": w}``: down-sampling kernel of
        :func:`~thesislib.depth.degradation.downsample` and noise model of
        :func:`~thesislib.depth.degradation.add_noise`, drawn per patch with probability
        proportional to ``weight`` (default: the benchmark's, always).
    quantize : bool
        Round the input to integers, as the benchmark's 8-bit files.
    guides : list of ndarray, optional
        One high-resolution guidance image per map (the renders' ``intensity``, shape of the
        map); the same crop and symmetry is cut from it (guided SR, §3.4.6).

    Returns
    -------
    lr : ndarray, float32, (N, 1, size/f, size/f)
        Inputs :math:`s_i` in data units.
    hr : ndarray, float32, (N, 1, size, size)
        Targets :math:`t_i` in data units.
    valid : ndarray, bool, (N, 1, size, size)
    guide : ndarray, float32, (N, 1, size, size)
        Only when ``guides`` is given: the guidance patches, aligned with ``hr``.

    Raises
    ------
    ValueError
        For a map smaller than ``size``, ``size`` not a multiple of ``factor``, an index out
        of range, or malformed ``degradations``.

    Thesis: §3.4.1 (Experimental set-up: 4 random 128 x 128 patches per map per epoch)
    """
    if isinstance(size, bool) or not isinstance(size, int) or size < factor or size % factor:
        raise ValueError(f"make_patches: size must be a positive multiple of factor={factor}, "
                         f"got {size!r}")
    mix, cum = _check_mix(degradations)
    n = len(maps) * per_map
    indices = [int(i) for i in indices]
    if any(not 0 <= i < n for i in indices):
        raise ValueError(f"make_patches: indices must be in [0, {n}), got {indices}")
    if guides is not None and (len(guides) != len(maps) or any(
            np.shape(gd) != np.shape(d) for gd, (d, _) in zip(guides, maps))):
        raise ValueError("make_patches: guides must hold one image per map, each of the map's "
                         "shape")
    lrs, hrs, vals, gds = [], [], [], []
    for i in indices:
        d, v = maps[i // per_map]
        H, W = d.shape
        if H < size or W < size:
            raise ValueError(f"make_patches: map {i // per_map} of shape {d.shape} is smaller "
                             f"than size={size}")
        g = patch_rng(seed, epoch, i)
        r, c = int(g.integers(0, H - size + 1)), int(g.integers(0, W - size + 1))
        t = d[r:r + size, c:c + size].astype(np.float64)
        m = v[r:r + size, c:c + size]
        gp = None if guides is None else np.asarray(guides[i // per_map])[r:r + size, c:c + size]
        sym = int(g.integers(0, 8))
        if sym & 1:
            t, m = t[:, ::-1], m[:, ::-1]
            gp = None if gp is None else gp[:, ::-1]
        if sym & 2:
            t, m = t[::-1], m[::-1]
            gp = None if gp is None else gp[::-1]
        if sym & 4:
            t, m = t.T, m.T
            gp = None if gp is None else gp.T
        if gp is not None:
            gds.append(np.ascontiguousarray(gp, dtype=np.float32))
        if not m.all():
            t = _fill_invalid(t, m)
        deg = mix[min(int(np.searchsorted(cum, g.random(), side="right")), len(mix) - 1)]
        s = degrade(np.ascontiguousarray(t), factor, deg["noise"], g, method=deg["method"],
                    quantize=quantize)
        lrs.append(s.astype(np.float32))
        hrs.append(t.astype(np.float32))
        vals.append(np.ascontiguousarray(m))
    if not indices:
        e = np.zeros((0, 1, size // factor, size // factor), np.float32)
        out = (e, np.zeros((0, 1, size, size), np.float32), np.zeros((0, 1, size, size), bool))
        return out if guides is None else out + (np.zeros((0, 1, size, size), np.float32),)
    out = (np.stack(lrs)[:, None], np.stack(hrs)[:, None], np.stack(vals)[:, None])
    return out if guides is None else out + (np.stack(gds)[:, None],)


def _fill_invalid(t: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Nearest valid value (Euclidean) for invalid pixels; 100 px if none is valid."""
    if not m.any():
        return np.full_like(t, 100.0)
    from scipy.ndimage import distance_transform_edt
    idx = distance_transform_edt(~m, return_distances=False, return_indices=True)
    return t[idx[0], idx[1]]
