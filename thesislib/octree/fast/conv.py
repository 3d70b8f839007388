"""The octree convolution with a 3³ kernel and its gradients (mirrors
:mod:`thesislib.octree.reference.conv`).

Thesis: §4.3.1.2, Eq. (4.9)-(4.10), Fig. 4.7-4.8
"""
from __future__ import annotations

import torch

from thesislib.octree.fast._extension import _ext
from thesislib.octree.fast.container import GridOctree, _check_cpu, _check_data_tensor, _check_octree, _dense_input, _make


#: Attribute of a ``trees`` tensor that caches its voxel table (see :func:`voxel_table`).
_TABLE_ATTR = "_thesislib_voxel_table"


def voxel_table(o: GridOctree) -> list[torch.Tensor]:
    """The voxel -> leaf-row table of ``o``'s split trees, built once per structure.

    .. math:: \\mathrm{slot}_t = \\#\\{t' < t : t' \\text{ split}\\} \\ (-1 \\text{ if } t
              \\text{ is one leaf}), \\qquad \\mathrm{rows}[512\\,\\mathrm{slot}_t + 64 d + 8 h + w]
              = p_t + \\mathrm{data\\_idx}_t(d, h, w)

    with :math:`p_t` the tree's ``prefix_leafs`` entry and data_idx Eq. (4.3) of the deepest
    cell holding local voxel (d, h, w). Every convolution kernel gathers its 10³ patches through
    this table; the layers of a network stage share one structure (the same ``trees`` tensor), so
    the table is cached on ``o.trees`` and reused by every forward and backward convolution on
    it. The cache entry is keyed by the ``prefix_leafs`` tensor and the version counters of both
    tensors, so an in-place change of either through torch (or another ``prefix_leafs``) builds a
    new table; changes that bypass torch's version counter (writing through a NumPy view) are not
    seen.

    Parameters
    ----------
    o : GridOctree

    Returns
    -------
    list of Tensor
        ``[slot, rows]``, int32, shapes (n_blocks,) and (512 n_split,).

    Thesis: §4.3.1.1, Eq. (4.3) (the data index); §4.3.1.2, Fig. 4.8 (the neighbourhood a
    convolution reads)
    """
    _check_octree(o)
    t, p = o.trees, o.prefix_leafs
    key = (t._version, p._version)
    cached = getattr(t, _TABLE_ATTR, None)
    if cached is not None and cached[0] is p and cached[1] == key:
        return cached[2]
    table = list(_ext.voxel_table(t, p, list(o.grid)))
    setattr(t, _TABLE_ATTR, (p, key, table))
    return table


def _table(o: GridOctree) -> dict:
    """``table=`` for an extension call: the cached voxel table, if the extension in use takes one
    (``benchmarks/`` swap in older builds, which do not)."""
    return {"table": voxel_table(o)} if hasattr(_ext, "voxel_table") else {}


def _check_conv_args(o: GridOctree, weight, bias) -> None:
    _check_octree(o)
    _check_cpu(weight, "weight")
    _check_cpu(bias, "bias")
    _check_data_tensor(o.data, "o.data")
    if o.data.dim() != 2:
        raise ValueError(f"o.data: needs shape (n_leaves, C_in), got {tuple(o.data.shape)}")
    if not isinstance(weight, torch.Tensor) or weight.dim() != 5 or tuple(weight.shape[1:]) != (o.channels, 3, 3, 3):
        raise ValueError(f"weight: needs shape (C_out, C_in={o.channels}, 3, 3, 3), got "
                         f"{tuple(getattr(weight, 'shape', ()))}")
    if weight.dtype != o.data.dtype:
        raise TypeError(f"weight: dtype {weight.dtype} differs from the data dtype {o.data.dtype}")
    if bias is not None and (not isinstance(bias, torch.Tensor) or tuple(bias.shape) != (weight.shape[0],)):
        raise ValueError(f"bias: needs shape ({weight.shape[0]},), got {tuple(getattr(bias, 'shape', ()))}")


def conv3x3x3(o: GridOctree, weight: torch.Tensor, bias: torch.Tensor | None = None) -> GridOctree:
    """Octree convolution with a 3³ kernel, averaged over every output cell (Eq. 4.10).

    .. math:: O^\\text{out}_\\ell = b + \\frac{1}{|\\Omega_\\ell|} \\sum_{v \\in \\Omega_\\ell}
              \\sum_{l,m,n=0}^{2} W_{l,m,n}\\, T_{v + (l-1, m-1, n-1)}, \\quad T = \\mathrm{oc2ten}(O)
              \\text{ zero-padded}

    or, in terms of the input leaves (Fig. 4.8: the constant part ``n_o O_ℓ`` and the truncated
    kernels on corners, edges and faces, which read neighbouring leaves only):

    .. math:: O^\\text{out}_\\ell = b + \\frac{1}{s_\\ell^3} \\sum_{o \\in \\{-1,0,1\\}^3}
              W_o \\Big( n_o(s_\\ell)\\, O^\\text{in}_\\ell + \\sum_{r \\in R_o(s_\\ell)}
              O^\\text{in}[p_\\ell + r + o] \\Big)

    with :math:`s_\\ell` the side and :math:`p_\\ell` the origin of leaf ℓ. It is
    computed tree by tree from a 10³ patch of the dense input (the tree's 8³ voxels and the
    one-voxel halo of face, edge and corner slabs of its neighbours, Fig. 4.8): a size-1 leaf's
    column is its 27 patch neighbours, a larger cell's the 27 shifted-cell averages by separable
    window sums, and 8 columns at a time are contracted with the weight in vector registers
    (AVX-512 where the CPU has it), so no column matrix is written. :func:`oc2col` writes the
    same columns out: ``oc2col(o) @ W.permute(0, 2, 3, 4, 1).reshape(C_out, -1).T + b`` equals
    this function.

    Parameters
    ----------
    o : GridOctree
        Input O with C_in channels.
    weight : Tensor, shape (C_out, C_in, 3, 3, 3)
        W, torch's conv3d convention (cross-correlation).
    bias : Tensor, shape (C_out,), optional

    Returns
    -------
    GridOctree
        Same structure, C_out channels.

    Raises
    ------
    ValueError, TypeError
        On wrong weight/bias shapes or dtypes.

    Thesis: §4.3.1.2, Eq. (4.9)-(4.10), Fig. 4.7-4.8
    """
    _check_conv_args(o, weight, bias)
    w = weight.detach().contiguous()
    b = torch.zeros(w.shape[0], dtype=w.dtype) if bias is None else bias.detach().to(w.dtype).contiguous()
    out = _ext.conv3x3x3(o.trees, o.prefix_leafs, o.data.detach(), list(o.grid), w, b, **_table(o))
    return _make(o.trees, o.prefix_leafs, out, o.grid)


def conv3x3x3_backward(o: GridOctree, weight: torch.Tensor, grad_out: torch.Tensor, need_data: bool = True,
                       need_weight: bool = True) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor]:
    """Gradients of :func:`conv3x3x3` w.r.t. data, weight and bias.

    .. math:: \\frac{\\partial L}{\\partial W} = \\mathrm{col}^\\top G, \\qquad
              \\frac{\\partial L}{\\partial b} = \\textstyle\\sum_\\ell G_\\ell, \\qquad
              \\frac{\\partial L}{\\partial O_j} = |\\Omega_j| \\,
              \\mathrm{conv}\\bigl(G / |\\Omega|,\\ \\tilde W\\bigr)_j

    with :math:`\\tilde W_{ci,co,l,m,n} = W_{co,ci,2-l,2-m,2-n}` (the adjoint of averaging a
    correlation over cells is summing the flipped correlation over cells) and
    :math:`\\mathrm{col}` the column matrix of :func:`oc2col`; in terms of leaves, with
    :math:`g = G` and :math:`S_{o,\\ell} = \\sum_{r \\in R_o(s_\\ell)} O[p_\\ell + r + o]`:

    .. math:: \\frac{\\partial L}{\\partial b} = \\sum_\\ell g_\\ell, \\quad
              \\frac{\\partial L}{\\partial W_o} = \\sum_\\ell \\frac{g_\\ell}{s_\\ell^3}
              \\big(n_o O_\\ell + S_{o,\\ell}\\big)^\\top, \\quad
              \\frac{\\partial L}{\\partial O_m} = \\sum_{\\ell, o} \\frac{W_o^\\top g_\\ell}{s_\\ell^3}
              \\big(n_o [m = \\ell] + \\#\\{r \\in R_o(s_\\ell) : \\text{leaf}(p_\\ell + r + o) = m\\}\\big)

    Parameters
    ----------
    o : GridOctree
        Forward input.
    weight : Tensor, shape (C_out, C_in, 3, 3, 3)
    grad_out : Tensor, shape (n_leaves, C_out)
        G.
    need_data, need_weight : bool
        Compute the data / weight gradient (else that entry is None and its pass is skipped).

    Returns
    -------
    grad_data : Tensor (n_leaves, C_in) or None
    grad_weight : Tensor (C_out, C_in, 3, 3, 3) or None
        Accumulated tree by tree from the same 10³ patches as the forward pass (8 columns at a
        time times 8 rows of G, in registers), so the column matrix is never written.
    grad_bias : Tensor (C_out,)

    Thesis: §4.3.1.2, Eq. (4.10), Fig. 4.8
    """
    _check_conv_args(o, weight, None)
    g = _dense_input(grad_out, "grad_out")
    gd, gw, gb = _ext.conv3x3x3_backward(o.trees, o.prefix_leafs, o.data.detach(), list(o.grid),
                                         weight.detach().contiguous(), g, bool(need_data), bool(need_weight),
                                         **_table(o))
    return gd, gw, gb


def oc2col(o: GridOctree) -> torch.Tensor:
    """Column matrix of Eq. (4.10): per leaf the averages of T over the 27 shifted cells.

    .. math:: \\mathrm{col}_{\\ell,\\ k C + c} = \\frac{1}{|\\Omega_\\ell|}
              \\sum_{v \\in \\Omega_\\ell + \\delta_k} T_{c, v}

    Parameters
    ----------
    o : GridOctree

    Returns
    -------
    Tensor, shape (n_leaves, 27 C)
        Column ``k * C + c`` with ``k = 9 kd + 3 kh + kw``: the layout of
        ``weight.permute(0, 2, 3, 4, 1).reshape(C_out, -1)``.

    Thesis: §4.3.1.2, Eq. (4.10), Fig. 4.8
    """
    _check_octree(o)
    return _ext.oc2col(o.trees, o.prefix_leafs, o.data.detach(), list(o.grid), **_table(o))
