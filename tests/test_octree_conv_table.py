"""The voxel -> leaf-row table the convolution kernels gather their patches through, its cache per
octree, and batch norm's channel independence (speed paths that must not change any result).

* ``voxel_table`` (Eq. 4.3 for every voxel of every split tree) equals the leaf lookup of
  ``voxel_rows``, an independent implementation;
* convolution, its gradients and ``oc2col`` with the table handed in are bitwise equal to the
  kernels building their own, and a table of another octree is refused;
* ``fast.conv.voxel_table`` returns the cached table for the same structure and builds a new one
  for another octree, another ``prefix_leafs`` or after an in-place change of the trees;
* skipping one gradient of ``conv3x3x3_backward`` leaves the other bitwise unchanged;
* batch norm of C in {8, 16, 32, 64} channels equals that of the same data with one more channel,
  channel by channel, bitwise (every statistic is per channel: the guard for loops specialised per
  channel count).

Thesis: §4.3.1.1, Eq. (4.3); §4.3.1.2, Eq. (4.10), Fig. 4.8; §4.4.1 (batch normalisation)
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from octree_strategies import random_grid_octree_np
from thesislib.octree import fast
from thesislib.octree.fast import conv as fconv

ext = fast.extension()


def octree(seed: int, grid=(2, 3, 2, 4), c: int = 8, p=(0.6, 0.5, 0.5), dtype=torch.float64) -> fast.GridOctree:
    ro = random_grid_octree_np(np.random.default_rng(seed), grid, c, p, np.float64)
    fo = fast.from_reference(ro)
    return fast.make_octree(fo.trees, fo.data.to(dtype), fo.grid)


def test_voxel_table_is_the_leaf_of_every_voxel():
    o = octree(0)
    slot, rows = ext.voxel_table(o.trees, o.prefix_leafs, list(o.grid))
    split = (o.trees[:, 0] & 1).bool()
    assert torch.equal(slot[~split], torch.full((int((~split).sum()),), -1, dtype=torch.int32))
    assert torch.equal(slot[split], torch.arange(int(split.sum()), dtype=torch.int32))
    assert rows.shape == (512 * int(split.sum()),)
    n, d, h, w = o.grid
    for t in torch.nonzero(split).flatten().tolist():
        tn, td, th, tw = np.unravel_index(t, (n, d, h, w))
        local = np.stack(np.meshgrid(np.arange(8), np.arange(8), np.arange(8), indexing="ij"), -1).reshape(-1, 3)
        coords = torch.from_numpy(np.concatenate([np.full((512, 1), tn), local + 8 * np.array([td, th, tw])], 1))
        want = ext.voxel_rows(o.trees, o.prefix_leafs, list(o.grid), coords.long())
        assert torch.equal(rows[512 * int(slot[t]):512 * (int(slot[t]) + 1)].long(), want.long()), t


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("c_in,c_out", [(1, 8), (8, 8), (5, 12)])
def test_kernels_with_a_handed_in_table_are_bitwise_unchanged(dtype, c_in, c_out):
    o = octree(c_in + c_out, c=c_in, dtype=dtype)
    g = torch.Generator().manual_seed(1)
    w = torch.randn(c_out, c_in, 3, 3, 3, generator=g, dtype=dtype)
    b = torch.randn(c_out, generator=g, dtype=dtype)
    go = torch.randn(o.n_leaves, c_out, generator=g, dtype=dtype)
    args = (o.trees, o.prefix_leafs, o.data, list(o.grid))
    table = ext.voxel_table(o.trees, o.prefix_leafs, list(o.grid))
    assert torch.equal(ext.conv3x3x3(*args, w, b), ext.conv3x3x3(*args, w, b, table=table))
    assert torch.equal(ext.conv3x3x3_gemm(*args, w, b), ext.conv3x3x3_gemm(*args, w, b, table=table))
    assert torch.equal(ext.oc2col(*args), ext.oc2col(*args, table=table))
    for need in ((True, True), (True, False), (False, True)):
        built = ext.conv3x3x3_backward(*args, w, go, *need)
        given = ext.conv3x3x3_backward(*args, w, go, *need, table=table)
        for x, y in zip(built, given):
            assert (x is None and y is None) or torch.equal(x, y)
    # the Python wrappers (cached table) give the same as the extension building its own
    assert torch.equal(fast.conv3x3x3(o, w, b).data, ext.conv3x3x3(*args, w, b))
    for x, y in zip(fast.conv3x3x3_backward(o, w, go), ext.conv3x3x3_backward(*args, w, go)):
        assert torch.equal(x, y)


def test_skipped_gradient_leaves_the_other_unchanged():
    o = octree(3, c=8)
    w = torch.randn(16, 8, 3, 3, 3, dtype=torch.float64)
    go = torch.randn(o.n_leaves, 16, dtype=torch.float64)
    gd, gw, gb = fast.conv3x3x3_backward(o, w, go)
    d_only = fast.conv3x3x3_backward(o, w, go, need_weight=False)
    w_only = fast.conv3x3x3_backward(o, w, go, need_data=False)
    assert d_only[1] is None and w_only[0] is None
    assert torch.equal(d_only[0], gd) and torch.equal(w_only[1], gw)
    assert torch.equal(d_only[2], gb) and torch.equal(w_only[2], gb)


def test_table_of_another_octree_is_refused():
    a, b = octree(4), octree(5)
    assert not torch.equal(a.trees, b.trees)
    wrong = ext.voxel_table(b.trees, b.prefix_leafs, list(b.grid))
    w = torch.zeros(8, 8, 3, 3, 3, dtype=torch.float64)
    with pytest.raises(ValueError, match="voxel table"):
        ext.conv3x3x3(a.trees, a.prefix_leafs, a.data, list(a.grid), w, torch.zeros(8, dtype=torch.float64),
                      table=wrong)
    with pytest.raises(ValueError, match="voxel table"):
        ext.oc2col(a.trees, a.prefix_leafs, a.data, list(a.grid), table=[wrong[0]])


def test_cached_table_is_reused_and_invalidated():
    a, b = octree(6), octree(7)
    ta = fconv.voxel_table(a)
    assert fconv.voxel_table(a) is ta                                     # the same structure: cached
    same = fast.GridOctree(a.trees, a.data * 2, a.prefix_leafs, a.grid)  # a layer's output: same trees
    assert fconv.voxel_table(same) is ta
    tb = fconv.voxel_table(b)
    assert tb is not ta
    fresh = ext.voxel_table(b.trees, b.prefix_leafs, list(b.grid))
    assert all(torch.equal(x, y) for x, y in zip(tb, fresh))
    # another prefix_leafs tensor (equal values) builds a new table
    other = fast.GridOctree(a.trees, a.data, a.prefix_leafs.clone(), a.grid)
    assert fconv.voxel_table(other) is not ta
    # an in-place change of the trees (to b's structure) is seen through the version counter
    c = octree(6)
    tc = fconv.voxel_table(c)
    c.trees.copy_(b.trees)
    c.prefix_leafs.copy_(b.prefix_leafs)
    c = fast.GridOctree(c.trees, b.data, c.prefix_leafs, c.grid)
    tc2 = fconv.voxel_table(c)
    assert tc2 is not tc and all(torch.equal(x, y) for x, y in zip(tc2, fresh))
    w = torch.randn(8, 8, 3, 3, 3, dtype=torch.float64)
    assert torch.equal(fast.conv3x3x3(c, w).data, fast.conv3x3x3(b, w).data)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("c", [8, 16, 32, 64])
def test_batch_norm_fixed_channels_equal_run_time_channels(dtype, c):
    o = octree(c, c=c + 1, dtype=dtype)
    g = torch.Generator().manual_seed(c)
    x = o.data * 3 + 1
    gamma, beta = torch.randn(c + 1, generator=g, dtype=dtype), torch.randn(c + 1, generator=g, dtype=dtype)
    gy = torch.randn(o.n_leaves, c + 1, generator=g, dtype=dtype)
    wide = fast.GridOctree(o.trees, x.contiguous(), o.prefix_leafs, o.grid)              # C + 1: run-time loops
    fixed = fast.GridOctree(o.trees, x[:, :c].contiguous(), o.prefix_leafs, o.grid)      # C: compiled for C
    yw, mw, vw, rw = fast.batch_norm(wide, gamma, beta)
    yf, mf, vf, rf = fast.batch_norm(fixed, gamma[:c].contiguous(), beta[:c].contiguous())
    assert torch.equal(yf.data, yw.data[:, :c]) and torch.equal(mf, mw[:c]) and torch.equal(vf, vw[:c])
    assert torch.equal(rf, rw[:c])
    bw = fast.batch_norm_backward(wide, gy, mw, rw, gamma)
    bf = fast.batch_norm_backward(fixed, gy[:, :c].contiguous(), mf, rf, gamma[:c].contiguous())
    assert torch.equal(bf[0], bw[0][:, :c]) and torch.equal(bf[1], bw[1][:c]) and torch.equal(bf[2], bw[2][:c])
