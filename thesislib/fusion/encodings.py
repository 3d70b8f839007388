"""Input encodings of OctNetFusion: N depth maps projected into the voxel grid (Eq. 4.19-4.20).

For a voxel :math:`v` with centre :math:`p_v` and a camera :math:`i \\in \\mathcal{C}`, let
:math:`d_v^{(i)} = z_i(p_v)` be the depth of the centre and :math:`d^{(i)}(\\pi_i(p_v))` the depth
map at the pixel the centre projects to (nearest pixel centre). The signed distance along the line
of sight is

.. math:: \\delta_v^{(i)} = d^{(i)}(\\pi_i(p_v)) - d_v^{(i)},

positive in front of the observed surface (free space) and negative behind it (the sign
convention of :mod:`thesislib.fusion.grid`; the OCR text of Eq. 4.19-4.20 is ambiguous about the
order, and this one makes the Jaccard index of Eq. 4.24 count negative voxels as occupied). A
pixel with depth 0 saw no surface: :math:`\\delta = +\\infty` (free all along the ray). A view
*observes* :math:`v` if :math:`p_v` is in front of the camera and projects inside the image.

* **Occupancy** (1 channel, Eq. 4.19): :math:`o(v) = 0` if some view observes :math:`v` as free,
  :math:`\\delta_v^{(i)} > s/2`, else 1 (unobserved voxels are occupied).
* **TSDF** (1 channel, Eq. 4.20, Curless-Levoy with Newcombe's constant weights):
  :math:`\\mathrm{tsdf}(v) = \\sum_i [\\delta_v^{(i)} > -\\tau] \\min(\\tau, \\max(-\\tau, \\delta_v^{(i)}))
  / \\sum_i [\\delta_v^{(i)} > -\\tau]` over the observing views, :math:`-\\tau` where the weight is 0.
* **TDF + occupancy** (2 channels): :math:`(|\\mathrm{tsdf}(v)|, o(v))`, so that
  :math:`\\mathrm{tsdf} = (1 - 2o)\\,\\mathrm{tdf}` wherever the occupancy and the sign agree (the
  thesis writes :math:`-\\mathrm{tdf}\\cdot o` with :math:`o \\in \\{-1, 1\\}` read into it).
* **TSDF histogram** (10 channels): the same votes :math:`\\delta` (clamped to
  :math:`[-\\tau, \\tau]`), distributed linearly between the two nearest of 10 bin centres
  :math:`c_k = -\\tau + k\\,\\tfrac{2\\tau}{9}`, :math:`k = 0..9` (5 negative, 5 positive; the first and
  the last bin collect the truncated values). Each vote has mass 1, so the channels sum to the
  TSDF weight. The bin spacing is :math:`2\\tau/9 = 0.89` voxels: with 8 inner bins over the
  :math:`\\pm 4` voxels of the truncation, "a minimum of 2 bins per voxel" (§4.4.4.2) cannot hold;
  we keep the truncation of Eq. (4.20) for all encodings.

Everything is computed with vectorised torch on all voxel centres, one view at a time, in
float64; :func:`encode` returns a dense float32 tensor and :func:`encode_octree` the same values
as a grid-octree (:mod:`thesislib.octree.fast`): lossless (every non-constant cell split), or
pooled onto a given structure.

Thesis: §4.4.4.2, Eq. (4.19)-(4.20)
"""
from __future__ import annotations

from typing import Iterator, Sequence

import numpy as np
import torch

from thesislib.fusion import grid as _grid
from thesislib.fusion.views import Camera

__all__ = ["ENCODINGS", "CHANNELS", "N_BINS", "histogram_centers", "signed_distances",
           "occupancy", "tsdf", "tdf_occupancy", "tsdf_histogram", "encode", "encode_octree",
           "check_depths"]

#: The four input encodings of Table 4.2.
ENCODINGS = ("occ", "tdf_occ", "tsdf", "hist")

#: Channels per encoding.
CHANNELS = {"occ": 1, "tdf_occ": 2, "tsdf": 1, "hist": 10}

#: Bins of the TSDF histogram.
N_BINS = 10


def check_depths(depths, cameras) -> tuple[torch.Tensor, list[Camera]]:
    """Validate depth maps and their cameras; return float64 maps (V, H, W) and the camera list.

    .. math:: d^{(i)} \\in [0, \\infty)^{H \\times W}, \\quad i = 1..V

    Parameters
    ----------
    depths : ndarray or Tensor, shape (V, H, W) or (H, W)
        z-depth maps in metres, 0 = no surface.
    cameras : Camera or sequence of Camera
        One per map, image size (W, H).

    Returns
    -------
    (Tensor, list of Camera)

    Raises
    ------
    ValueError
        On NaN, inf or negative depths, a count or size mismatch, or no camera.
    TypeError
        If a camera is not a :class:`~thesislib.fusion.views.Camera`.

    Thesis: §4.4.4.2 (depth maps with known cameras)
    """
    d = torch.as_tensor(np.asarray(depths) if not isinstance(depths, torch.Tensor) else depths)
    if d.is_complex() or not (d.is_floating_point() or d.dtype in (torch.int32, torch.int64)):
        raise TypeError(f"depths: needs a real array, got dtype {d.dtype}")
    d = d.to(torch.float64)
    if d.dim() == 2:
        d = d[None]
    if d.dim() != 3 or d.shape[0] == 0:
        raise ValueError(f"depths: needs shape (V, H, W) with V >= 1, got {tuple(d.shape)}")
    if not torch.isfinite(d).all():
        raise ValueError("depths: contains NaN or inf; use 0 for pixels without a surface")
    if (d < 0).any():
        raise ValueError(f"depths: contains negative values (min {float(d.min()):.4g}); z-depths are >= 0")
    cams = [cameras] if isinstance(cameras, Camera) else list(cameras)
    for c in cams:
        if not isinstance(c, Camera):
            raise TypeError(f"cameras: needs thesislib.fusion.views.Camera objects, got {type(c).__name__}")
    if len(cams) != d.shape[0]:
        raise ValueError(f"cameras: needs one camera per depth map ({d.shape[0]}), got {len(cams)}")
    for k, c in enumerate(cams):
        if (c.height, c.width) != tuple(d.shape[1:]):
            raise ValueError(f"cameras: camera {k} has image size {c.height}x{c.width} (HxW), the depth "
                             f"map {tuple(d.shape[1:])}")
    return d, cams


def signed_distances(depths, cameras, points) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """Per view, the signed distance :math:`\\delta^{(i)}` of each point and whether it is observed.

    .. math:: \\delta^{(i)}(p) = d^{(i)}\\bigl(\\mathrm{round}(\\pi_i(p))\\bigr) - z_i(p)
              \\quad (+\\infty \\text{ where the depth is } 0)

    Parameters
    ----------
    depths : ndarray or Tensor, shape (V, H, W)
        z-depth maps (metres), 0 = no surface.
    cameras : sequence of Camera
        One per map.
    points : Tensor, shape (N, 3)
        World points (x, y, z) in metres (voxel centres).

    Yields
    ------
    (delta, observed) : Tensors, shape (N,)
        float64 :math:`\\delta^{(i)}` and bool "in front of the camera and inside the image".

    Raises
    ------
    ValueError
        As :func:`check_depths`, or if ``points`` is not (N, 3).

    Thesis: §4.4.4.2 (the signed distance between the two depth values)
    """
    d, cams = check_depths(depths, cameras)
    pts = torch.as_tensor(points, dtype=torch.float64)
    if pts.dim() != 2 or pts.shape[1] != 3:
        raise ValueError(f"points: needs shape (N, 3), got {tuple(pts.shape)}")
    for k, cam in enumerate(cams):
        u, v, z = cam.project(pts)
        j = torch.floor(u + 0.5).to(torch.int64)
        i = torch.floor(v + 0.5).to(torch.int64)
        observed = (z > 0) & (j >= 0) & (j < cam.width) & (i >= 0) & (i < cam.height)
        dv = d[k][i.clamp(0, cam.height - 1), j.clamp(0, cam.width - 1)]
        delta = torch.where(dv > 0, dv - z, torch.full_like(z, float("inf")))
        yield delta, observed


def _views_of_grid(depths, cameras, resolution: int):
    r = _grid.check_resolution(resolution)
    centres = _grid.voxel_centers(r).reshape(-1, 3)
    for k, (delta, observed) in enumerate(signed_distances(depths, cameras, centres)):
        if not observed.any():
            raise ValueError(f"cameras: view {k} sees no voxel centre of the {r}^3 grid (pose "
                             "looking away from the 3 m cube?)")
        yield delta, observed


def occupancy(depths, cameras, resolution: int) -> torch.Tensor:
    """Occupancy fusion (Eq. 4.19): free iff some view sees the voxel in front of the surface.

    .. math:: o(v) = \\begin{cases} 0 & \\exists i \\in \\mathcal{C}: \\delta_v^{(i)} > s/2 \\\\
              1 & \\text{else} \\end{cases}

    Parameters
    ----------
    depths : ndarray or Tensor, shape (V, H, W)
        z-depth maps (metres), 0 = no surface.
    cameras : sequence of Camera
        :math:`\\mathcal{C}`.
    resolution : int
        :math:`R`.

    Returns
    -------
    Tensor float32, shape (R, R, R)
        0/1, indexed ``[d, h, w]``.

    Raises
    ------
    ValueError
        As :func:`check_depths`; if a view sees no voxel of the grid.

    Thesis: §4.4.4.2, Eq. (4.19)
    """
    r = _grid.check_resolution(resolution)
    half = _grid.voxel_size(r) / 2
    free = torch.zeros(r ** 3, dtype=torch.bool)
    for delta, observed in _views_of_grid(depths, cameras, r):
        free |= observed & (delta > half)
    return (~free).to(torch.float32).reshape(r, r, r)


def tsdf(depths, cameras, resolution: int) -> tuple[torch.Tensor, torch.Tensor]:
    """TSDF fusion with constant weights (Eq. 4.20): the average truncated signed distance.

    .. math:: \\mathrm{tsdf}(v) = \\frac{\\sum_{i} [\\delta_v^{(i)} > -\\tau]\\,
              \\min(\\tau, \\max(-\\tau, \\delta_v^{(i)}))}{\\sum_{i} [\\delta_v^{(i)} > -\\tau]},
              \\qquad \\tau = 4 s

    over the views that observe :math:`v`; :math:`-\\tau` where no view votes.

    Parameters
    ----------
    depths : ndarray or Tensor, shape (V, H, W)
        z-depth maps (metres), 0 = no surface.
    cameras : sequence of Camera
        :math:`\\mathcal{C}`.
    resolution : int
        :math:`R`.

    Returns
    -------
    (tsdf, weight) : Tensors float64, shape (R, R, R)
        TSDF in metres in :math:`[-\\tau, \\tau]` and the number of votes.

    Raises
    ------
    ValueError
        As :func:`check_depths`; if a view sees no voxel of the grid.

    Thesis: §4.4.4.2, Eq. (4.20)
    """
    r = _grid.check_resolution(resolution)
    tau = _grid.truncation(r)
    num = torch.zeros(r ** 3, dtype=torch.float64)
    weight = torch.zeros(r ** 3, dtype=torch.float64)
    for delta, observed in _views_of_grid(depths, cameras, r):
        vote = observed & (delta > -tau)
        num += torch.where(vote, delta.clamp(-tau, tau), torch.zeros_like(delta))
        weight += vote.to(torch.float64)
    out = torch.where(weight > 0, num / weight.clamp(min=1.0), torch.full_like(num, -tau))
    return out.reshape(r, r, r), weight.reshape(r, r, r)


def tdf_occupancy(depths, cameras, resolution: int) -> torch.Tensor:
    """TDF + occupancy (2 channels): the unsigned TSDF and the occupancy of Eq. (4.19).

    .. math:: \\bigl(\\mathrm{tdf}(v), o(v)\\bigr) = \\bigl(|\\mathrm{tsdf}(v)|, o(v)\\bigr), \\qquad
              \\mathrm{tsdf} = (1 - 2o)\\,\\mathrm{tdf} \\text{ where the signs agree}

    Parameters
    ----------
    depths : ndarray or Tensor, shape (V, H, W)
        z-depth maps (metres), 0 = no surface.
    cameras : sequence of Camera
        :math:`\\mathcal{C}`.
    resolution : int
        :math:`R`.

    Returns
    -------
    Tensor float32, shape (2, R, R, R)
        Channel 0 TDF in metres (:math:`[0, \\tau]`), channel 1 occupancy 0/1.

    Raises
    ------
    ValueError
        As :func:`check_depths`.

    Thesis: §4.4.4.2 (TDF + Occupancy Fusion (2D))
    """
    t, _ = tsdf(depths, cameras, resolution)
    return torch.stack([t.abs().to(torch.float32), occupancy(depths, cameras, resolution)])


def histogram_centers(resolution: int) -> torch.Tensor:
    """Bin centres of the TSDF histogram, equally spaced over :math:`[-\\tau, \\tau]`.

    .. math:: c_k = -\\tau + k\\,\\frac{2\\tau}{9}, \\qquad k = 0, \\dots, 9

    Parameters
    ----------
    resolution : int
        :math:`R` (:math:`\\tau = 4 \\cdot 3/R` m).

    Returns
    -------
    Tensor float64, shape (10,)
        Metres.

    Raises
    ------
    ValueError
        As :func:`thesislib.fusion.grid.check_resolution`.

    Thesis: §4.4.4.2 (Histogram (10D): 5 bins for negative and 5 for positive distances)
    """
    tau = _grid.truncation(resolution)
    return -tau + torch.arange(N_BINS, dtype=torch.float64) * (2 * tau / (N_BINS - 1))


def tsdf_histogram(depths, cameras, resolution: int) -> torch.Tensor:
    """10-bin TSDF histogram: every vote split linearly between its two nearest bin centres.

    .. math:: h_k(v) = \\sum_i [\\delta_v^{(i)} > -\\tau]\\,
              \\max\\Bigl(0, 1 - \\frac{|\\bar\\delta_v^{(i)} - c_k|}{2\\tau/9}\\Bigr), \\qquad
              \\bar\\delta = \\min(\\tau, \\max(-\\tau, \\delta))

    Parameters
    ----------
    depths : ndarray or Tensor, shape (V, H, W)
        z-depth maps (metres), 0 = no surface.
    cameras : sequence of Camera
        :math:`\\mathcal{C}`.
    resolution : int
        :math:`R`.

    Returns
    -------
    Tensor float32, shape (10, R, R, R)
        Votes per bin (sum over bins = TSDF weight).

    Raises
    ------
    ValueError
        As :func:`check_depths`.

    Thesis: §4.4.4.2 (Histogram (10D), votes distributed linearly between the two closest bins)
    """
    r = _grid.check_resolution(resolution)
    tau = _grid.truncation(r)
    width = 2 * tau / (N_BINS - 1)
    hist = torch.zeros(N_BINS, r ** 3, dtype=torch.float64)
    for delta, observed in _views_of_grid(depths, cameras, r):
        vote = observed & (delta > -tau)
        x = (delta.clamp(-tau, tau) + tau) / width
        lo = torch.floor(x).clamp(0, N_BINS - 2).to(torch.int64)
        frac = (x - lo).clamp(0.0, 1.0)
        m = vote.to(torch.float64)
        hist.scatter_add_(0, lo[None], ((1 - frac) * m)[None])
        hist.scatter_add_(0, (lo + 1)[None], (frac * m)[None])
    return hist.to(torch.float32).reshape(N_BINS, r, r, r)


def encode(depths, cameras, resolution: int, encoding: str) -> torch.Tensor:
    """One input encoding of Table 4.2 on the dense grid.

    .. math:: x \\in \\mathbb{R}^{C \\times R \\times R \\times R}, \\quad C = 1 (o),\\ 2 (\\mathrm{tdf}, o),\\
              1 (\\mathrm{tsdf}),\\ 10 (h)

    Parameters
    ----------
    depths : ndarray or Tensor, shape (V, H, W)
        z-depth maps (metres), 0 = no surface.
    cameras : sequence of Camera
        :math:`\\mathcal{C}`.
    resolution : int
        :math:`R`.
    encoding : {"occ", "tdf_occ", "tsdf", "hist"}

    Returns
    -------
    Tensor float32, shape (C, R, R, R)
        Distances in metres.

    Raises
    ------
    ValueError
        If ``encoding`` is unknown; as :func:`check_depths`.

    Thesis: §4.4.4.2, Eq. (4.19)-(4.20), Table 4.2
    """
    if encoding not in ENCODINGS:
        raise ValueError(f"encoding: needs one of {ENCODINGS}, got {encoding!r}")
    if encoding == "occ":
        return occupancy(depths, cameras, resolution)[None]
    if encoding == "tdf_occ":
        return tdf_occupancy(depths, cameras, resolution)
    if encoding == "tsdf":
        return tsdf(depths, cameras, resolution)[0].to(torch.float32)[None]
    return tsdf_histogram(depths, cameras, resolution)


def encode_octree(depths, cameras, resolution: int, encoding: str, structure=None):
    """An input encoding as a grid-octree: lossless, or pooled onto a given structure.

    .. math:: O = \\texttt{from\\_dense}(x) \\;(\\text{split every non-constant cell}), \\quad\\text{or}\\quad
              O_\\ell = \\frac{1}{|\\Omega_\\ell|} \\sum_{v \\in \\Omega_\\ell} x_v \\;(\\texttt{ten2oc})

    Parameters
    ----------
    depths, cameras, resolution, encoding
        As :func:`encode`.
    structure : thesislib.octree.fast.GridOctree, optional
        Grid ``(1, R/8, R/8, R/8)``; its trees are kept and the values averaged over its leaves.

    Returns
    -------
    thesislib.octree.fast.GridOctree
        Grid ``(1, R/8, R/8, R/8)``, C channels of float32.

    Raises
    ------
    ValueError
        If ``structure`` has another grid; as :func:`encode`.

    Thesis: §4.4.4.2 ("represented using grid-octree structures, forms the input"), Eq. (4.7)
    """
    from thesislib.octree import fast

    x = encode(depths, cameras, resolution, encoding)[None].contiguous()
    if structure is None:
        return fast.from_dense(x)
    r = resolution // 8
    if tuple(structure.grid) != (1, r, r, r):
        raise ValueError(f"structure: needs grid (1, {r}, {r}, {r}) for resolution {resolution}, got "
                         f"{tuple(structure.grid)}")
    return fast.ten2oc(x, structure, "avg")
