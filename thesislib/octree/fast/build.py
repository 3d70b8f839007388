"""Building grid-octrees from dense tensors, occupancy grids, meshes and point clouds (mirrors
:mod:`thesislib.octree.reference.build`).

Thesis: §4.3.1.1, Eq. (4.7); §4.4.1; §4.4.3
"""
from __future__ import annotations

import numpy as np
import torch

from thesislib._validate import check_int
from thesislib.octree import reference as _ref
from thesislib.octree.fast._extension import _ext
from thesislib.octree.fast.container import GridOctree, _check_cpu, _dense_input, _make, _prefix_leafs


def from_dense(x, *, atol: float = 0.0) -> GridOctree:
    """Grid-octree of a dense tensor: split every cell whose values are not constant.

    .. math:: \\mathrm{split}(\\Omega) \\iff \\max_{v \\in \\Omega} x_{c,v} - \\min_{v \\in \\Omega}
              x_{c,v} > \\text{atol} \\text{ for some channel } c, \\qquad
              O_\\ell = \\operatorname{mean}_{\\Omega_\\ell} x

    Parameters
    ----------
    x : Tensor, shape (N, C, 8D, 8H, 8W)
        Dense tensor (float32/float64, contiguous; other dtypes are cast to float32).
    atol : float
        Tolerance of the constancy test (>= 0).

    Returns
    -------
    GridOctree

    Raises
    ------
    ValueError
        If sides are not multiples of 8, ``x`` contains NaN or ``atol < 0``.
    TypeError
        If ``x`` is complex or not on the CPU.

    Thesis: §4.3.1.1, Eq. (4.7)
    """
    x = _dense_input(x)
    if x.dim() != 5 or any(s % 8 or s == 0 for s in x.shape[2:]) or x.shape[0] == 0:
        raise ValueError(f"x: needs shape (N, C, 8D, 8H, 8W) with sides multiples of 8, got {tuple(x.shape)}")
    if not atol >= 0:
        raise ValueError(f"atol: must be >= 0, got {atol}")
    if torch.isnan(x).any():                # max - min would be NaN: the cell would stay unsplit
        raise ValueError("x: contains NaN; the constancy test of Eq. (4.7) needs comparable values")
    trees, prefix, data = _ext.from_dense(x, float(atol))
    n, _, d, h, w = x.shape
    return _make(trees, prefix, data, (n, d // 8, h // 8, w // 8))


def _mask_input(mask, name: str) -> torch.Tensor:
    """A bool tensor (N, 8D, 8H, 8W) on the CPU, sides positive multiples of 8."""
    _check_cpu(mask, name)
    mask = torch.as_tensor(mask)
    if mask.dtype != torch.bool:
        mask = mask.to(torch.bool)
    if mask.dim() != 4 or mask.shape[0] < 1 or any(s % 8 or s == 0 for s in mask.shape[1:]):
        raise ValueError(f"{name}: needs shape (N, 8D, 8H, 8W) with spatial sides positive multiples "
                         f"of 8, got {tuple(mask.shape)}")
    return mask


#: Per local voxel (d*64 + h*8 + w) of a tree, the bit index of the depth-0, 1, 2 cell holding it.
_VOXEL_CELLS = torch.from_numpy(np.ascontiguousarray(_ref.bits.VOXEL_CELLS[:, :3]).astype(np.int64))


#: Weight 2^(b mod 32) of bit b inside its int32 word, and the word b // 32.
_BIT_WEIGHT = torch.tensor([1 << (b % 32) for b in range(_ref.N_TREE_BITS)], dtype=torch.int64)


_BIT_WORD = torch.tensor([b // 32 for b in range(_ref.N_TREE_BITS)], dtype=torch.int64)


def _trees_from_bits(bits: torch.Tensor) -> torch.Tensor:
    """Pack bool bits (n_blocks, 73) into OctNet's int32 words (n_blocks, 4), as the reference."""
    words = torch.zeros(bits.shape[0], _ref.N_TREE_INTS, dtype=torch.int64)
    words.index_add_(1, _BIT_WORD, bits.to(torch.int64) * _BIT_WEIGHT)
    return (((words + (1 << 31)) % (1 << 32)) - (1 << 31)).to(torch.int32).contiguous()


def structure_from_finest_mask(mask, channels: int = 1) -> GridOctree:
    """Structure that puts every voxel with ``mask`` True at the finest level (zero data).

    .. math:: \\mathrm{split}(\\Omega) \\iff \\exists v \\in \\Omega : \\mathrm{mask}_v

    Computed with torch ops on the whole batch: a cell of depth 0, 1 or 2 is split iff one of
    its voxels is marked, i.e. bit ``VOXEL_CELLS[v, l]`` of the tree holding voxel ``v`` is
    set for every marked ``v`` and every depth ``l`` (parents are then split automatically,
    since they contain the same voxel).

    Parameters
    ----------
    mask : Tensor or ndarray of bool, shape (N, 8D, 8H, 8W)
    channels : int
        Channels of the (zero) data.

    Returns
    -------
    GridOctree
        float32 zero data of shape (n_leaves, channels).

    Raises
    ------
    ValueError
        If sides are not multiples of 8.

    Thesis: §4.4.1 ("all occupied voxels are represented on the finest resolution")
    """
    mask = _mask_input(mask, "mask")
    channels = check_int(channels, "channels", "structure_from_finest_mask", minimum=0)
    n, dd, hh, ww = mask.shape
    grid = (int(n), dd // 8, hh // 8, ww // 8)
    # (N, D, 8, H, 8, W, 8) -> one row of 512 voxels per tree, trees in grid order
    local = mask.reshape(n, dd // 8, 8, hh // 8, 8, ww // 8, 8).permute(0, 1, 3, 5, 2, 4, 6)
    local = local.reshape(-1, 512).to(torch.int64)
    marked = torch.zeros(local.shape[0], _ref.N_TREE_BITS, dtype=torch.int64)
    for depth in range(3):
        marked.index_add_(1, _VOXEL_CELLS[:, depth], local)
    trees = _trees_from_bits(marked > 0)
    prefix = _prefix_leafs(trees)
    n_leaves = int(_ext.leaf_counts(trees).sum()) if trees.shape[0] else 0
    return _make(trees, prefix, torch.zeros(n_leaves, channels, dtype=torch.float32), grid)


def from_occupancy(occ) -> GridOctree:
    """Grid-octree of an occupancy grid with occupied voxels at the finest level.

    .. math:: O_\\ell = \\begin{cases} 1 & \\Omega_\\ell = \\{v\\},\\ \\mathrm{occ}_v \\\\ 0 & \\text{else}
              \\end{cases}

    Parameters
    ----------
    occ : Tensor or ndarray of bool, shape (N, 8D, 8H, 8W)

    Returns
    -------
    GridOctree
        C = 1, float32 data 1.0 (occupied) / 0.0 (free).

    Raises
    ------
    ValueError
        If sides are not multiples of 8.

    Notes
    -----
    One pass in the extension: the structure of :func:`structure_from_finest_mask` (a cell of
    depth 0, 1 or 2 is split iff one of its voxels is occupied) and the data, without the
    (n_blocks, 512) int64 voxel table that function builds.

    Thesis: §4.4.1 (occupancy grids as input)
    """
    occ = _mask_input(occ, "occ").contiguous()
    n, dd, hh, ww = occ.shape
    trees, prefix, data = _ext.from_occupancy(occ)
    return _make(trees, prefix, data, (int(n), dd // 8, hh // 8, ww // 8))


def from_mesh(mesh, resolution: int) -> GridOctree:
    """Grid-octree of a triangle mesh: surface voxels at the finest level.

    .. math:: \\mathrm{occ}_v = [\\text{voxel } v \\text{ intersects the surface}], \\text{ shape scaled
              into } R^3 \\text{ leaving } R/16 \\text{ free in total (} R/32 \\text{ per side)}

    The voxelization is :func:`thesislib.octree.voxelize.voxelize_mesh` (numpy/trimesh, shared
    with the reference); the octree is built by :func:`from_occupancy`.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    resolution : int
        Dense side R, a positive multiple of 8.

    Returns
    -------
    GridOctree
        Grid (1, R/8, R/8, R/8), C = 1 (see :func:`from_occupancy`).

    Raises
    ------
    ValueError
        If ``resolution`` is not a positive multiple of 8.

    Thesis: §4.4.1 (voxelization with 1/16 padding; see
    :func:`thesislib.octree.voxelize.normalize_mesh` for the convention)
    """
    if int(resolution) != resolution or resolution <= 0 or resolution % 8:
        raise ValueError(f"resolution: must be a positive multiple of 8, got {resolution}")
    from thesislib.octree.voxelize import voxelize_mesh
    occ = voxelize_mesh(mesh, int(resolution))
    return from_occupancy(torch.from_numpy(np.asarray(occ, dtype=bool)[None].copy()))


def from_points(points, features, grid) -> GridOctree:
    """Grid-octree of a point cloud: occupied voxels at the finest level, averaged features.

    .. math:: O_v = \\frac{1}{|P_v|} \\sum_{p \\in P_v} f_p, \\qquad P_v = \\{p : \\lfloor p \\rfloor = v\\},
              \\qquad O_\\ell = 0 \\text{ for empty leaves}

    Parameters
    ----------
    points : Tensor or ndarray, shape (P, 3)
        Coordinates (d, h, w) in voxel units inside [0, 8D) x [0, 8H) x [0, 8W).
    features : Tensor or ndarray, shape (P, C)
    grid : tuple
        (D, H, W) or (1, D, H, W).

    Returns
    -------
    GridOctree
        N = 1; dtype of ``features`` (float32 for non-floats).

    Raises
    ------
    ValueError
        On bad shapes, N != 1, or points outside the grid.

    Thesis: §4.4.3
    """
    grid = tuple(int(g) for g in grid)
    grid = (1,) + grid if len(grid) == 3 else grid
    if len(grid) != 4 or grid[0] != 1 or min(grid) < 1:
        raise ValueError(f"grid: needs (D, H, W) or (1, D, H, W) positive ints, got {grid}")
    _check_cpu(points, "points")
    _check_cpu(features, "features")
    points = torch.as_tensor(points, dtype=torch.float64)
    features = torch.as_tensor(features)
    if points.dim() != 2 or points.shape[1] != 3:
        raise ValueError(f"points: needs shape (P, 3), got {tuple(points.shape)}")
    if features.dim() != 2 or features.shape[0] != points.shape[0]:
        raise ValueError(f"features: needs shape ({points.shape[0]}, C), got {tuple(features.shape)}")
    extent = torch.tensor(grid[1:]) * 8
    vox = torch.floor(points).to(torch.int64)
    if not torch.isfinite(points).all() or ((vox < 0) | (vox >= extent)).any():
        raise ValueError(f"points: coordinates must lie in [0, {tuple(extent.tolist())})")
    mask = torch.zeros((1,) + tuple(extent.tolist()), dtype=torch.bool)
    mask[0, vox[:, 0], vox[:, 1], vox[:, 2]] = True
    structure = structure_from_finest_mask(mask, 0)
    coords = torch.cat([torch.zeros(len(vox), 1, dtype=torch.int64), vox], 1).contiguous()
    rows = _ext.voxel_rows(structure.trees, structure.prefix_leafs, list(grid), coords)
    sums = torch.zeros(structure.n_leaves, features.shape[1], dtype=torch.float64)
    sums.index_add_(0, rows, features.to(torch.float64))
    counts = torch.bincount(rows, minlength=structure.n_leaves).clamp(min=1).to(torch.float64)
    dtype = features.dtype if features.dtype in (torch.float32, torch.float64) else torch.float32
    return structure.with_data((sums / counts[:, None]).to(dtype).contiguous())
