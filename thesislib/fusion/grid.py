"""The voxel grid of the fusion experiments: a 3 m cube at the origin (Thesis §4.4.4.4).

Conventions (written once, here; every module of :mod:`thesislib.fusion` uses them)
-----------------------------------------------------------------------------------
* **World frame**, metres: the cube :math:`[-L/2, L/2]^3` with side :math:`L` = :data:`CUBE_SIDE`
  = 3 m centred at the origin ("we scaled the ModelNet objects to fit into a cube of
  3 x 3 x 3 meters"). The up axis is world :math:`z` (ModelNet's).
* **Resolution** :math:`R` (a multiple of 8: grid-octrees have shallow trees of :math:`8^3`),
  voxel size :math:`s = L / R` metres.
* **Indexing** ``[d, h, w] = [z, y, x]`` as the rest of :mod:`thesislib.octree`
  (:func:`thesislib.octree.modelnet.voxelize`): voxel ``(d, h, w)`` has its centre at

  .. math:: p_{dhw} = \\bigl(-\\tfrac L2 + (w + \\tfrac12)s,\\; -\\tfrac L2 + (h + \\tfrac12)s,\\;
            -\\tfrac L2 + (d + \\tfrac12)s\\bigr) \\quad (x, y, z).

* **Grid coordinates** (continuous, voxel units, ``(x, y, z)`` order, as
  ``modelnet.voxelize(normalize=False)``): :math:`g = (p + L/2)/s`, so voxel ``(d, h, w)`` is
  the cube :math:`[w, w+1] \\times [h, h+1] \\times [d, d+1]` and its centre is at
  :math:`(w + \\tfrac12, h + \\tfrac12, d + \\tfrac12)`.
* **Truncation** :math:`\\tau = 4 s` (Eq. 4.20: "the size of four voxels in all our
  experiments"), in metres.
* **TSDF**: in **metres**, in :math:`[-\\tau, \\tau]`, **positive in front of the surface (free
  space) and negative behind it (inside)**: the signed distance of Eq. (4.20) is
  :math:`\\delta_v^{(i)} = d^{(i)}(\\pi_i(p_v)) - z_i(p_v)`, the observed depth minus the voxel's
  depth; a voxel is *occupied* iff its TSDF is negative (Eq. 4.24). Voxels no view observes
  (weight 0) get :math:`-\\tau`, i.e. they count as occupied, as the baselines of the thesis
  "assume those to be occupied". Errors (Eq. 4.22-4.23) are reported in millimetres.
* **Shapes** are normalised by :func:`normalize_mesh`: bounding box centred at the origin, the
  longest side scaled to :math:`(1 - 2p) L` with :data:`PADDING` :math:`p = 1/16` (2.625 m), so
  that the same geometry is used at every resolution and every surface has at least two voxels
  of free space around it at :math:`32^3` (the thesis only says "fit into" the cube).

Thesis: §4.4.4.2, Eq. (4.19)-(4.20); §4.4.4.4
"""
from __future__ import annotations

import numpy as np
import torch
import trimesh

__all__ = [
    "CUBE_SIDE", "TRUNCATION_VOXELS", "PADDING",
    "check_resolution", "voxel_size", "truncation", "voxel_centers",
    "world_to_grid", "grid_to_world", "world_to_index", "normalize_mesh",
]

#: Side :math:`L` of the cube holding every shape, metres (Thesis §4.4.4.4).
CUBE_SIDE = 3.0

#: Truncation :math:`\tau` in voxels (Eq. 4.20).
TRUNCATION_VOXELS = 4

#: Free margin of the cube on each side as a fraction of :data:`CUBE_SIDE`.
PADDING = 1.0 / 16.0


def check_resolution(resolution, name: str = "resolution") -> int:
    """Validate a grid resolution :math:`R` (a positive multiple of 8).

    .. math:: R \\in 8\\mathbb{N}, \\quad s = L / R

    Parameters
    ----------
    resolution : int
        :math:`R`.
    name : str
        Argument name for the error message.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        If ``resolution`` is not an integer multiple of 8 in [8, 1024].

    Thesis: §4.3.1 (grid of shallow octrees of 8^3 voxels)
    """
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) \
            or not 8 <= resolution <= 1024 or resolution % 8:
        raise ValueError(f"{name}: must be a multiple of 8 in [8, 1024] (grid of 8^3 octrees), "
                         f"got {resolution!r}")
    return int(resolution)


def voxel_size(resolution: int) -> float:
    """Voxel size :math:`s = L / R` in metres.

    .. math:: s = \\frac{L}{R}, \\qquad L = 3\\,\\mathrm{m}

    Parameters
    ----------
    resolution : int
        :math:`R`.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        As :func:`check_resolution`.

    Thesis: §4.4.4.4 (3 m cube)
    """
    return CUBE_SIDE / check_resolution(resolution)


def truncation(resolution: int) -> float:
    """Truncation threshold :math:`\\tau = 4 s` in metres.

    .. math:: \\tau = 4\\,\\frac{L}{R}

    Parameters
    ----------
    resolution : int
        :math:`R`.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        As :func:`check_resolution`.

    Thesis: §4.4.4.2, Eq. (4.20) (truncation of four voxels)
    """
    return TRUNCATION_VOXELS * voxel_size(resolution)


def voxel_centers(resolution: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """World coordinates of all voxel centres, indexed ``[d, h, w]``.

    .. math:: C[d, h, w] = \\bigl(-\\tfrac L2 + (w+\\tfrac12)s, -\\tfrac L2 + (h+\\tfrac12)s,
              -\\tfrac L2 + (d+\\tfrac12)s\\bigr)

    Parameters
    ----------
    resolution : int
        :math:`R`.
    dtype : torch.dtype
        Floating dtype of the result.

    Returns
    -------
    Tensor, shape (R, R, R, 3)
        ``(x, y, z)`` in metres of voxel ``[d, h, w]``.

    Raises
    ------
    ValueError
        As :func:`check_resolution`.

    Thesis: §4.4.4.2 ("the depth of the center of voxel v")
    """
    r = check_resolution(resolution)
    s = CUBE_SIDE / r
    c = -CUBE_SIDE / 2 + (torch.arange(r, dtype=torch.float64) + 0.5) * s
    z, y, x = torch.meshgrid(c, c, c, indexing="ij")
    return torch.stack([x, y, z], dim=-1).to(dtype)


def _points(p, name: str) -> np.ndarray | torch.Tensor:
    if isinstance(p, torch.Tensor):
        if p.shape[-1:] != (3,):
            raise ValueError(f"{name}: needs shape (..., 3) (x, y, z), got {tuple(p.shape)}")
        return p
    a = np.asarray(p, dtype=np.float64)
    if a.shape[-1:] != (3,):
        raise ValueError(f"{name}: needs shape (..., 3) (x, y, z), got {a.shape}")
    return a


def world_to_grid(points, resolution: int):
    """World points (metres) to continuous grid coordinates (voxel units, ``(x, y, z)``).

    .. math:: g = \\frac{p + L/2}{s}

    Parameters
    ----------
    points : ndarray or Tensor, shape (..., 3)
        :math:`p` in metres, ``(x, y, z)``.
    resolution : int
        :math:`R`.

    Returns
    -------
    ndarray or Tensor, shape (..., 3)
        Same type as ``points``; voxel ``[d, h, w]`` spans ``[w, w+1] x [h, h+1] x [d, d+1]``.

    Raises
    ------
    ValueError
        If ``points`` is not (..., 3) or the resolution is invalid.

    Thesis: §4.4.4.4 (3 m cube)
    """
    p = _points(points, "points")
    s = voxel_size(resolution)
    return (p + CUBE_SIDE / 2) / s


def grid_to_world(coords, resolution: int):
    """Continuous grid coordinates (voxel units, ``(x, y, z)``) to world points (metres).

    .. math:: p = s\\,g - \\frac L2

    Parameters
    ----------
    coords : ndarray or Tensor, shape (..., 3)
        :math:`g`.
    resolution : int
        :math:`R`.

    Returns
    -------
    ndarray or Tensor, shape (..., 3)

    Raises
    ------
    ValueError
        If ``coords`` is not (..., 3) or the resolution is invalid.

    Thesis: §4.4.4.4 (3 m cube)
    """
    g = _points(coords, "coords")
    return g * voxel_size(resolution) - CUBE_SIDE / 2


def world_to_index(points, resolution: int) -> np.ndarray:
    """Index ``[d, h, w]`` of the voxel holding each world point (-1 rows outside the cube).

    .. math:: [d, h, w] = \\lfloor (g_z, g_y, g_x) \\rfloor, \\qquad g = (p + L/2)/s

    Parameters
    ----------
    points : ndarray, shape (..., 3)
        ``(x, y, z)`` metres.
    resolution : int
        :math:`R`.

    Returns
    -------
    ndarray of int64, shape (..., 3)
        ``(d, h, w)``; points outside :math:`[-L/2, L/2)^3` get ``(-1, -1, -1)``.

    Raises
    ------
    ValueError
        If ``points`` is not (..., 3) or the resolution is invalid.

    Thesis: §4.4.4.4 (3 m cube)
    """
    g = np.asarray(world_to_grid(np.asarray(points, dtype=np.float64), resolution))
    idx = np.floor(g[..., ::-1]).astype(np.int64)
    r = check_resolution(resolution)
    bad = ((idx < 0) | (idx >= r)).any(axis=-1)
    idx[bad] = -1
    return idx


def normalize_mesh(mesh: trimesh.Trimesh, padding: float = PADDING, rotation=None) -> trimesh.Trimesh:
    """Scale and centre a mesh (any pose and scale) into the 3 m cube.

    .. math:: v' = \\frac{(1 - 2p) L}{\\max_a (b_{\\max} - b_{\\min})_a}
              \\Bigl(Q v - \\frac{b_{\\min} + b_{\\max}}{2}\\Bigr)

    with the bounding box :math:`[b_{\\min}, b_{\\max}]` of the (rotated) vertices used by faces.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Any pose and scale.
    padding : float
        :math:`p \\in [0, 1/2)`, free margin per side as a fraction of :math:`L`.
    rotation : ndarray (3, 3) or quaternion (4,), optional
        Rotation :math:`Q` applied first (identity by default); checked as in
        :func:`thesislib.octree.modelnet.voxelize`.

    Returns
    -------
    trimesh.Trimesh
        New mesh in world metres (``process=False``; the input is not modified).

    Raises
    ------
    TypeError
        If ``mesh`` is not a :class:`trimesh.Trimesh`.
    ValueError
        If the mesh is empty, non-finite or degenerate, ``padding`` is out of range or
        ``rotation`` is not a rotation.

    Thesis: §4.4.4.4 ("we scaled the ModelNet objects to fit into a cube of 3 x 3 x 3 meters")
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise TypeError(f"mesh: needs a trimesh.Trimesh, got {type(mesh).__name__}")
    if not (isinstance(padding, (int, float, np.floating)) and 0 <= padding < 0.5):
        raise ValueError(f"padding: needs a number in [0, 0.5), got {padding!r}")
    # referenced vertices, rotated, checked: the same preparation as the ModelNet voxelizer
    from thesislib.octree.modelnet import _prepared

    prepared = _prepared(mesh, rotation)
    verts = np.asarray(prepared.vertices, dtype=np.float64)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    scale = (1.0 - 2.0 * padding) * CUBE_SIDE / float((hi - lo).max())
    verts = (verts - (lo + hi) / 2) * scale
    return trimesh.Trimesh(vertices=verts, faces=np.asarray(prepared.faces), process=False)
