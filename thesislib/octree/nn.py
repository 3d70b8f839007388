"""OctNet layers: autograd Functions and ``nn.Module``s on grid-octrees (Thesis §4.3.1.2).

A dense 3D CNN becomes an OctNet by substitution: ``nn.Conv3d(k=3, padding=1)`` →
:class:`OctConv3d`, ``nn.MaxPool3d(2)`` → :class:`OctGridPool`, ``nn.Upsample(2)`` →
:class:`OctGridUnpool`, ``nn.BatchNorm3d`` → :class:`OctBatchNorm`, ``nn.ReLU`` →
:class:`OctReLU`, plus :class:`OctConcat`, :class:`OctToDense`, :class:`DenseToOct` and :class:`OctGlobalPool`
(``torch.amax``/``mean`` over the spatial axes).
Parameters and buffers have the names and shapes of their dense counterparts, so
``state_dict``s load across the two. Modules take and return
:class:`thesislib.octree.fast.GridOctree`; the leaf ``data`` carries the autograd graph.

Thesis: §4.3.1.2 (Eq. 4.6-4.14), §4.4.1 (Fig. 4.13)
"""
from __future__ import annotations

import math

import torch
from torch import nn
from torch.autograd import Function

from thesislib.octree import fast
from thesislib.octree.fast import GridOctree


def _structure(o: GridOctree, data: torch.Tensor) -> GridOctree:
    """``o``'s trees with ``data`` (no grad) for calling the fast path inside a Function."""
    return GridOctree(o.trees, data.detach().contiguous(), o.prefix_leafs, o.grid)


def _skeleton(o: GridOctree | None) -> GridOctree | None:
    """``o``'s structure without its features (data of shape (n_leaves, 0)), to keep on ``ctx``.

    A Function that stored the input octree itself on ``ctx`` would keep its leaf data alive for as
    long as the graph lives (``ctx`` attributes, unlike saved tensors, are not freed when backward
    has run the node), so every layer's input would stay allocated through the whole backward pass.
    """
    return None if o is None else _structure(o, o.data.new_empty(o.n_leaves, 0))


def _check_octree(o, name: str = "input") -> GridOctree:
    if not isinstance(o, GridOctree):
        raise TypeError(f"{name}: needs a thesislib.octree.fast.GridOctree, got {type(o).__name__}")
    return o


# ----------------------------------------------------------------------------- Functions
class OctConv3dFunction(Function):
    """Autograd Function of :func:`thesislib.octree.fast.conv3x3x3` (Eq. 4.10).

    ``apply(data, weight, bias, structure) -> out_data``; gradients for data, weight and bias.

    .. math:: O^\\text{out}_\\ell = b + \\frac{1}{|\\Omega_\\ell|} \\sum_{v \\in \\Omega_\\ell}
              (W \\star \\mathrm{oc2ten}(O))_v

    Thesis: §4.3.1.2, Eq. (4.9)-(4.10), Fig. 4.7-4.8
    """

    @staticmethod
    def forward(ctx, data, weight, bias, structure):
        o = _structure(structure, data)
        ctx.save_for_backward(data, weight)
        ctx.structure = _skeleton(structure)
        ctx.has_bias = bias is not None
        return fast.conv3x3x3(o, weight, bias).data

    @staticmethod
    def backward(ctx, grad_out):
        need_d, need_w, need_b = ctx.needs_input_grad[:3]
        data, weight = ctx.saved_tensors
        g = grad_out.contiguous()
        o = _structure(ctx.structure, data)
        gb = g.sum(0) if (need_b and ctx.has_bias) else None
        if not (need_d or need_w):
            return None, None, gb, None
        gd, gw, _ = fast.conv3x3x3_backward(o, weight, g, need_data=need_d, need_weight=need_w)
        return gd, gw, gb, None


class GridPoolFunction(Function):
    """Autograd Function of :func:`thesislib.octree.fast.grid_pool` (Eq. 4.11-4.12).

    ``apply(data, structure, mode) -> (out_data, out_trees, out_prefix_leafs)``; the trees
    and prefix_leafs outputs are non-differentiable.

    Thesis: §4.3.1.2, Eq. (4.11)-(4.12), Fig. 4.9
    """

    @staticmethod
    def forward(ctx, data, structure, mode):
        out = fast.grid_pool(_structure(structure, data), mode)
        ctx.save_for_backward(data)
        ctx.structure, ctx.mode, ctx.out = _skeleton(structure), mode, _skeleton(out)  # out: its structure for backward
        ctx.mark_non_differentiable(out.trees, out.prefix_leafs)
        return out.data, out.trees, out.prefix_leafs

    @staticmethod
    def backward(ctx, grad_out, _t, _p):
        if not ctx.needs_input_grad[0]:
            return None, None, None
        (data,) = ctx.saved_tensors
        return fast.grid_pool_backward(_structure(ctx.structure, data), grad_out.contiguous(), ctx.mode,
                                       out=ctx.out), None, None


class GridUnpoolFunction(Function):
    """Autograd Function of :func:`thesislib.octree.fast.grid_unpool` (Eq. 4.13-4.14).

    ``apply(data, structure, guide) -> (out_data, out_trees, out_prefix_leafs)``; the trees
    and prefix_leafs outputs are non-differentiable.  With a ``guide`` the output takes the
    guide's structure (guided unpooling).

    Thesis: §4.3.1.2, Eq. (4.13)-(4.14), Fig. 4.10
    """

    @staticmethod
    def forward(ctx, data, structure, guide):
        out = fast.grid_unpool(_structure(structure, data), guide)
        ctx.structure, ctx.guide = _skeleton(structure), _skeleton(guide)
        ctx.mark_non_differentiable(out.trees, out.prefix_leafs)
        return out.data, out.trees, out.prefix_leafs

    @staticmethod
    def backward(ctx, grad_out, _t, _p):
        if not ctx.needs_input_grad[0]:
            return None, None, None
        dummy = torch.zeros(ctx.structure.n_leaves, grad_out.shape[1], dtype=grad_out.dtype)
        g = fast.grid_unpool_backward(_structure(ctx.structure, dummy), grad_out.contiguous(), ctx.guide)
        return g, None, None


class ToDenseFunction(Function):
    """Autograd Function of oc2ten (Eq. 4.6): ``apply(data, structure) -> dense``.

    .. math:: T_{i,j,k} = O[i, j, k]

    Thesis: §4.3.1.2, Eq. (4.6)
    """

    @staticmethod
    def forward(ctx, data, structure):
        ctx.structure = _skeleton(structure)
        return fast.to_dense(_structure(structure, data))

    @staticmethod
    def backward(ctx, grad):
        if not ctx.needs_input_grad[0]:
            return None, None
        dummy = torch.zeros(ctx.structure.n_leaves, 1, dtype=grad.dtype)
        return fast.to_dense_backward(_structure(ctx.structure, dummy), grad.contiguous()), None


class Ten2OcFunction(Function):
    """Autograd Function of ten2oc (Eq. 4.7): ``apply(x, structure, mode) -> data``.

    .. math:: O[i, j, k] = \\mathrm{pool\\_voxels}_{(i', j', k') \\in \\Omega[i, j, k]}
              (T_{i', j', k'})

    Thesis: §4.3.1.2, Eq. (4.7)
    """

    @staticmethod
    def forward(ctx, x, structure, mode):
        ctx.save_for_backward(x)
        ctx.structure, ctx.mode = _skeleton(structure), mode
        return fast.ten2oc(x.contiguous(), structure, mode).data

    @staticmethod
    def backward(ctx, grad):
        if not ctx.needs_input_grad[0]:
            return None, None, None
        (x,) = ctx.saved_tensors
        return fast.ten2oc_backward(x.contiguous(), ctx.structure, grad.contiguous(), ctx.mode), None, None


class OctBatchNormFunction(Function):
    """Autograd Function of :func:`thesislib.octree.fast.batch_norm` (training mode).

    ``apply(data, weight, bias, structure, eps) -> (out_data, mean, var)``; mean and the biased
    var are non-differentiable outputs for the running statistics.

    .. math:: O^\\text{out}_{\\ell c} = \\gamma_c \\frac{O_{\\ell c} - \\mu_c}{\\sqrt{\\sigma_c^2 + \\epsilon}} + \\beta_c,
              \\quad \\mu, \\sigma^2 \\text{ weighted by } |\\Omega_\\ell|

    Thesis: §4.4.1 (batch normalisation in the OctNet ResNet, Fig. 4.13)
    """

    @staticmethod
    def forward(ctx, data, weight, bias, structure, eps):
        o = _structure(structure, data)
        out, mean, var, invstd = fast.batch_norm(o, weight, bias, eps)
        ctx.save_for_backward(data, mean, invstd, weight)
        ctx.structure = _skeleton(structure)
        ctx.mark_non_differentiable(mean, var)
        return out.data, mean, var

    @staticmethod
    def backward(ctx, grad_out, _gm, _gv):
        need_d, need_w, need_b = ctx.needs_input_grad[:3]
        if not (need_d or need_w or need_b):
            return None, None, None, None, None
        data, mean, invstd, weight = ctx.saved_tensors
        gd, gw, gb = fast.batch_norm_backward(_structure(ctx.structure, data), grad_out.contiguous(), mean, invstd,
                                              weight, need_data=need_d)
        return gd, (gw if need_w else None), (gb if need_b else None), None, None


def _sample_bounds(o: GridOctree) -> list[int]:
    """Leaf index ranges of the N samples: sample n owns leaves [b[n], b[n+1])."""
    n, d, h, w = o.grid
    per = d * h * w
    starts = o.prefix_leafs[::per].tolist() if per > 0 else [0] * n
    return [int(s) for s in starts[:n]] + [o.n_leaves]


class GlobalPoolFunction(Function):
    """Global pooling over all leaves of every sample: ``apply(data, structure, mode) -> (N, C)``.

    ``max``: :math:`y_{nc} = \\max_{\\ell \\in n} O_{\\ell c}` (= the max over the sample's
    voxels, as every voxel of a cell holds the cell's value); ``avg``: the leaf-volume-weighted
    mean, which equals the mean over the sample's :math:`8D \\cdot 8H \\cdot 8W` voxels:

    .. math:: y_{nc} = \\frac{1}{512\\,DHW} \\sum_{\\ell \\in n} |\\Omega_\\ell|\\, O_{\\ell c}

    The gradient of ``max`` goes to the arg-max leaf of each (n, c) (the first on ties).

    Thesis: §4.3.1.2 (pooling on the grid-octree, Eq. 4.11-4.12, extended to the whole grid);
    §4.4.1, Fig. 4.13
    """

    @staticmethod
    def forward(ctx, data, structure, mode):
        bounds = _sample_bounds(structure)
        n, c = len(bounds) - 1, data.shape[1]
        ctx.mode, ctx.n_leaves, ctx.bounds = mode, data.shape[0], bounds
        if mode == "max":
            out = torch.empty(n, c, dtype=data.dtype)
            idx = torch.empty(n, c, dtype=torch.long)
            for i in range(n):
                v, j = data[bounds[i]:bounds[i + 1]].max(0)
                out[i], idx[i] = v, j + bounds[i]
            ctx.save_for_backward(idx)
            return out
        counts = torch.tensor([bounds[i + 1] - bounds[i] for i in range(n)])
        sample = torch.repeat_interleave(torch.arange(n), counts)
        _, d, h, w = structure.grid
        weight = fast.leaf_sizes(structure).to(data.dtype).pow(3) / (512.0 * d * h * w)
        out = torch.zeros(n, c, dtype=data.dtype).index_add_(0, sample, weight[:, None] * data)
        ctx.save_for_backward(sample, weight)
        return out

    @staticmethod
    def backward(ctx, grad):
        if not ctx.needs_input_grad[0]:
            return None, None, None
        grad = grad.contiguous()
        if ctx.mode == "max":
            (idx,) = ctx.saved_tensors
            g = torch.zeros(ctx.n_leaves, grad.shape[1], dtype=grad.dtype).scatter_(0, idx, grad)
            return g, None, None
        sample, weight = ctx.saved_tensors
        return weight[:, None] * grad[sample], None, None


# ----------------------------------------------------------------------------- Modules
class OctConv3d(nn.Module):
    """Octree 3³ convolution, drop-in for ``nn.Conv3d(C_in, C_out, 3, padding=1)``.

    .. math:: O^\\text{out}_\\ell = b + \\frac{1}{|\\Omega_\\ell|} \\sum_{v \\in \\Omega_\\ell}
              (W \\star \\mathrm{oc2ten}(O))_v

    Parameters
    ----------
    in_channels, out_channels : int
    bias : bool

    Thesis: §4.3.1.2, Eq. (4.10)
    """

    def __init__(self, in_channels: int, out_channels: int, bias: bool = True):
        super().__init__()
        if in_channels < 1 or out_channels < 1:
            raise ValueError(f"in_channels/out_channels: must be >= 1, got {in_channels}, {out_channels}")
        self.in_channels, self.out_channels = in_channels, out_channels
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels, 3, 3, 3))
        self.bias = nn.Parameter(torch.empty(out_channels)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """nn.Conv3d's default initialisation (Kaiming-uniform, a = √5)."""
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        if self.bias is not None:
            bound = 1.0 / math.sqrt(self.in_channels * 27)
            nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, o: GridOctree) -> GridOctree:
        _check_octree(o)
        if o.channels != self.in_channels:
            raise ValueError(f"OctConv3d: input has {o.channels} channels, layer expects {self.in_channels}")
        data = OctConv3dFunction.apply(o.data, self.weight.to(o.data.dtype),
                                       None if self.bias is None else self.bias.to(o.data.dtype), o)
        return GridOctree(o.trees, data, o.prefix_leafs, o.grid)

    def extra_repr(self) -> str:
        return f"{self.in_channels}, {self.out_channels}, kernel_size=3, bias={self.bias is not None}"


class OctGridPool(nn.Module):
    """Grid pooling 2³ (Eq. 4.11-4.12), drop-in for ``nn.MaxPool3d(2)`` / ``nn.AvgPool3d(2)``.

    Parameters
    ----------
    mode : {"max", "avg"}

    Thesis: §4.3.1.2, Eq. (4.12)
    """

    def __init__(self, mode: str = "max"):
        super().__init__()
        fast._mode(mode, fast.POOL_MODES)
        self.mode = mode

    def forward(self, o: GridOctree) -> GridOctree:
        _check_octree(o)
        data, trees, prefix = GridPoolFunction.apply(o.data, o, self.mode)
        n, d, h, w = o.grid
        return GridOctree(trees, data, prefix, (n, d // 2, h // 2, w // 2))


class OctGridUnpool(nn.Module):
    """Grid unpooling 2³ (Eq. 4.13-4.14), drop-in for ``nn.Upsample(scale_factor=2)``.

    ``forward(o, guide=None)``: with ``guide`` the output takes the guide's structure
    (guided unpooling, Fig. 4.10d).

    Thesis: §4.3.1.2, Eq. (4.14)
    """

    def forward(self, o: GridOctree, guide: GridOctree | None = None) -> GridOctree:
        _check_octree(o)
        data, trees, prefix = GridUnpoolFunction.apply(o.data, o, guide)
        n, d, h, w = o.grid
        return GridOctree(trees, data, prefix, (n, 2 * d, 2 * h, 2 * w))


class OctPointwise(nn.Module):
    """Apply a dense pointwise module (e.g. ``nn.ReLU()``, ``nn.Dropout``) to the leaf data.

    .. math:: O^\\text{out}_\\ell = f(O_\\ell)

    Thesis: §4.3.1.2 (point-wise operations are independent of the data structure)
    """

    def __init__(self, module: nn.Module):
        super().__init__()
        self.module = module

    def forward(self, o: GridOctree) -> GridOctree:
        _check_octree(o)
        return GridOctree(o.trees, self.module(o.data).contiguous(), o.prefix_leafs, o.grid)


class OctReLU(OctPointwise):
    """ReLU on the leaf data, :math:`\\max(O_\\ell, 0)`.

    Parameters
    ----------
    inplace : bool
        Accepted for compatibility with ``nn.ReLU``; ignored (the ReLU is never in place).

    Thesis: §4.3.1.2 (point-wise operations are independent of the data structure); §2.3.2
    (rectified linear unit)
    """

    def __init__(self, inplace: bool = False):
        super().__init__(nn.ReLU())


class OctBatchNorm(nn.Module):
    """Batch normalisation over leaves weighted by cell volume = ``nn.BatchNorm3d`` on oc2ten(O).

    .. math:: \\mu_c = \\frac{\\sum_\\ell |\\Omega_\\ell| O_{\\ell c}}{\\sum_\\ell |\\Omega_\\ell|}, \\quad
              \\sigma^2_c = \\frac{\\sum_\\ell |\\Omega_\\ell| (O_{\\ell c} - \\mu_c)^2}{\\sum_\\ell |\\Omega_\\ell|},
              \\quad O^\\text{out}_{\\ell c} = \\gamma_c \\frac{O_{\\ell c} - \\mu_c}{\\sqrt{\\sigma_c^2 + \\epsilon}} + \\beta_c

    Running statistics use the unbiased variance with the voxel count
    :math:`M = \\sum_\\ell |\\Omega_\\ell|`, exactly as BatchNorm3d; parameter and buffer names
    (weight, bias, running_mean, running_var, num_batches_tracked) match it.

    Parameters
    ----------
    num_features : int
        C.
    eps, momentum : float
        As ``nn.BatchNorm3d``.

    Thesis: §4.4.1 (batch normalisation in the OctNet ResNet, Fig. 4.13)
    """

    def __init__(self, num_features: int, eps: float = 1e-5, momentum: float = 0.1):
        super().__init__()
        self.num_features, self.eps, self.momentum = num_features, eps, momentum
        self.weight = nn.Parameter(torch.ones(num_features))
        self.bias = nn.Parameter(torch.zeros(num_features))
        self.register_buffer("running_mean", torch.zeros(num_features))
        self.register_buffer("running_var", torch.ones(num_features))
        self.register_buffer("num_batches_tracked", torch.tensor(0, dtype=torch.long))

    def forward(self, o: GridOctree) -> GridOctree:
        _check_octree(o)
        if o.channels != self.num_features:
            raise ValueError(f"OctBatchNorm: input has {o.channels} channels, expects {self.num_features}")
        x = o.data
        if self.training:
            y, mean, var = OctBatchNormFunction.apply(x, self.weight.to(x.dtype), self.bias.to(x.dtype), o, self.eps)
            with torch.no_grad():
                m = o.n_blocks * 512  # sum of the leaf volumes: every voxel of the grid
                self.num_batches_tracked += 1
                self.running_mean.mul_(1 - self.momentum).add_(self.momentum * mean.to(self.running_mean.dtype))
                unbiased = var * (m / (m - 1)) if m > 1 else var
                self.running_var.mul_(1 - self.momentum).add_(self.momentum * unbiased.to(self.running_var.dtype))
            return GridOctree(o.trees, y, o.prefix_leafs, o.grid)
        mean, var = self.running_mean.to(x.dtype), self.running_var.to(x.dtype)
        y = (x - mean) / torch.sqrt(var + self.eps) * self.weight.to(x.dtype) + self.bias.to(x.dtype)
        return GridOctree(o.trees, y.contiguous(), o.prefix_leafs, o.grid)


class OctConcat(nn.Module):
    """Channel concatenation of octrees with identical structure (skip connections).

    ``forward(a, b)`` returns the shared structure with the channels of ``a`` then ``b``;
    raises ``ValueError`` if grids or trees differ.

    .. math:: O^\\text{out}_\\ell = (O^a_\\ell, O^b_\\ell)

    Thesis: §4.3.1.2 (skip-connections in U-shaped networks); §4.4.3, Fig. 4.24
    """

    def forward(self, a: GridOctree, b: GridOctree) -> GridOctree:
        fast._require_same_structure(_check_octree(a, "a"), _check_octree(b, "b"), "OctConcat")
        return GridOctree(a.trees, torch.cat([a.data, b.data], 1), a.prefix_leafs, a.grid)


class OctToDense(nn.Module):
    """oc2ten (Eq. 4.6) as a layer: GridOctree → dense (N, C, 8D, 8H, 8W).

    .. math:: T_{i,j,k} = O[i, j, k]

    Thesis: §4.3.1.2, Eq. (4.6)
    """

    def forward(self, o: GridOctree) -> torch.Tensor:
        _check_octree(o)
        return ToDenseFunction.apply(o.data, o)


class DenseToOct(nn.Module):
    """ten2oc (Eq. 4.7) as a layer: ``forward(x, structure)`` pools x over structure's leaves.

    .. math:: O[i, j, k] = \\mathrm{pool\\_voxels}_{(i', j', k') \\in \\Omega[i, j, k]}
              (T_{i', j', k'})

    Parameters
    ----------
    mode : {"avg", "max", "sum"}
        The pooling function ``pool_voxels``.

    Thesis: §4.3.1.2, Eq. (4.7)
    """

    def __init__(self, mode: str = "avg"):
        super().__init__()
        fast._mode(mode)
        self.mode = mode

    def forward(self, x: torch.Tensor, structure: GridOctree) -> GridOctree:
        _check_octree(structure, "structure")
        data = Ten2OcFunction.apply(x, structure, self.mode)
        return GridOctree(structure.trees, data, structure.prefix_leafs, structure.grid)


class OctGlobalPool(nn.Module):
    """Global pooling of a GridOctree to one feature vector per sample, without ``to_dense``.

    ``max`` equals ``torch.amax(oc2ten(O), dim=(2, 3, 4))`` and ``avg`` equals
    ``oc2ten(O).mean(dim=(2, 3, 4))`` (leaf-volume-weighted mean), on the leaves alone:

    .. math:: y^\\text{max}_{nc} = \\max_{\\ell \\in n} O_{\\ell c}, \\qquad
              y^\\text{avg}_{nc} = \\frac{\\sum_{\\ell \\in n} |\\Omega_\\ell| O_{\\ell c}}{\\sum_{\\ell \\in n} |\\Omega_\\ell|}

    OctNet itself has no global pooling: its classifiers convert the last 8³ grid to a dense
    tensor (``OctreeToCDHW``) and flatten it into fully connected layers. The ResNet of
    :mod:`thesislib.octree.models` reaches the same fixed 8³ grid and pools it globally with
    ``max`` (a choice of this companion, see there).

    Parameters
    ----------
    mode : {"max", "avg"}

    Thesis: §4.3.1.2 (Eq. 4.11-4.12, pooling over cells); §4.4.1, Fig. 4.13
    """

    def __init__(self, mode: str = "max"):
        super().__init__()
        fast._mode(mode, fast.POOL_MODES)
        self.mode = mode

    def forward(self, o: GridOctree) -> torch.Tensor:
        _check_octree(o)
        return GlobalPoolFunction.apply(o.data, o, self.mode)

    def extra_repr(self) -> str:
        return f"mode={self.mode!r}"
