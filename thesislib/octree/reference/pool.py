"""Grid pooling and (guided) grid unpooling (Thesis §4.3.1.2, Eq. 4.11-4.14, Fig. 4.9-4.10)."""
from __future__ import annotations

import numpy as np

from .container import (GridOctree, leaf_cells, leaf_index_map, leaves_per_tree, make_octree, tree_bits,
                        trees_from_bits)
from .convert import check_mode

POOL2_MODES = ("max", "avg")
_CORNERS = np.array([(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)], dtype=np.int64)


def _check_octree(o, name: str = "o") -> GridOctree:
    if not isinstance(o, GridOctree):
        raise TypeError(f"{name}: needs a GridOctree, got {type(o).__name__}")
    return o.validate()                 # names the tree / bit / field of an inconsistent input


def _n_leaves(trees: np.ndarray) -> int:
    return int(leaves_per_tree(trees).sum())


def _pooled_trees(trees: np.ndarray, grid) -> np.ndarray:
    """Output bit strings of grid pooling: 8 input trees become the 8 children of one root."""
    n, d, h, w = grid
    bits = tree_bits(trees).reshape(n, d // 2, 2, h // 2, 2, w // 2, 2, 73)
    bits = bits.transpose(0, 1, 3, 5, 2, 4, 6, 7).reshape(-1, 8, 73)   # child k = a*4 + b*2 + c
    out = np.zeros((bits.shape[0], 73), dtype=bool)
    out[:, 0] = True                                   # OctNet: the root is always split
    out[:, 1:9] = bits[:, :, 0]                        # input roots -> depth 1
    out[:, 9:73] = bits[:, :, 1:9].reshape(-1, 64)     # input depth-1 bits -> depth 2
    return trees_from_bits(out)


def _pool_sources(o: GridOctree, out: GridOctree) -> np.ndarray:
    """Input leaf indices of the 2³ input voxels under each output leaf's first voxel, (L_out, 8)."""
    cells = leaf_cells(out)
    lmap = leaf_index_map(o)
    p = np.stack([cells.d, cells.h, cells.w], axis=1)[:, None, :] * 2 + _CORNERS[None]
    return lmap[cells.n[:, None], p[..., 0], p[..., 1], p[..., 2]]


def grid_pool(o: GridOctree, mode: str = "max") -> GridOctree:
    """2³ grid pooling: halve the grid, move every cell one level deeper (Eq. 4.11-4.12).

    .. math:: O^\\text{out}[i,j,k] = \\begin{cases} O^\\text{in}[2i, 2j, 2k] & \\mathrm{ocd}(2i,2j,2k) < 3 \\\\
              \\operatorname{pool}_{l,m,n \\in \\{0,1\\}} O^\\text{in}[2i+l, 2j+m, 2k+n] & \\text{else}
              \\end{cases}

    Every 2×2×2 block of input trees forms one output tree (root always split); input cells
    of side s become output cells of side s/2, and the depth-3 input voxels are pooled.
    (For ocd < 3 the 2³ voxels lie in one cell, so both cases are the same pooling.)

    Parameters
    ----------
    o : GridOctree
        Input, grid (N, 2D, 2H, 2W).
    mode : {"max", "avg"}

    Returns
    -------
    GridOctree
        Grid (N, D, H, W), same channels.

    Raises
    ------
    ValueError
        If a grid side is odd or ``mode`` is unknown.

    Thesis: §4.3.1.2, Eq. (4.11)-(4.12), Fig. 4.9
    """
    _check_octree(o)
    check_mode(mode, POOL2_MODES)
    n, d, h, w = o.grid
    if d % 2 or h % 2 or w % 2:
        raise ValueError(f"o: grid_pool needs even grid sides (D, H, W), got {(d, h, w)}")
    trees = _pooled_trees(o.trees, o.grid)
    structure = make_octree(trees, np.zeros((_n_leaves(trees), 0)), (n, d // 2, h // 2, w // 2))
    values = o.data[_pool_sources(o, structure)]                       # (L_out, 8, C)
    pooled = values.max(axis=1) if mode == "max" else values.mean(axis=1, dtype=np.float64)
    return structure.with_data(pooled.astype(o.data.dtype))


def grid_pool_backward(o: GridOctree, grad_out: np.ndarray, mode: str = "max",
                       out: GridOctree | None = None) -> np.ndarray:
    """Gradient of :func:`grid_pool` with respect to the input leaf data.

    .. math:: \\frac{\\partial L}{\\partial O^\\text{in}_m} = \\sum_{\\ell} g_\\ell \\sum_{j \\in \\{0,1\\}^3}
              [\\mathrm{src}_{\\ell j} = m] \\cdot \\begin{cases} 1/8 & \\text{avg} \\\\
              [j = \\arg\\max_{j'} O^\\text{in}_{\\mathrm{src}_{\\ell j'}}] & \\text{max (first maximum)} \\end{cases}

    Parameters
    ----------
    o : GridOctree
        The forward input.
    grad_out : ndarray, shape (n_leaves_out, C)
    mode : {"max", "avg"}
    out : GridOctree, optional
        The forward output (only its structure is read); without it the input is pooled again.

    Returns
    -------
    ndarray, shape (o.n_leaves, C)

    Raises
    ------
    ValueError
        On shape mismatches, odd grids or an unknown mode.

    Thesis: §4.3.1.2, Eq. (4.12)
    """
    if out is None:
        out = grid_pool(o, mode)
    grad_out = np.asarray(grad_out)
    want = (out.n_leaves, o.channels)
    if grad_out.shape != want:
        raise ValueError(f"grad_out: needs shape {want}, got {grad_out.shape}")
    src = _pool_sources(o, out)                                        # (L_out, 8)
    g = grad_out.astype(np.float64)
    grad = np.zeros((o.n_leaves, o.channels))
    for c in range(o.channels):
        if mode == "avg":
            idx, weights = src.ravel(), np.repeat(g[:, c] / 8.0, 8)
        else:
            idx = src[np.arange(src.shape[0]), np.argmax(o.data[src, c], axis=1)]
            weights = g[:, c]
        grad[:, c] = np.bincount(idx, weights=weights, minlength=o.n_leaves)
    return grad.astype(np.result_type(o.data.dtype, grad_out.dtype))


def _unpooled_trees(trees: np.ndarray, grid) -> np.ndarray:
    """Output bit strings of grid unpooling: every depth-1 cell becomes a tree."""
    n, d, h, w = grid
    bits = tree_bits(trees)
    k = np.arange(8)
    sub = np.zeros((bits.shape[0], 8, 73), dtype=bool)
    sub[:, :, 0] = bits[:, 1 + k]                                     # depth-1 bit -> new root
    sub[:, :, 1:9] = bits[:, 9 + 8 * k[:, None] + k[None, :]]         # its children -> depth 1
    sub = sub.reshape(n, d, h, w, 2, 2, 2, 73).transpose(0, 1, 4, 2, 5, 3, 6, 7)
    return trees_from_bits(sub.reshape(-1, 73))


def _check_guide(o: GridOctree, guide: GridOctree) -> None:
    _check_octree(guide, "guide")
    n, d, h, w = o.grid
    if guide.grid != (n, 2 * d, 2 * h, 2 * w):
        raise ValueError(f"guide: needs grid {(n, 2 * d, 2 * h, 2 * w)} (the doubled input grid), "
                         f"got {guide.grid}")


def _unpool_sources(o: GridOctree, out: GridOctree) -> np.ndarray:
    """Input leaf containing input voxel ⌊p/2⌋ for the first voxel p of each output leaf."""
    cells = leaf_cells(out)
    return leaf_index_map(o)[cells.n, cells.d // 2, cells.h // 2, cells.w // 2]


def _unpool_structure(o: GridOctree, guide: GridOctree | None) -> GridOctree:
    if guide is not None:
        _check_guide(o, guide)
        return guide
    n, d, h, w = o.grid
    trees = _unpooled_trees(o.trees, o.grid)
    return make_octree(trees, np.zeros((_n_leaves(trees), 0)), (n, 2 * d, 2 * h, 2 * w))


def grid_unpool(o: GridOctree, guide: GridOctree | None = None) -> GridOctree:
    """2³ nearest-neighbour grid unpooling, optionally onto a guide structure (Eq. 4.13-4.14).

    .. math:: O^\\text{out}[i, j, k] = O^\\text{in}[\\lfloor i/2 \\rfloor, \\lfloor j/2 \\rfloor, \\lfloor k/2 \\rfloor]

    Without a guide every cell doubles its side and moves one level up (each depth-1 cell
    becomes a shallow octree; a root leaf becomes 8 root leaves).  With a guide (grid
    (N, 2D, 2H, 2W)) the output has the guide's trees and every leaf takes the value of the
    input cell containing it (Fig. 4.10c-d).  Where a guide leaf is coarser than the
    unpooled input (it spans several input cells; OctNet leaves this case undefined) it
    takes the value at its first voxel, O^in[⌊p/2⌋] for the leaf origin p.

    Parameters
    ----------
    o : GridOctree
        Input, grid (N, D, H, W).
    guide : GridOctree, optional
        Output structure (its data is ignored).

    Returns
    -------
    GridOctree
        Grid (N, 2D, 2H, 2W), same channels.

    Raises
    ------
    ValueError
        If the guide's grid is not the doubled input grid.

    Thesis: §4.3.1.2, Eq. (4.13)-(4.14), Fig. 4.10
    """
    _check_octree(o)
    structure = _unpool_structure(o, guide)
    return structure.with_data(o.data[_unpool_sources(o, structure)])


def grid_unpool_backward(o: GridOctree, grad_out: np.ndarray,
                         guide: GridOctree | None = None) -> np.ndarray:
    """Gradient of :func:`grid_unpool` with respect to the input leaf data.

    .. math:: \\frac{\\partial L}{\\partial O^\\text{in}_m} = \\sum_{\\ell : \\mathrm{src}(\\ell) = m} g_\\ell

    Parameters
    ----------
    o : GridOctree
        The forward input.
    grad_out : ndarray, shape (n_leaves_out, C)
    guide : GridOctree, optional
        The guide used in the forward pass.

    Returns
    -------
    ndarray, shape (o.n_leaves, C)

    Raises
    ------
    ValueError
        On shape mismatches.

    Thesis: §4.3.1.2, Eq. (4.14)
    """
    _check_octree(o)
    structure = _unpool_structure(o, guide)
    grad_out = np.asarray(grad_out)
    if grad_out.shape != (structure.n_leaves, o.channels):
        raise ValueError(f"grad_out: needs shape ({structure.n_leaves}, {o.channels}), got {grad_out.shape}")
    src = _unpool_sources(o, structure)
    grad = np.stack([np.bincount(src, weights=grad_out[:, c].astype(np.float64), minlength=o.n_leaves)
                     for c in range(o.channels)], axis=1).reshape(o.n_leaves, o.channels)
    return grad.astype(np.result_type(o.data.dtype, grad_out.dtype))
