"""Memory behaviour of an OctNetFusion training step: what the autograd graph keeps alive.

The numbers of a step (outputs, structures, gradients) are checked by tests/test_fusion_octnetfusion.py
(gradcheck, reference path) and tests/test_octree_nn.py (dense twins); here: that the graph of a step does
not pin the leaf features of the layer inputs after backward (``ctx`` attributes are not freed by backward,
saved tensors are), that the decoder saves its skips once (no concatenated copy), and that the lean graph
computes what the retaining, concatenating one did (bit for bit, or to float64 round-off for the split sum).
"""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from octree_strategies import random_grid_octree_np
from thesislib.fusion import octnetfusion as onf
from thesislib.octree import fast
from thesislib.octree import nn as onn


def sphere_tsdf(r: int, radius: float = 0.3) -> torch.Tensor:
    """Sphere TSDF / (4-voxel truncation) on the [0,1]^3 grid of r^3 voxels, (1, 1, r, r, r)."""
    g = (torch.arange(r, dtype=torch.float64) + 0.5) / r
    z, y, x = torch.meshgrid(g, g, g, indexing="ij")
    d = torch.sqrt((x - 0.5) ** 2 + (y - 0.45) ** 2 + (z - 0.55) ** 2) - radius
    return (d / (4.0 / r)).clamp(-1, 1)[None, None].float()


def graph_nodes(t: torch.Tensor):
    seen, stack = set(), [t.grad_fn]
    while stack:
        n = stack.pop()
        if n is None or n in seen:
            continue
        seen.add(n)
        yield n
        stack.extend(f for f, _ in n.next_functions)


def step(seed: int = 0, res=(16, 32, 64), dtype=torch.float32, backward: bool = True):
    torch.manual_seed(seed)
    net = onf.OctNetFusion(res, width=4, depth=2).to(dtype)
    ts = [sphere_tsdf(r).to(dtype) for r in res]
    xs = [t + 0.2 * torch.randn_like(t) for t in ts]
    out = net(xs, None, teacher_forcing=False)
    loss = net.loss(out, ts)
    if backward:
        loss.backward()
    return net, out, loss


def concatenating(layer, a, b):
    """The decoder stage as written in Fig. 4.28: concatenate, then convolve (the reference)."""
    return layer(onf._cat(a, b))


def saved_bytes(t: torch.Tensor) -> int:
    """Bytes of the distinct storages the graph of ``t`` has saved for backward."""
    seen = {}
    for node in graph_nodes(t):
        vals = list(node.saved_tensors) if hasattr(node, "saved_tensors") else []
        vals += [getattr(node, k) for k in dir(node) if k.startswith("_saved_")]
        for v in vals:
            if isinstance(v, torch.Tensor) and v.numel():
                st = v.untyped_storage()
                seen[st.data_ptr()] = st.nbytes()
    return sum(seen.values())


def test_graph_after_backward_holds_no_leaf_features():
    """Every octree a Function keeps on ctx (structure, guide) is a skeleton with 0 feature channels,
    and backward has released the saved tensors, while the outputs (and so the graph) are alive."""
    net, out, _ = step()
    kept = 0
    for node in graph_nodes(out.final.dense):
        for attr in ("structure", "guide"):
            o = getattr(node, attr, None)
            if isinstance(o, fast.GridOctree):
                kept += 1
                assert o.data.numel() == 0, f"{type(node).__name__}.{attr} keeps {tuple(o.data.shape)} features"
                assert o.n_leaves == fast.leaf_sizes(o).shape[0]      # but the leaf count of its structure
        if type(node).__name__.startswith("OctConv3dFunction"):
            with pytest.raises(RuntimeError):
                node.saved_tensors          # freed by backward
    assert kept > 10                        # the convolutions, poolings, unpoolings and conversions of two levels


def test_lean_graph_computes_the_same_step_bit_for_bit(monkeypatch):
    """The same step with the input octrees kept on ctx (the behaviour before the skeletons): identical
    outputs, structures and parameter gradients (the skeleton carries everything backward reads)."""
    net, out, loss = step(1)
    grads = {k: p.grad.clone() for k, p in net.named_parameters()}
    monkeypatch.setattr(onn, "_skeleton", lambda o: o)
    net2, out2, loss2 = step(1)
    assert torch.equal(loss, loss2)
    for a, b in zip(out.levels, out2.levels):
        assert fast.same_structure(a.octree, b.octree)
        assert torch.equal(a.dense, b.dense)
    for k, p in net2.named_parameters():
        assert torch.equal(grads[k], p.grad), k


def test_split_decoder_convolution_equals_the_concatenated_one_with_gradients():
    """phi(W * [a, b] + c) = phi(W_a * a + W_b * b + c) on octrees (Eq. 4.10 is linear in the channels):
    values and gradients w.r.t. both inputs, the weight and the bias, float64, against the concatenation;
    and gradcheck of the split form."""
    torch.manual_seed(3)
    _, out, _ = step(2, backward=False)
    s = out.levels[2].octree                       # a predicted 64^3 structure (cells of side 1, 2, 4)
    layer = onf.ConvReLU(5, 3, onf._Layers(True)).double()
    a0 = torch.randn(s.n_leaves, 2, dtype=torch.float64)
    b0 = torch.randn(s.n_leaves, 3, dtype=torch.float64)
    res = []
    for f in (onf._cat_conv_relu, concatenating):
        layer.zero_grad(set_to_none=True)
        a, b = a0.clone().requires_grad_(), b0.clone().requires_grad_()
        y = f(layer, fast.GridOctree(s.trees, a, s.prefix_leafs, s.grid), fast.GridOctree(s.trees, b, s.prefix_leafs, s.grid))
        g = torch.randn_like(y.data, generator=torch.Generator().manual_seed(4))
        (y.data * g).sum().backward()
        res.append([y.data.detach(), a.grad, b.grad, layer.conv.weight.grad, layer.conv.bias.grad])
    assert (res[1][0] > 0).float().mean() > 0.2          # the ReLU is not trivially all zero
    for x, r in zip(*res):
        torch.testing.assert_close(x, r, rtol=1e-12, atol=1e-12)
    small = fast.from_reference(random_grid_octree_np(np.random.default_rng(1), (1, 1, 1, 2), 1, (1.0, 0.4, 0.2)))
    layer2 = onf.ConvReLU(3, 2, onf._Layers(True)).double()

    def f(a, b, w, c):
        layer2.conv.weight, layer2.conv.bias = w, c     # tensors with grad: gradcheck differentiates them too
        return onf._cat_conv_relu(layer2, fast.GridOctree(small.trees, a, small.prefix_leafs, small.grid),
                                  fast.GridOctree(small.trees, b, small.prefix_leafs, small.grid)).data

    gen = torch.Generator().manual_seed(5)
    args = [torch.randn(small.n_leaves, 1, dtype=torch.float64, generator=gen),
            torch.randn(small.n_leaves, 2, dtype=torch.float64, generator=gen),
            torch.randn(2, 3, 3, 3, 3, dtype=torch.float64, generator=gen),
            torch.rand(2, dtype=torch.float64, generator=gen) - 0.5]
    del layer2.conv.weight, layer2.conv.bias            # plain attributes from here on
    assert gradcheck(f, tuple(x.requires_grad_() for x in args))


def test_whole_step_with_split_decoder_equals_the_concatenating_network(monkeypatch):
    """OctNetFusion 16-32-64 in float64: same structures, outputs to 1e-12 and every parameter gradient
    to 1e-10 (relative) with the split decoder convolution and with concatenate-then-convolve."""
    net, out, loss = step(5, dtype=torch.float64)
    grads = {k: p.grad.clone() for k, p in net.named_parameters()}
    monkeypatch.setattr(onf, "_cat_conv_relu", concatenating)
    net2, out2, loss2 = step(5, dtype=torch.float64)
    torch.testing.assert_close(loss, loss2, rtol=1e-12, atol=0)
    for a, b in zip(out.levels, out2.levels):
        assert fast.same_structure(a.octree, b.octree)
        torch.testing.assert_close(a.dense, b.dense, rtol=0, atol=1e-12)
    for k, p in net2.named_parameters():
        torch.testing.assert_close(grads[k], p.grad, rtol=1e-10, atol=1e-12 * p.grad.abs().max().item())


def test_decoder_saves_each_skip_once(monkeypatch):
    """The graph of the split decoder saves exactly the skips' bytes less than the concatenating one:
    the concatenation held a second copy of every skip (C_k channels on the leaves of stage k)."""
    _, out, _ = step(6, backward=False)
    lean = saved_bytes(out.final.dense)
    skips = []

    def recording(layer, a, b):
        if isinstance(b, fast.GridOctree):             # level 0 is dense: the same concatenation either way
            skips.append(b.data.nbytes)
        return concatenating(layer, a, b)

    monkeypatch.setattr(onf, "_cat_conv_relu", recording)
    _, out2, _ = step(6, backward=False)
    fat = saved_bytes(out2.final.dense)
    assert len(skips) == 2 * 2                         # two octree levels, two decoder stages each
    assert fat - lean == sum(skips)


def test_dense_levels_concatenate_as_before(monkeypatch):
    """The dense layers (level 0, the dense twins and the benchmark's dense U-net) keep concatenate-then-
    convolve: the split form is for octrees only (a dense unpooled u held through the convolution would
    raise the dense peak by 2w full volumes)."""
    def forbidden(*_):
        raise AssertionError("dense decoder used the split convolution")

    monkeypatch.setattr(onf, "_cat_conv_relu", forbidden)
    lev = onf.FusionLevel(1, 4, octree=False, depth=2)
    f, r = lev(sphere_tsdf(16))
    assert f.shape == (1, 4, 16, 16, 16) and r.shape == (1, 1, 16, 16, 16)
