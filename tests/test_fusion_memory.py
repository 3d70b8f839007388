"""Memory behaviour of an OctNetFusion training step: what the autograd graph keeps alive.

The numbers of a step (outputs, structures, gradients) are checked by tests/test_fusion_octnetfusion.py
(gradcheck, reference path) and tests/test_octree_nn.py (dense twins); here: that the graph of a step does
not pin the leaf features of the layer inputs after backward (``ctx`` attributes are not freed by backward,
saved tensors are), and that the memory-lean graph computes exactly what the retaining one did.
"""
from __future__ import annotations

import pytest
import torch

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


def step(seed: int = 0, res=(16, 32, 64)):
    torch.manual_seed(seed)
    net = onf.OctNetFusion(res, width=4, depth=2)
    ts = [sphere_tsdf(r) for r in res]
    xs = [t + 0.2 * torch.randn_like(t) for t in ts]
    out = net(xs, None, teacher_forcing=False)
    loss = net.loss(out, ts)
    loss.backward()
    return net, out, loss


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
