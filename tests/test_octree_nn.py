"""OctNet layers (thesislib.octree.nn): gradcheck of every Function, dense-twin equivalence."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch import nn
from torch.autograd import gradcheck

from octree_strategies import random_grid_octree_np
from thesislib.octree import fast
from thesislib.octree import nn as onn


def octree(seed=0, grid=(2, 2, 2, 2), c=2, p=(0.8, 0.5, 0.5)) -> fast.GridOctree:
    return fast.from_reference(random_grid_octree_np(np.random.default_rng(seed), grid, c, p))


# ------------------------------------------------------------- gradcheck, float64
def test_gradcheck_conv3d_function():
    o = octree(1, (1, 1, 1, 2), 1, (1.0, 0.4, 0.2))     # size-8, -4, -2 and -1 cells
    data = o.data.clone().requires_grad_()
    w = torch.randn(2, 1, 3, 3, 3, dtype=torch.float64, requires_grad=True)
    b = torch.randn(2, dtype=torch.float64, requires_grad=True)
    assert gradcheck(lambda x, ww, bb: onn.OctConv3dFunction.apply(x, ww, bb, o), (data, w, b))


@pytest.mark.parametrize("mode", ["max", "avg"])
def test_gradcheck_grid_pool_function(mode):
    o = octree(2, (2, 2, 2, 2))
    data = o.data.clone().requires_grad_()
    assert gradcheck(lambda x: onn.GridPoolFunction.apply(x, o, mode)[0], (data,))


@pytest.mark.parametrize("guided", [False, True])
def test_gradcheck_grid_unpool_function(guided):
    o = octree(3, (1, 1, 2, 1))
    guide = octree(4, (1, 2, 4, 2), 1) if guided else None
    data = o.data.clone().requires_grad_()
    assert gradcheck(lambda x: onn.GridUnpoolFunction.apply(x, o, guide)[0], (data,))


def test_gradcheck_to_dense_and_ten2oc_functions():
    o = octree(5, (1, 1, 1, 2))
    data = o.data.clone().requires_grad_()
    assert gradcheck(lambda x: onn.ToDenseFunction.apply(x, o), (data,))
    for mode in ("avg", "sum", "max"):
        x = torch.randn(o.dense_shape, dtype=torch.float64, requires_grad=True)
        assert gradcheck(lambda t: onn.Ten2OcFunction.apply(t, o, mode), (x,))


def test_gradcheck_batchnorm_function_data_weight_bias():
    o = octree(9, (2, 1, 1, 2), 3, (0.9, 0.5, 0.5))
    data = (o.data * 2 + 0.5).clone().requires_grad_()
    w = (torch.rand(3, dtype=torch.float64) + 0.5).requires_grad_()
    b = torch.randn(3, dtype=torch.float64, requires_grad=True)
    assert gradcheck(lambda x, ww, bb: onn.OctBatchNormFunction.apply(x, ww, bb, o, 1e-5)[0], (data, w, b))


def test_gradcheck_batchnorm_and_concat_modules():
    o = octree(6, (2, 1, 1, 1))
    bn = onn.OctBatchNorm(2).double()
    data = o.data.clone().requires_grad_()
    assert gradcheck(lambda x: bn(o.with_data(x)).data, (data,))
    cat = onn.OctConcat()
    assert gradcheck(lambda x, y: cat(o.with_data(x), o.with_data(y)).data, (data, data.detach().clone().requires_grad_()))


# ------------------------------------------------------------- dense twins
def _full(n=2, grid=(2, 2, 2), c=1, seed=0) -> tuple[fast.GridOctree, torch.Tensor]:
    """A fully split octree (every voxel a leaf) and its dense tensor."""
    x = torch.randn((n, c) + tuple(8 * g for g in grid), generator=torch.Generator().manual_seed(seed),
                    dtype=torch.float64)
    o = fast.from_dense(x)
    assert o.n_leaves == x[:, 0].numel()
    return o, x


class TinyDense(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv3d(1, 4, 3, padding=1)
        self.bn1 = nn.BatchNorm3d(4)
        self.conv2 = nn.Conv3d(4, 3, 3, padding=1)
        self.pool = nn.MaxPool3d(2)
        self.conv3 = nn.Conv3d(7, 2, 3, padding=1)

    def forward(self, x):
        a = torch.relu(self.bn1(self.conv1(x)))
        b = self.conv2(a)
        y = torch.cat([a, b], 1)
        y = self.pool(y)
        return self.conv3(y)


class TinyOct(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1 = onn.OctConv3d(1, 4)
        self.bn1 = onn.OctBatchNorm(4)
        self.relu = onn.OctReLU()
        self.conv2 = onn.OctConv3d(4, 3)
        self.cat = onn.OctConcat()
        self.pool = onn.OctGridPool("max")
        self.conv3 = onn.OctConv3d(7, 2)
        self.to_dense = onn.OctToDense()

    def forward(self, o):
        a = self.relu(self.bn1(self.conv1(o)))
        b = self.conv2(a)
        return self.to_dense(self.conv3(self.pool(self.cat(a, b))))


def test_octnet_equals_dense_twin_on_fully_split_input():
    torch.manual_seed(0)
    dense, octnet = TinyDense().double(), TinyOct().double()
    octnet.load_state_dict(dense.state_dict())          # state_dicts interchange
    o, x = _full()
    x.requires_grad_()
    data = o.data.clone().requires_grad_()
    y_dense = dense(x)
    y_oct = octnet(o.with_data(data))
    torch.testing.assert_close(y_oct, y_dense, rtol=1e-5, atol=1e-8)
    g = torch.randn_like(y_dense)
    (y_dense * g).sum().backward()
    (y_oct * g).sum().backward()
    torch.testing.assert_close(data.grad, fast.ten2oc(x.grad, o, "sum").data, rtol=1e-5, atol=1e-8)
    for (name, p), q in zip(dense.named_parameters(), octnet.parameters()):
        torch.testing.assert_close(q.grad, p.grad, rtol=1e-5, atol=1e-8, msg=name)
    for name, buf in dense.named_buffers():
        torch.testing.assert_close(octnet.get_buffer(name), buf, msg=name)


def test_batchnorm_weights_leaves_by_cell_volume_like_dense_batchnorm3d():
    o = octree(7, (2, 2, 1, 3), 3)
    bn, dense = onn.OctBatchNorm(3).double(), nn.BatchNorm3d(3).double()
    with torch.no_grad():
        bn.weight.uniform_(0.5, 2)
        bn.bias.normal_()
    dense.load_state_dict(bn.state_dict())
    out = bn(o)
    torch.testing.assert_close(fast.to_dense(out), dense(fast.to_dense(o)))
    torch.testing.assert_close(bn.running_var, dense.running_var)
    bn.eval(), dense.eval()
    torch.testing.assert_close(fast.to_dense(bn(o)), dense(fast.to_dense(o)))


def test_dense_to_oct_and_unpool_modules_match_fast_path():
    o = octree(8, (1, 2, 2, 2), 2)
    x = torch.randn(o.dense_shape, dtype=torch.float64)
    assert torch.equal(onn.DenseToOct("max")(x, o).data, fast.ten2oc(x, o, "max").data)
    up = onn.OctGridUnpool()(o)
    assert torch.equal(fast.to_dense(up), fast.to_dense(fast.grid_unpool(o)))


def test_layers_reject_bad_inputs():
    o = octree(9, (1, 2, 2, 2), 2)
    with pytest.raises(ValueError, match="channels"):
        onn.OctConv3d(3, 4).double()(o)
    with pytest.raises(TypeError, match="GridOctree"):
        onn.OctConv3d(2, 4)(torch.zeros(1, 2, 8, 8, 8))
    with pytest.raises(ValueError, match="mode"):
        onn.OctGridPool("median")
    with pytest.raises(ValueError, match="different trees|grids differ"):
        onn.OctConcat()(o, octree(10, (1, 2, 2, 2), 2))


# ------------------------------------------------------------- global pooling over leaves
@pytest.mark.parametrize("mode", ["max", "avg"])
def test_gradcheck_global_pool_function(mode):
    o = octree(11, (2, 1, 1, 1), 2, (1.0, 0.3, 0.1))
    data = o.data.clone().requires_grad_()
    assert gradcheck(lambda x: onn.GlobalPoolFunction.apply(x, o, mode), (data,))


def test_global_pool_equals_dense_amax_and_mean_without_to_dense():
    o = octree(12, (3, 2, 1, 2), 2, (0.8, 0.3, 0.2))
    dense = fast.to_dense(o)
    torch.testing.assert_close(onn.OctGlobalPool("max")(o), torch.amax(dense, dim=(2, 3, 4)))
    torch.testing.assert_close(onn.OctGlobalPool("avg")(o), dense.mean(dim=(2, 3, 4)))
    # the plain mean over leaves is not the dense mean (small cells near the surface are many)
    assert not torch.allclose(o.data[: o.n_leaves // 3].mean(0), dense[0].mean(dim=(1, 2, 3)))
    # gradients: max routes to the arg-max voxel's leaf; avg spreads |Omega|/V
    data = o.data.clone().requires_grad_()
    onn.OctGlobalPool("avg")(o.with_data(data)).sum().backward()
    vol = fast.leaf_sizes(o).double() ** 3
    torch.testing.assert_close(data.grad, (vol / (8 * 2 * 8 * 1 * 8 * 2))[:, None].expand_as(data))
    with pytest.raises(ValueError, match="mode"):
        onn.OctGlobalPool("sum")


# ------------------------------------------------------------- needs_input_grad
def test_functions_skip_gradients_not_needed(monkeypatch):
    o = octree(13, (1, 1, 1, 2), 2)
    w = torch.randn(3, 2, 3, 3, 3, dtype=torch.float64, requires_grad=True)
    b = torch.randn(3, dtype=torch.float64, requires_grad=True)
    calls = {"full": 0}
    full = fast.conv3x3x3_backward

    def counting(*args, **kw):  # counts the calls that compute the input gradient
        calls["full"] += bool(kw.get("need_data", True))
        return full(*args, **kw)

    monkeypatch.setattr(fast, "conv3x3x3_backward", counting)
    # data without grad (the first layer): no input gradient is computed, weight/bias grads still exact
    onn.OctConv3dFunction.apply(o.data, w, b, o).pow(2).sum().backward()
    assert calls["full"] == 0
    gw, gb = w.grad.clone(), b.grad.clone()
    w.grad = b.grad = None
    data = o.data.clone().requires_grad_()
    onn.OctConv3dFunction.apply(data, w, b, o).pow(2).sum().backward()
    assert calls["full"] == 1
    torch.testing.assert_close(gw, w.grad)
    torch.testing.assert_close(gb, b.grad)
    # frozen weights: the Function returns None for them
    out = onn.OctConv3dFunction.apply(data, w.detach(), None, o)
    ctx_grads = out.grad_fn.apply(torch.ones_like(out))
    assert ctx_grads[1] is None and ctx_grads[2] is None and ctx_grads[0] is not None
    # every Function's backward returns None, and computes nothing, for inputs that need no gradient
    def boom(*args, **kw):
        raise AssertionError("a gradient was computed that nobody needs")

    for name in ("conv3x3x3_backward", "oc2col", "grid_pool_backward", "grid_unpool_backward",
                 "to_dense_backward", "ten2oc_backward"):
        monkeypatch.setattr(fast, name, boom)
    g = torch.ones(o.n_leaves, 3, dtype=torch.float64)
    ctx = SimpleNamespace(needs_input_grad=(False, False, False, False), has_bias=True, structure=o,
                          saved_tensors=(o.data, w), mode="max", guide=None)
    assert onn.OctConv3dFunction.backward(ctx, g) == (None, None, None, None)
    for fn, args in ((onn.GridPoolFunction, (g, None, None)), (onn.GridUnpoolFunction, (g, None, None)),
                     (onn.ToDenseFunction, (g,)), (onn.Ten2OcFunction, (g,)), (onn.GlobalPoolFunction, (g,))):
        assert all(r is None for r in fn.backward(ctx, *args)), fn.__name__
