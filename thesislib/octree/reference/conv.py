"""3x3x3 convolution on the hybrid grid-octree (Thesis §4.3.1.2, Eq. 4.9-4.10, Fig. 4.7-4.8).

Convention (torch's ``conv3d``): the dense operation is the zero-padded cross-correlation

.. math:: T^\\text{out}_{c,v} = b_c + \\sum_{c'} \\sum_{o \\in \\{-1,0,1\\}^3} W_{c,c',o+1}\\, T^\\text{in}_{c', v+o},

i.e. ``weight[co, ci, kd, kh, kw]`` multiplies the input at offset (kd-1, kh-1, kw-1).  The
octree convolution (Eq. 4.10) averages this response over every leaf cell Ω:
``conv3x3x3(o) == ten2oc(conv3d(to_dense(o), padding=1), o, "avg")``.

Two implementations:

* :func:`conv3x3x3_literal` evaluates the dense response at every voxel and pools it;
* :func:`conv3x3x3` is the decomposition of Fig. 4.8.  For a leaf of side s with value x,

  .. math:: \\sum_{v \\in \\Omega} T^\\text{out}_v = s^3 b + \\sum_o W_o \\big(n_o(s)\\, x + S_o\\big),
            \\qquad n_o(s) = \\prod_i (s - |o_i|),

  where the first term is the constant interior (the kernel applied once to x, weighted by how
  many voxels see x at that offset) and ``S_o`` sums the *neighbouring* leaf values that the
  truncated kernels of the face, edge and corner voxels reach with offset o.  The cell's own
  dense block is never formed.

:func:`conv3x3x3_cell` performs the same decomposition for one cell voxel by voxel with a
multiplication counter; :func:`conv3x3x3_mult_count` reproduces the thesis's 3,203 vs 13,824
multiplications for an 8³ cell.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from .container import GridOctree, leaf_cells, leaf_index_map

OFFSETS = np.array(list(itertools.product((-1, 0, 1), repeat=3)), dtype=np.int64)
"""The 27 kernel offsets o in (kd, kh, kw) raster order; ``OFFSETS[k] + 1`` indexes the weight."""


def check_conv_args(o: GridOctree, weight: np.ndarray, bias: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Validate weight (C_out, C_in, 3, 3, 3) against the input channels and bias (C_out,).

    .. math:: W \\in \\mathbb{R}^{C_\\text{out} \\times C_\\text{in} \\times 3 \\times 3 \\times 3},\\quad
              b \\in \\mathbb{R}^{C_\\text{out}}

    Parameters
    ----------
    o : GridOctree
        Input with C_in channels.
    weight : ndarray, shape (C_out, C_in, 3, 3, 3)
    bias : ndarray, shape (C_out,), or None (zeros)

    Returns
    -------
    (weight, bias) : tuple of ndarray

    Raises
    ------
    ValueError
        If the shapes do not match (naming ``weight`` or ``bias``), or ``o`` is inconsistent
        (see :meth:`GridOctree.validate`).

    Thesis: §4.3.1.2, Eq. (4.9)
    """
    o.validate()                       # names the tree / bit / field of an inconsistent input
    weight = np.asarray(weight)
    if weight.ndim != 5 or weight.shape[1] != o.channels or weight.shape[2:] != (3, 3, 3):
        raise ValueError(f"weight: needs shape (C_out, {o.channels}, 3, 3, 3) for an input with "
                         f"{o.channels} channels, got {weight.shape}")
    c_out = weight.shape[0]
    bias = np.zeros(c_out, weight.dtype) if bias is None else np.asarray(bias)
    if bias.shape != (c_out,):
        raise ValueError(f"bias: needs shape ({c_out},), got {bias.shape}")
    return weight, bias


def _kernel(weight: np.ndarray, offset) -> np.ndarray:
    """W_o, the (C_out, C_in) matrix for offset o in {-1, 0, 1}^3."""
    kd, kh, kw = (int(v) + 1 for v in offset)
    return weight[:, :, kd, kh, kw]


def _padded_lookup(o: GridOctree) -> tuple[np.ndarray, np.ndarray]:
    """Leaf index map padded by one voxel (pointing to an appended zero row) and that data."""
    lmap = np.pad(leaf_index_map(o), ((0, 0), (1, 1), (1, 1), (1, 1)), constant_values=o.n_leaves)
    data_ext = np.concatenate([o.data, np.zeros((1, o.channels), o.data.dtype)], axis=0)
    return lmap, data_ext


def _out_dtype(o: GridOctree, weight: np.ndarray) -> np.dtype:
    return np.result_type(o.data.dtype, weight.dtype, np.float32)


# ----------------------------------------------------------------------------- literal
def conv3x3x3_literal(o: GridOctree, weight: np.ndarray, bias: np.ndarray | None = None) -> GridOctree:
    """Octree convolution by its definition: dense response at every voxel, pooled per cell.

    .. math:: O^\\text{out}[i,j,k] = \\operatorname*{avg}_{(i',j',k') \\in \\Omega[i,j,k]} T_{i',j',k'},
              \\qquad T_{i,j,k} = \\sum_{l,m,n} W_{l,m,n}\\, O^\\text{in}[i+l-1, j+m-1, k+n-1]

    (zero outside the volume).  Costs 27 kernel applications per voxel.

    Parameters
    ----------
    o : GridOctree
        Input O^in with C_in channels.
    weight : ndarray, shape (C_out, C_in, 3, 3, 3)
    bias : ndarray, shape (C_out,), optional

    Returns
    -------
    GridOctree
        Same structure, C_out channels.

    Raises
    ------
    ValueError
        On mismatched channels or shapes.

    Thesis: §4.3.1.2, Eq. (4.10), Fig. 4.7
    """
    weight, bias = check_conv_args(o, weight, bias)
    lmap, data_ext = _padded_lookup(o)
    n, x, y, z = lmap.shape[0], lmap.shape[1] - 2, lmap.shape[2] - 2, lmap.shape[3] - 2
    response = np.zeros((n, x, y, z, weight.shape[0]), dtype=np.float64)
    for off in OFFSETS:
        kd, kh, kw = off + 1
        neighbour = data_ext[lmap[:, kd:kd + x, kh:kh + y, kw:kw + z]]     # O^in[v + o]
        response += neighbour @ _kernel(weight, off).T.astype(np.float64)
    idx = leaf_index_map(o).ravel()
    flat = response.reshape(idx.size, -1)
    volume = np.bincount(idx, minlength=o.n_leaves).astype(np.float64)
    pooled = np.stack([np.bincount(idx, weights=flat[:, c], minlength=o.n_leaves)
                       for c in range(flat.shape[1])], axis=1) / volume[:, None]
    return o.with_data((pooled + bias).astype(_out_dtype(o, weight)))


# ----------------------------------------------------------------------------- Fig. 4.8
def overlap_count(s: int, offset) -> int:
    """Number of voxels v of an s³ cell with v + o still inside the cell.

    .. math:: n_o(s) = \\prod_{i=1}^{3} (s - |o_i|)

    Parameters
    ----------
    s : int
        Cell side.
    offset : sequence of 3 ints in {-1, 0, 1}
        Kernel offset o.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        Never for valid offsets.

    Thesis: §4.3.1.2, Fig. 4.8a (the constant part)
    """
    return int(np.prod([s - abs(int(v)) for v in offset]))


def overlap_counts(s: int) -> np.ndarray:
    """n_o(s) for all 27 offsets in ``OFFSETS`` order.

    .. math:: (n_{o_0}(s), \\dots, n_{o_{26}}(s))

    Parameters
    ----------
    s : int
        Cell side.

    Returns
    -------
    ndarray of float64, shape (27,)

    Raises
    ------
    ValueError
        Never.

    Thesis: §4.3.1.2, Fig. 4.8a
    """
    return np.array([overlap_count(s, off) for off in OFFSETS], dtype=np.float64)


def truncated_positions(s: int, offset) -> np.ndarray:
    """Cell-local voxels r of an s³ cell whose truncated kernel contains offset o.

    .. math:: R_o(s) = \\{ r \\in [0, s)^3 : r + o \\notin [0, s)^3 \\}

    (boundary voxels: faces, edges and corners; empty for o = 0).

    Parameters
    ----------
    s : int
        Cell side.
    offset : sequence of 3 ints in {-1, 0, 1}
        Kernel offset o.

    Returns
    -------
    ndarray of int64, shape (|R_o(s)|, 3)

    Raises
    ------
    ValueError
        Never for valid offsets.

    Thesis: §4.3.1.2, Fig. 4.8b-d
    """
    r = np.array(list(itertools.product(range(s), repeat=3)), dtype=np.int64).reshape(-1, 3)
    moved = r + np.asarray(offset, dtype=np.int64)
    outside = ((moved < 0) | (moved >= s)).any(axis=1)
    return r[outside]


def _weight_matrix(weight: np.ndarray) -> np.ndarray:
    """W as a (C_out, 27·C_in) matrix whose column block k belongs to ``OFFSETS[k]``."""
    return weight.transpose(0, 2, 3, 4, 1).reshape(weight.shape[0], -1).astype(np.float64)


def _cell_inputs(o: GridOctree, sel: np.ndarray, s: int, cells, lmap: np.ndarray,
                 data_ext: np.ndarray) -> tuple[np.ndarray, list[np.ndarray | None]]:
    """For the selected leaves of side s: n_o(s)·x + S_o for all 27 offsets, (L, 27, C_in).

    S_o is the sum of the input over {p + r + o : r in R_o(s)}, the voxels of neighbouring
    leaves that the truncated kernels reach; also returns the gathered leaf indices
    (L, |R_o(s)|) per offset for the backward pass (None for o = 0).
    """
    x = o.data[sel].astype(np.float64)
    inputs = overlap_counts(s)[None, :, None] * x[:, None, :]            # constant part n_o x
    gathered: list[np.ndarray | None] = []
    origin = (cells.n[sel], cells.d[sel], cells.h[sel], cells.w[sel])
    for k, off in enumerate(OFFSETS):
        if not off.any():
            gathered.append(None)
            continue
        rel = truncated_positions(s, off) + off + 1                    # +1: the zero padding
        flat = np.ravel_multi_index((origin[0][:, None], origin[1][:, None] + rel[:, 0],
                                     origin[2][:, None] + rel[:, 1], origin[3][:, None] + rel[:, 2]),
                                    lmap.shape)
        idx = lmap.ravel()[flat]                                         # (L, |R_o|) leaf indices
        inputs[:, k] += data_ext[idx].sum(axis=1, dtype=np.float64)
        gathered.append(idx)
    return inputs, gathered


def conv3x3x3(o: GridOctree, weight: np.ndarray, bias: np.ndarray | None = None) -> GridOctree:
    """Octree convolution, efficient form of Fig. 4.8 (equals :func:`conv3x3x3_literal`).

    .. math:: O^\\text{out}_\\ell = b + \\frac{1}{|\\Omega_\\ell|} \\sum_{v \\in \\Omega_\\ell}
              \\sum_{l,m,n=0}^{2} W_{l,m,n}\\, T_{v + (l-1, m-1, n-1)}, \\quad T = \\mathrm{oc2ten}(O)
              \\text{ zero-padded}

    or, in terms of the input leaves (Fig. 4.8), with :math:`s_\\ell` the side and
    :math:`p_\\ell` the origin of leaf ℓ:

    .. math:: O^\\text{out}_\\ell = b + \\frac{1}{s_\\ell^3} \\sum_{o \\in \\{-1,0,1\\}^3}
              W_o \\Big( n_o(s_\\ell)\\, O^\\text{in}_\\ell + \\sum_{r \\in R_o(s_\\ell)}
              O^\\text{in}[p_\\ell + r + o] \\Big)

    ``n_o O_ℓ``: constant part (one kernel application per offset, Fig. 4.8a);
    the inner sum: truncated kernels on the corners, edges and faces (Fig. 4.8b-d), which
    only read neighbouring leaves.  Leaves are processed in groups of equal side s.

    Parameters
    ----------
    o : GridOctree
        Input O^in with C_in channels.
    weight : ndarray, shape (C_out, C_in, 3, 3, 3)
    bias : ndarray, shape (C_out,), optional

    Returns
    -------
    GridOctree
        Same structure, C_out channels.

    Raises
    ------
    ValueError
        On mismatched channels or shapes.

    Thesis: §4.3.1.2, Eq. (4.9)-(4.10), Fig. 4.7-4.8
    """
    weight, bias = check_conv_args(o, weight, bias)
    lmap, data_ext = _padded_lookup(o)
    cells = leaf_cells(o)
    w_mat = _weight_matrix(weight)
    out = np.zeros((o.n_leaves, weight.shape[0]), dtype=np.float64)
    for s in np.unique(cells.size):
        sel = cells.size == s
        inputs, _ = _cell_inputs(o, sel, int(s), cells, lmap, data_ext)
        out[sel] = inputs.reshape(inputs.shape[0], -1) @ w_mat.T / float(s) ** 3
    return o.with_data((out + bias).astype(_out_dtype(o, weight)))


def _scatter_add(target: np.ndarray, idx: list[np.ndarray], values: list[np.ndarray]) -> None:
    """target[idx[k][l, j]] += values[k][l] for all k, l, j (one bincount per channel)."""
    if not idx:
        return
    flat = np.concatenate([i.ravel() for i in idx])
    rows = np.concatenate([np.repeat(v, i.shape[1], axis=0) for i, v in zip(idx, values)])
    for c in range(target.shape[1]):
        target[:, c] += np.bincount(flat, weights=rows[:, c], minlength=target.shape[0])


def conv3x3x3_backward(o: GridOctree, weight: np.ndarray, grad_out: np.ndarray, need_data: bool = True,
                       need_weight: bool = True) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray]:
    """Gradients of :func:`conv3x3x3` with respect to input data, weight and bias.

    .. math:: \\frac{\\partial L}{\\partial W} = \\mathrm{col}^\\top G, \\qquad
              \\frac{\\partial L}{\\partial b} = \\textstyle\\sum_\\ell G_\\ell, \\qquad
              \\frac{\\partial L}{\\partial O_j} = |\\Omega_j| \\,
              \\mathrm{conv}\\bigl(G / |\\Omega|,\\ \\tilde W\\bigr)_j

    with :math:`\\tilde W_{ci,co,l,m,n} = W_{co,ci,2-l,2-m,2-n}` (the adjoint of averaging a
    correlation over cells is summing the flipped correlation over cells) and
    :math:`\\mathrm{col}` the column matrix of Eq. (4.10) (per leaf the averages of
    ``oc2ten(O)`` over the 27 shifted cells; the fast path's ``oc2col``); in terms of leaves,
    with :math:`g = G` and :math:`S_{o,\\ell} = \\sum_{r \\in R_o(s_\\ell)} O[p_\\ell + r + o]`:

    .. math:: \\frac{\\partial L}{\\partial b} = \\sum_\\ell g_\\ell, \\quad
              \\frac{\\partial L}{\\partial W_o} = \\sum_\\ell \\frac{g_\\ell}{s_\\ell^3}
              \\big(n_o O_\\ell + S_{o,\\ell}\\big)^\\top, \\quad
              \\frac{\\partial L}{\\partial O_m} = \\sum_{\\ell, o} \\frac{W_o^\\top g_\\ell}{s_\\ell^3}
              \\big(n_o [m = \\ell] + \\#\\{r \\in R_o(s_\\ell) : \\text{leaf}(p_\\ell + r + o) = m\\}\\big)

    Parameters
    ----------
    o : GridOctree
        The forward input (C_in channels).
    weight : ndarray, shape (C_out, C_in, 3, 3, 3)
    grad_out : ndarray, shape (n_leaves, C_out)
        g = ∂L/∂O^out.
    need_data, need_weight : bool
        Return the data / weight gradient (else that entry is None), as the fast path's flags;
        the reference computes both either way.

    Returns
    -------
    grad_data : ndarray, shape (n_leaves, C_in), or None
    grad_weight : ndarray, shape (C_out, C_in, 3, 3, 3), or None
    grad_bias : ndarray, shape (C_out,)

    Raises
    ------
    ValueError
        On mismatched shapes.

    Thesis: §4.3.1.2, Eq. (4.10), Fig. 4.8
    """
    weight, _ = check_conv_args(o, weight, None)
    grad_out = np.asarray(grad_out)
    if grad_out.shape != (o.n_leaves, weight.shape[0]):
        raise ValueError(f"grad_out: needs shape ({o.n_leaves}, {weight.shape[0]}), got {grad_out.shape}")
    lmap, data_ext = _padded_lookup(o)
    cells = leaf_cells(o)
    w_mat = _weight_matrix(weight)
    grad_ext = np.zeros((o.n_leaves + 1, o.channels))
    grad_w_mat = np.zeros(w_mat.shape)
    scatter_idx: list[np.ndarray] = []
    scatter_val: list[np.ndarray] = []
    for s in np.unique(cells.size):
        sel = cells.size == s
        inputs, gathered = _cell_inputs(o, sel, int(s), cells, lmap, data_ext)
        g = grad_out[sel].astype(np.float64) / float(s) ** 3
        grad_w_mat += g.T @ inputs.reshape(inputs.shape[0], -1)
        back = (g @ w_mat).reshape(inputs.shape)                       # W_o^T g per offset
        grad_ext[:o.n_leaves][sel] += np.einsum("lkc,k->lc", back, overlap_counts(int(s)))
        for k in range(len(OFFSETS)):
            if gathered[k] is not None:      # W_o^T g goes to every neighbour voxel read
                scatter_idx.append(gathered[k])
                scatter_val.append(back[:, k])
    _scatter_add(grad_ext, scatter_idx, scatter_val)
    grad_w = grad_w_mat.reshape(weight.shape[0], 3, 3, 3, weight.shape[1]).transpose(0, 4, 1, 2, 3)
    dtype = _out_dtype(o, weight)
    return (grad_ext[:o.n_leaves].astype(dtype) if need_data else None,
            grad_w.astype(dtype) if need_weight else None,
            grad_out.sum(axis=0, dtype=np.float64).astype(dtype))


# ----------------------------------------------------------------------------- counting
@dataclass
class MultiplicationCounter:
    """Counts scalar weight-times-feature multiplications, by part of the cell.

    .. math:: \\#(W_o x) = C_\\text{out} C_\\text{in}

    One application of a kernel entry W_o (C_out x C_in) to a feature vector counts
    C_out·C_in multiplications; scalings by voxel counts are not counted (as in the thesis).

    Parameters
    ----------
    parts : dict of str to int
        Counts per part ("naive", "constant", "corners", "edges", "faces").

    Returns
    -------
    MultiplicationCounter

    Raises
    ------
    ValueError
        Never.

    Thesis: §4.3.1.2, Fig. 4.8
    """

    parts: dict[str, int] = field(default_factory=dict)

    def add(self, part: str, count: int) -> None:
        """Record ``count`` multiplications under ``part``."""
        self.parts[part] = self.parts.get(part, 0) + int(count)

    @property
    def total(self) -> int:
        """All multiplications counted so far."""
        return sum(self.parts.values())


_PART_NAMES = {1: "faces", 2: "edges", 3: "corners"}


def _check_neighbourhood(neighbourhood: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, int]:
    nb = np.asarray(neighbourhood, dtype=np.float64)
    if nb.ndim != 4 or len(set(nb.shape[1:])) != 1 or nb.shape[1] < 3:
        raise ValueError(f"neighbourhood: needs shape (C_in, s+2, s+2, s+2), got {nb.shape}")
    if weight.ndim != 5 or weight.shape[1] != nb.shape[0] or weight.shape[2:] != (3, 3, 3):
        raise ValueError(f"weight: needs shape (C_out, {nb.shape[0]}, 3, 3, 3), got {weight.shape}")
    s = nb.shape[1] - 2
    interior = nb[:, 1:s + 1, 1:s + 1, 1:s + 1]
    if not np.all(interior == interior[:, :1, :1, :1]):
        raise ValueError("neighbourhood: the interior s³ block (one octree cell) must be constant")
    return nb, s


def conv3x3x3_cell_literal(neighbourhood: np.ndarray, weight: np.ndarray, bias: np.ndarray | None = None,
                           counter: MultiplicationCounter | None = None) -> np.ndarray:
    """Averaged 3³ response of one cell, the naive way: full kernel at every voxel.

    .. math:: O^\\text{out} = b + \\frac{1}{s^3} \\sum_{v \\in [0,s)^3} \\sum_{o} W_o\\, T_{v+o}
              \\qquad (s^3 \\cdot 27 \\text{ kernel applications})

    Parameters
    ----------
    neighbourhood : ndarray, shape (C_in, s+2, s+2, s+2)
        Dense values around the cell; the interior s³ block is the (constant) cell.
    weight : ndarray, shape (C_out, C_in, 3, 3, 3)
    bias : ndarray, shape (C_out,), optional
    counter : MultiplicationCounter, optional
        Receives the multiplications under "naive".

    Returns
    -------
    ndarray, shape (C_out,)

    Raises
    ------
    ValueError
        On bad shapes or a non-constant interior.

    Thesis: §4.3.1.2 ("8³ · 3³ = 13,824 multiplications")
    """
    weight = np.asarray(weight, dtype=np.float64)
    nb, s = _check_neighbourhood(neighbourhood, weight)
    acc = np.zeros(weight.shape[0])
    for v in itertools.product(range(s), repeat=3):
        for off in OFFSETS:
            acc += _kernel(weight, off) @ nb[(slice(None),) + tuple(np.add(v, off) + 1)]
            if counter is not None:
                counter.add("naive", weight.shape[0] * weight.shape[1])
    return acc / s ** 3 + (0.0 if bias is None else np.asarray(bias, dtype=np.float64))


def conv3x3x3_cell(neighbourhood: np.ndarray, weight: np.ndarray, bias: np.ndarray | None = None,
                   counter: MultiplicationCounter | None = None) -> np.ndarray:
    """Averaged 3³ response of one cell by the Fig. 4.8 decomposition, voxel by voxel.

    .. math:: O^\\text{out} = b + \\frac{1}{s^3} \\Big( \\sum_o n_o(s)\\, W_o x
              + \\sum_{r \\in \\partial\\Omega} \\sum_{o : r + o \\notin \\Omega} W_o\\, T_{r+o} \\Big)

    The constant part needs 27 kernel applications; each corner voxel a truncated kernel of
    19 entries, each edge voxel 15, each face voxel 9.

    Parameters
    ----------
    neighbourhood : ndarray, shape (C_in, s+2, s+2, s+2)
        Dense values around the cell; the interior s³ block is the (constant) cell.
    weight : ndarray, shape (C_out, C_in, 3, 3, 3)
    bias : ndarray, shape (C_out,), optional
    counter : MultiplicationCounter, optional
        Receives the multiplications under "constant", "corners", "edges", "faces".

    Returns
    -------
    ndarray, shape (C_out,)

    Raises
    ------
    ValueError
        On bad shapes or a non-constant interior.

    Thesis: §4.3.1.2, Fig. 4.8 (3,203 multiplications for s = 8)
    """
    weight = np.asarray(weight, dtype=np.float64)
    nb, s = _check_neighbourhood(neighbourhood, weight)
    per_application = weight.shape[0] * weight.shape[1]
    x = nb[:, 1, 1, 1]
    acc = np.zeros(weight.shape[0])
    for off in OFFSETS:                                      # Fig. 4.8a: constant part
        acc += overlap_count(s, off) * (_kernel(weight, off) @ x)
        if counter is not None:
            counter.add("constant", per_application)
    for v in itertools.product(range(s), repeat=3):          # Fig. 4.8b-d: truncated kernels
        on_boundary = sum(c in (0, s - 1) for c in v)
        if on_boundary == 0:
            continue
        part = _PART_NAMES[3 if s == 1 else on_boundary]
        for off in OFFSETS:
            moved = np.add(v, off)
            if ((moved < 0) | (moved >= s)).any():
                acc += _kernel(weight, off) @ nb[(slice(None),) + tuple(moved + 1)]
                if counter is not None:
                    counter.add(part, per_application)
    return acc / s ** 3 + (0.0 if bias is None else np.asarray(bias, dtype=np.float64))


def conv3x3x3_mult_count(cell_size: int = 8) -> dict[str, float]:
    """Count the multiplications of the naive and the Fig. 4.8 convolution of one cell.

    .. math:: \\#_\\text{naive} = 27 s^3, \\qquad \\#_\\text{Fig. 4.8} = 27 + 8 \\cdot 19 + 12 (s-2) \\cdot 15
              + 6 (s-2)^2 \\cdot 9 \\quad (s \\geq 2)

    Both numbers are counted by running :func:`conv3x3x3_cell_literal` and
    :func:`conv3x3x3_cell` (C_in = C_out = 1) with a :class:`MultiplicationCounter`;
    the formula above is what the thesis states, not what is evaluated.

    Parameters
    ----------
    cell_size : int
        Cell side s in {1, 2, 4, 8} (any s >= 1 works).

    Returns
    -------
    dict
        "naive", "efficient" (totals), "ratio" (efficient / naive) and the per-part counts
        "constant", "corners", "edges", "faces".

    Raises
    ------
    ValueError
        If ``cell_size < 1``.

    Thesis: §4.3.1.2, Fig. 4.8 (3,203 vs 13,824, i.e. 23.17 % for s = 8)
    """
    s = int(cell_size)
    if s < 1 or s != cell_size:
        raise ValueError(f"cell_size: must be a positive integer, got {cell_size}")
    rng = np.random.default_rng(0)
    nb = rng.standard_normal((1, s + 2, s + 2, s + 2))
    nb[:, 1:s + 1, 1:s + 1, 1:s + 1] = nb[0, 1, 1, 1]
    weight = rng.standard_normal((1, 1, 3, 3, 3))
    naive, efficient = MultiplicationCounter(), MultiplicationCounter()
    conv3x3x3_cell_literal(nb, weight, counter=naive)
    conv3x3x3_cell(nb, weight, counter=efficient)
    result: dict[str, float] = {part: efficient.parts.get(part, 0)
                                for part in ("constant", "corners", "edges", "faces")}
    result.update(naive=naive.total, efficient=efficient.total,
                  ratio=efficient.total / naive.total)
    return result
