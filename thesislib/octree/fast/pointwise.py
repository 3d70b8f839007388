"""Point-wise operations and channel concatenation (mirrors
:mod:`thesislib.octree.reference.pointwise`).

Thesis: §4.3.1.2; §4.3.2
"""
from __future__ import annotations

from typing import Callable

import torch

from thesislib.octree.fast._extension import _ext
from thesislib.octree.fast.container import (GridOctree, _check_cpu, _check_octree, _dense_input,
                                             _require_same_structure)


def apply_pointwise(o: GridOctree, fn: Callable[[torch.Tensor], torch.Tensor]) -> GridOctree:
    """Apply a pointwise function to the leaf data (activations, §4.3.1.2): same structure.

    .. math:: O^\\text{out}_\\ell = f(O_\\ell)

    Parameters
    ----------
    o : GridOctree
    fn : callable
        Maps a tensor [n_leaves, C] to [n_leaves, C'] row by row.

    Returns
    -------
    GridOctree

    Thesis: §4.3.1.2 ("point-wise operations ... independent of the data structure")
    """
    _check_octree(o)
    return o.with_data(fn(o.data).contiguous())


def concat(o1: GridOctree, o2: GridOctree) -> GridOctree:
    """Concatenate the channels of two octrees with the same structure.

    .. math:: O_\\ell = [O^{(1)}_\\ell ; O^{(2)}_\\ell] \\in \\mathbb{R}^{C_1 + C_2}

    Parameters
    ----------
    o1, o2 : GridOctree
        Same grid and trees; C1 and C2 channels.

    Returns
    -------
    GridOctree
        The shared structure with C1 + C2 channels.

    Raises
    ------
    ValueError
        If grids or trees differ.

    Thesis: §4.3.1.2 (skip connections of U-shaped networks, §4.3.2)
    """
    _check_octree(o1, "o1")
    _check_octree(o2, "o2")
    _require_same_structure(o1, o2, "concat")
    return o1.with_data(torch.cat([o1.data, o2.data], 1))


def concat_backward(o1: GridOctree, o2: GridOctree, grad_out) -> tuple[torch.Tensor, torch.Tensor]:
    """Gradient of :func:`concat`: split the channels again.

    .. math:: \\frac{\\partial L}{\\partial O^{(1)}} = g_{:, :C_1}, \\quad \\frac{\\partial L}{\\partial O^{(2)}} = g_{:, C_1:}

    Parameters
    ----------
    o1, o2 : GridOctree
        The forward inputs.
    grad_out : Tensor, shape (n_leaves, C1 + C2)

    Returns
    -------
    (grad1, grad2) : tuple of Tensor, shapes (n_leaves, C1) and (n_leaves, C2)

    Raises
    ------
    ValueError
        If the structures differ or ``grad_out`` has the wrong shape.

    Thesis: §4.3.1.2
    """
    _check_octree(o1, "o1")
    _check_octree(o2, "o2")
    _require_same_structure(o1, o2, "concat_backward")
    _check_cpu(grad_out, "grad_out")
    g = torch.as_tensor(grad_out)
    if tuple(g.shape) != (o1.n_leaves, o1.channels + o2.channels):
        raise ValueError(f"grad_out: needs shape ({o1.n_leaves}, {o1.channels + o2.channels}), "
                         f"got {tuple(g.shape)}")
    return g[:, :o1.channels].contiguous(), g[:, o1.channels:].contiguous()


def _bn_params(o: GridOctree, params, names) -> list[torch.Tensor]:
    out = []
    for p, name in zip(params, names):
        _check_cpu(p, name)
        if not isinstance(p, torch.Tensor) or tuple(p.shape) != (o.channels,):
            raise ValueError(f"{name}: needs shape ({o.channels},), got {tuple(getattr(p, 'shape', ()))}")
        out.append(p.detach().to(o.data.dtype).contiguous())
    return out


def batch_norm(o: GridOctree, weight: torch.Tensor, bias: torch.Tensor, eps: float = 1e-5
               ) -> tuple[GridOctree, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Batch normalisation of the leaf data in training mode, statistics weighted by cell volume.

    Equals ``nn.BatchNorm3d`` (training) on oc2ten(O): every voxel of a cell holds the cell's value,
    so with :math:`v_\\ell = |\\Omega_\\ell| = s_\\ell^3` and :math:`M = \\sum_\\ell v_\\ell`

    .. math:: \\mu_c = \\frac{1}{M} \\sum_\\ell v_\\ell O_{\\ell c}, \\quad
              \\sigma^2_c = \\frac{1}{M} \\sum_\\ell v_\\ell (O_{\\ell c} - \\mu_c)^2, \\quad
              O^\\text{out}_{\\ell c} = \\gamma_c \\frac{O_{\\ell c} - \\mu_c}{\\sqrt{\\sigma_c^2 + \\epsilon}} + \\beta_c

    One pass per statistic in the extension (sums in float64 over fixed blocks of leaves, so the
    result does not depend on the number of threads) and one for the output.

    Parameters
    ----------
    o : GridOctree
    weight, bias : Tensor, shape (C,)
        γ and β (cast to the data's dtype).
    eps : float

    Returns
    -------
    out : GridOctree
        Same structure.
    mean, var, invstd : Tensor, shape (C,)
        μ, the biased σ² and :math:`1 / \\sqrt{\\sigma^2 + \\epsilon}`.

    Raises
    ------
    ValueError
        If weight or bias do not have C entries.

    Thesis: §4.4.1 (batch normalisation in the OctNet ResNet, Fig. 4.13); §4.3.1.2
    """
    _check_octree(o)
    w, b = _bn_params(o, (weight, bias), ("weight", "bias"))
    y, mean, var, invstd = _ext.batch_norm_forward(o.trees, o.prefix_leafs, list(o.grid), o.data.detach(), w, b,
                                                   float(eps))
    return o.with_data(y), mean, var, invstd


def batch_norm_backward(o: GridOctree, grad_out, mean: torch.Tensor, invstd: torch.Tensor, weight: torch.Tensor,
                        need_data: bool = True) -> tuple[torch.Tensor | None, torch.Tensor, torch.Tensor]:
    """Gradients of :func:`batch_norm` w.r.t. the leaf data, γ and β.

    With :math:`\\hat O = (O - \\mu) r`, :math:`r = 1/\\sqrt{\\sigma^2 + \\epsilon}` and
    :math:`g = \\partial L / \\partial O^\\text{out}` (one row per leaf, unweighted):

    .. math:: \\frac{\\partial L}{\\partial \\beta_c} = \\sum_\\ell g_{\\ell c}, \\quad
              \\frac{\\partial L}{\\partial \\gamma_c} = \\sum_\\ell g_{\\ell c} \\hat O_{\\ell c}, \\quad
              \\frac{\\partial L}{\\partial O_{\\ell c}} = \\gamma_c r_c \\Big(g_{\\ell c} - \\frac{v_\\ell}{M}
              \\Big(\\frac{\\partial L}{\\partial \\beta_c} + \\hat O_{\\ell c} \\frac{\\partial L}{\\partial \\gamma_c}\\Big)\\Big)

    Parameters
    ----------
    o : GridOctree
        Forward input.
    grad_out : Tensor, shape (n_leaves, C)
    mean, invstd : Tensor, shape (C,)
        From :func:`batch_norm`.
    weight : Tensor, shape (C,)
        γ.
    need_data : bool
        Compute the data gradient (else None, one pass fewer).

    Returns
    -------
    grad_data : Tensor (n_leaves, C) or None
    grad_weight, grad_bias : Tensor (C,)

    Thesis: §4.4.1 (Fig. 4.13); §2.3 (backpropagation)
    """
    _check_octree(o)
    m, r, w = _bn_params(o, (mean, invstd, weight), ("mean", "invstd", "weight"))
    g = _dense_input(grad_out, "grad_out")
    return tuple(_ext.batch_norm_backward(o.trees, o.prefix_leafs, list(o.grid), o.data.detach(), g, m, r, w,
                                          bool(need_data)))
