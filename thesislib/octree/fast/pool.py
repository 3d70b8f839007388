"""Grid pooling and unpooling and their gradients (mirrors :mod:`thesislib.octree.reference.pool`).

Thesis: §4.3.1.2, Eq. (4.11)-(4.14), Fig. 4.9-4.10
"""
from __future__ import annotations

import torch

from thesislib.octree.fast._extension import _ext
from thesislib.octree.fast.container import GridOctree, _check_octree, _dense_input, _make
from thesislib.octree.fast.convert import _mode


POOL_MODES = ("avg", "max")


def grid_pool(o: GridOctree, mode: str = "max") -> GridOctree:
    """Grid pooling: 2×2×2 trees → one tree one level deeper; finest voxels pooled (Eq. 4.11-4.12).

    .. math:: O^\\text{out}[i,j,k] = \\begin{cases} O^\\text{in}[2i, 2j, 2k] & \\mathrm{ocd}(2i,2j,2k) < 3 \\\\
              \\operatorname{pool}_{l,m,n \\in \\{0,1\\}} O^\\text{in}[2i+l, 2j+m, 2k+n] & \\text{else}
              \\end{cases}

    Parameters
    ----------
    o : GridOctree
        Input with grid (N, 2D, 2H, 2W).
    mode : {"max", "avg"}

    Returns
    -------
    GridOctree
        Grid (N, D, H, W); every output root is split.

    Raises
    ------
    ValueError
        If D, H, W are not even or the mode is unknown.

    Thesis: §4.3.1.2, Eq. (4.11)-(4.12), Fig. 4.9
    """
    _check_octree(o)
    m = _mode(mode, POOL_MODES)
    _check_even(o.grid)
    trees, prefix, data = _ext.grid_pool(o.trees, o.prefix_leafs, o.data.detach(), list(o.grid), m)
    n, d, h, w = o.grid
    return _make(trees, prefix, data, (n, d // 2, h // 2, w // 2))


def _check_even(grid) -> None:
    if any(g % 2 for g in grid[1:]):
        raise ValueError(f"o.grid: D, H, W must be even for grid pooling, got {tuple(grid)}")


def grid_pool_backward(o: GridOctree, grad_out: torch.Tensor, mode: str = "max",
                       out: GridOctree | None = None) -> torch.Tensor:
    """Gradient of :func:`grid_pool` w.r.t. the input data.

    .. math:: \\frac{\\partial L}{\\partial O^\\text{in}_m} = \\sum_{\\ell} g_\\ell \\sum_{j \\in \\{0,1\\}^3}
              [\\mathrm{src}_{\\ell j} = m] \\cdot \\begin{cases} 1/8 & \\text{avg} \\\\
              [j = \\arg\\max_{j'} O^\\text{in}_{\\mathrm{src}_{\\ell j'}}] & \\text{max (first maximum)} \\end{cases}

    where :math:`\\mathrm{src}_{\\ell j}` is the input leaf holding the j-th of the 2³ input
    voxels pooled into output leaf ℓ (a copied cell has all eight in one input leaf, so its
    gradient passes unchanged) and :math:`g = \\partial L / \\partial O^\\text{out}`.

    Parameters
    ----------
    o : GridOctree
        Forward input.
    grad_out : Tensor, shape (n_leaves of grid_pool(o), C)
    mode : {"max", "avg"}
    out : GridOctree, optional
        The forward output (only its trees and prefix_leafs are read); without it the output
        structure is rebuilt by pooling one channel of ``o``.

    Returns
    -------
    Tensor, shape (o.n_leaves, C)

    Thesis: §4.3.1.2, Eq. (4.12)
    """
    _check_octree(o)
    m = _mode(mode, POOL_MODES)
    _check_even(o.grid)
    if out is None:
        out = grid_pool(o.with_data(o.data[:, :1].contiguous()), "avg")  # output structure only
    return _ext.grid_pool_backward(o.trees, o.prefix_leafs, o.data.detach(), list(o.grid), out.trees,
                                   out.prefix_leafs, _dense_input(grad_out, "grad_out"), m)


def _unpool_structure(o: GridOctree, guide: GridOctree | None) -> tuple[torch.Tensor, torch.Tensor, tuple]:
    _check_octree(o)
    n, d, h, w = o.grid
    grid = (n, 2 * d, 2 * h, 2 * w)
    if guide is None:
        trees, prefix = _ext.unpool_structure(o.trees, list(o.grid))
        return trees, prefix, grid
    _check_octree(guide, "guide")
    if tuple(guide.grid) != grid:
        raise ValueError(f"guide: needs grid {grid} (twice the input's), got {tuple(guide.grid)}")
    return guide.trees, guide.prefix_leafs, grid


def grid_unpool(o: GridOctree, guide: GridOctree | None = None) -> GridOctree:
    """Grid unpooling: grid doubles, cells one level shallower, nearest-neighbour data (Eq. 4.13-4.14).

    .. math:: O^\\text{out}[i, j, k] = O^\\text{in}[\\lfloor i/2 \\rfloor, \\lfloor j/2 \\rfloor,
              \\lfloor k/2 \\rfloor]

    With ``guide`` the output has the guide's structure and every leaf takes the value of the
    input cell containing its first voxel (Fig. 4.10c-d, OctNet's guided unpooling).

    Parameters
    ----------
    o : GridOctree
        Input with grid (N, D, H, W).
    guide : GridOctree, optional
        Structure with grid (N, 2D, 2H, 2W).

    Returns
    -------
    GridOctree
        Grid (N, 2D, 2H, 2W).

    Raises
    ------
    ValueError
        If the guide's grid is not twice the input's.

    Thesis: §4.3.1.2, Eq. (4.13)-(4.14), Fig. 4.10
    """
    trees, prefix, grid = _unpool_structure(o, guide)
    data = _ext.grid_unpool(o.trees, o.prefix_leafs, o.data.detach(), list(o.grid), trees, prefix)
    return _make(trees, prefix, data, grid)


def grid_unpool_backward(o: GridOctree, grad_out: torch.Tensor, guide: GridOctree | None = None) -> torch.Tensor:
    """Gradient of :func:`grid_unpool` w.r.t. the input data: sum over the copies of each cell.

    .. math:: \\frac{\\partial L}{\\partial O^\\text{in}_m} = \\sum_{\\ell : \\mathrm{src}(\\ell) = m} g_\\ell

    where :math:`\\mathrm{src}(\\ell)` is the input leaf whose value output leaf ℓ copies.

    Parameters
    ----------
    o : GridOctree
        Forward input.
    grad_out : Tensor, shape (n_leaves of the output, C)
    guide : GridOctree, optional
        As in :func:`grid_unpool`.

    Returns
    -------
    Tensor, shape (o.n_leaves, C)

    Thesis: §4.3.1.2, Eq. (4.14)
    """
    trees, prefix, _ = _unpool_structure(o, guide)
    return _ext.grid_unpool_backward(o.trees, o.prefix_leafs, list(o.grid), trees, prefix,
                                     _dense_input(grad_out, "grad_out"))
