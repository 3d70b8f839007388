"""Grid pooling, unpooling, splitting, pointwise ops and concat of the octree reference."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st
from scipy import ndimage

from octree_strategies import random_grid_octree, random_grid_octree_np, random_trees_np
from thesislib.octree import reference as R

SETTINGS = settings(max_examples=15, deadline=None)
F = torch.nn.functional


def _numeric_grad(f, data, g, picks, eps=1e-6):
    out = []
    for i, c in picks:
        d = np.zeros_like(data); d[i, c] = eps
        out.append((np.sum(f(data + d) * g) - np.sum(f(data - d) * g)) / (2 * eps))
    return np.array(out)


# ------------------------------------------------------------------ pooling
@SETTINGS
@given(random_grid_octree(max_n=3, max_side=4, min_n=2, even=True), st.sampled_from(R.pool.POOL2_MODES))
def test_grid_pool_equals_dense_pooling(o, mode):
    out = R.grid_pool(o, mode)
    n, d, h, w = o.grid
    assert out.grid == (n, d // 2, h // 2, w // 2)
    assert np.all(R.tree_bits(out.trees)[:, 0])
    dense = torch.from_numpy(R.to_dense(o))
    oracle = (F.max_pool3d if mode == "max" else F.avg_pool3d)(dense, 2).numpy()
    np.testing.assert_allclose(R.to_dense(out), oracle, rtol=1e-12, atol=1e-12)
    # cells move one level deeper: leaf count is preserved except pooled depth-3 voxels
    depth3_in = int((R.leaf_cells(o).size == 1).sum())
    assert out.n_leaves == o.n_leaves - depth3_in + depth3_in // 8


@settings(max_examples=8, deadline=None)
@given(random_grid_octree(max_n=2, max_side=2, min_n=2, even=True), st.sampled_from(R.pool.POOL2_MODES))
def test_grid_pool_backward_numeric(o, mode):
    out = R.grid_pool(o, mode)
    g = np.random.default_rng(o.n_leaves).standard_normal(out.data.shape)
    grad = R.grid_pool_backward(o, g, mode)
    rng = np.random.default_rng(1)
    picks = [(rng.integers(o.n_leaves), rng.integers(o.channels)) for _ in range(8)]
    num = _numeric_grad(lambda x: R.grid_pool(o.with_data(x), mode).data, o.data, g, picks)
    np.testing.assert_allclose([grad[i, c] for i, c in picks], num, atol=1e-6)
    # the forward's output structure may be passed instead of pooling again (as the fast path)
    np.testing.assert_array_equal(R.grid_pool_backward(o, g, mode, out=out), grad)


def test_grid_pool_fig_4_9_worked_case():
    # 8 unsplit input trees -> one output tree with 8 leaves at depth 1 holding their values
    o = R.make_octree(np.zeros((8, 4), np.int32), np.arange(8.0)[:, None], (1, 2, 2, 2))
    out = R.grid_pool(o, "max")
    assert R.tree_to_bitstring(out.trees[0], groups=False) == "1" + "0" * 72
    assert out.data[:, 0].tolist() == list(range(8))


def test_grid_pool_bad_inputs():
    o = random_grid_octree_np(np.random.default_rng(0), (1, 2, 1, 2), 1, 0.5)
    with pytest.raises(ValueError, match="even grid sides"):
        R.grid_pool(o)
    o2 = random_grid_octree_np(np.random.default_rng(0), (1, 2, 2, 2), 1, 0.5)
    with pytest.raises(ValueError, match="mode: must be one of"):
        R.grid_pool(o2, "median")
    with pytest.raises(ValueError, match="grad_out"):
        R.grid_pool_backward(o2, np.zeros((1, 1)))


# ------------------------------------------------------------------ unpooling
def _upsample(x: np.ndarray) -> np.ndarray:
    return x.repeat(2, axis=2).repeat(2, axis=3).repeat(2, axis=4)


@SETTINGS
@given(random_grid_octree(max_n=3, max_side=2, min_n=2))
def test_grid_unpool_equals_nearest_upsampling(o):
    out = R.grid_unpool(o)
    assert out.grid == (o.grid[0], 2 * o.grid[1], 2 * o.grid[2], 2 * o.grid[3])
    assert np.array_equal(R.to_dense(out), _upsample(R.to_dense(o)))
    assert not R.tree_bits(out.trees)[:, 9:].any()          # the tree depth decreases
    # pooling after unpooling restores the input (Fig. 4.10 inverse of Fig. 4.9)
    back = R.grid_pool(out, "max")
    assert np.array_equal(R.to_dense(back), R.to_dense(o))


@SETTINGS
@given(random_grid_octree(max_n=2, max_side=2, min_n=2), st.integers(0, 2 ** 32 - 1))
def test_guided_unpool_takes_guide_structure(o, seed):
    plain = R.grid_unpool(o)
    extra = random_trees_np(np.random.default_rng(seed), plain.n_blocks, (0.7, 0.5, 0.5))
    trees = R.trees_from_bits(R.tree_bits(plain.trees) | R.tree_bits(extra))   # a refinement
    guide = R.make_octree(trees, np.zeros((int(R.leaves_per_tree(trees).sum()), 1)), plain.grid)
    out = R.grid_unpool(o, guide)
    assert np.array_equal(out.trees, guide.trees)
    assert np.array_equal(R.to_dense(out), _upsample(R.to_dense(o)))
    # a coarser guide: leaves take the input value at their first voxel
    coarse = R.make_octree(np.zeros_like(plain.trees), np.zeros((plain.n_blocks, 1)), plain.grid)
    got = R.grid_unpool(o, coarse)
    assert np.array_equal(got.data, _upsample(R.to_dense(o))[:, :, ::8, ::8, ::8]
                          .transpose(0, 2, 3, 4, 1).reshape(-1, o.channels))


@settings(max_examples=8, deadline=None)
@given(random_grid_octree(max_n=2, max_side=2, min_n=2), st.booleans())
def test_grid_unpool_backward_adjoint(o, guided):
    guide = R.split_by_mask(R.grid_unpool(o), R.grid_unpool(o).data[:, 0] > 0.5) if guided else None
    out = R.grid_unpool(o, guide)
    g = np.random.default_rng(3).standard_normal(out.data.shape)
    grad = R.grid_unpool_backward(o, g, guide)
    # unpooling is linear: <U x, g> = <x, U^T g>
    np.testing.assert_allclose(np.sum(out.data * g), np.sum(o.data * grad))
    y = np.random.default_rng(4).standard_normal(o.data.shape)
    np.testing.assert_allclose(np.sum(R.grid_unpool(o.with_data(y), guide).data * g), np.sum(y * grad))


def test_grid_unpool_bad_guide():
    o = random_grid_octree_np(np.random.default_rng(0), (1, 1, 1, 1), 1, 0.5)
    wrong = random_grid_octree_np(np.random.default_rng(0), (1, 2, 2, 1), 1, 0.5)
    with pytest.raises(ValueError, match=r"guide: needs grid \(1, 2, 2, 2\)"):
        R.grid_unpool(o, wrong)
    with pytest.raises(TypeError, match="guide"):
        R.grid_unpool(o, np.zeros(3))


# ------------------------------------------------------------------ splitting
@SETTINGS
@given(random_grid_octree(max_n=2, max_side=2), st.integers(0, 99))
def test_split_by_mask_refines_and_keeps_values(o, seed):
    mask = np.random.default_rng(seed).random(o.n_leaves) < 0.3
    out = R.split_by_mask(o, mask)
    assert np.array_equal(R.to_dense(out), R.to_dense(o))
    cells = R.leaf_cells(out)
    inside_marked = mask[R.leaf_index_map(o)[cells.n, cells.d, cells.h, cells.w]]
    assert np.all(cells.size[inside_marked] == 1)             # marked cells at the finest level
    old_bits, new_bits = R.tree_bits(o.trees), R.tree_bits(out.trees)
    assert np.all(new_bits >= old_bits)                       # only refines
    unmarked_old = ~mask & (R.leaf_cells(o).size > 1)
    assert out.n_leaves == o.n_leaves + 7 * int((new_bits & ~old_bits).sum())
    # unmarked leaves survive unchanged
    kept = R.leaf_index_map(out)[R.leaf_cells(o).n, R.leaf_cells(o).d, R.leaf_cells(o).h,
                                 R.leaf_cells(o).w][unmarked_old]
    assert np.array_equal(cells.size[kept], R.leaf_cells(o).size[unmarked_old])


def test_split_surface_occupancy_and_tsdf():
    occ = np.zeros((1, 16, 16, 16), bool)
    occ[0, 4:12, 4:12, 4:12] = True
    o = R.from_dense(occ[:, None].astype(np.float64))
    assert o.n_leaves == 8 * 8                     # aligned: one 4³ child of each tree is occupied
    out = R.split_surface(o, 0.0)
    surf = R.surface_mask(occ.astype(float))
    assert surf.sum() == 8 ** 3 - 6 ** 3
    size = R.leaf_cells(out).size[R.leaf_index_map(out)]
    assert np.all(size[surf] == 1)
    # cells away from the surface stay coarse: the 4³ cells that do not touch the cube
    assert np.all(size[:, :4, :4, :4] == 4)
    wider = R.split_surface(o, 2.0)
    assert wider.n_leaves > out.n_leaves
    dist = ndimage.distance_transform_edt(~surf[0])[None]
    assert np.all(R.leaf_cells(wider).size[R.leaf_index_map(wider)][dist <= 2.0] == 1)
    # TSDF: signed distance to a sphere, surface = sign changes
    g = np.mgrid[0:16, 0:16, 0:16].astype(float)
    tsdf = (np.sqrt(((g - 7.5) ** 2).sum(0)) - 5.0)[None, None]
    coarse = R.from_dense(tsdf, atol=4.0)
    t = R.split_surface(coarse, 0.0, kind="tsdf")
    s = R.surface_mask(R.to_dense(coarse)[:, 0], "tsdf")
    assert t.n_leaves > coarse.n_leaves
    assert s.any() and np.all(R.leaf_cells(t).size[R.leaf_index_map(t)][s] == 1)
    with pytest.raises(ValueError, match="tau"):
        R.split_surface(o, -1.0)
    with pytest.raises(ValueError, match="kind"):
        R.split_surface(o, 1.0, kind="mesh")
    with pytest.raises(ValueError, match="mask"):
        R.split_by_mask(o, np.ones(3, bool))


# ------------------------------------------------------------------ pointwise / concat
@SETTINGS
@given(random_grid_octree(max_n=2, max_side=2))
def test_pointwise_and_concat_commute_with_oc2ten(o):
    t = R.apply_pointwise(o, np.tanh)
    np.testing.assert_allclose(R.to_dense(t), np.tanh(R.to_dense(o)))
    c = R.concat(o, t)
    assert c.channels == 2 * o.channels
    np.testing.assert_allclose(R.to_dense(c), np.concatenate([R.to_dense(o), R.to_dense(t)], axis=1))
    g = np.random.default_rng(0).standard_normal(c.data.shape)
    g1, g2 = R.concat_backward(o, t, g)
    np.testing.assert_allclose(np.sum(c.data * g), np.sum(o.data * g1) + np.sum(t.data * g2))


def test_concat_and_pointwise_errors():
    a = random_grid_octree_np(np.random.default_rng(0), (1, 1, 1, 1), 1, 1.0)
    b = random_grid_octree_np(np.random.default_rng(1), (1, 1, 1, 1), 1, 0.0)
    with pytest.raises(ValueError, match="same grid and trees"):
        R.concat(a, b)
    with pytest.raises(ValueError, match="fn"):
        R.apply_pointwise(a, lambda x: x[:1])
