"""Bits, container, conversions, builders and .oc io of the grid-octree reference (§4.3.1)."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from octree_strategies import random_grid_octree, random_grid_octree_np
from thesislib import atomic
from thesislib.octree import reference as R

FIG_4_5 = "1 01010101 00000000 01010001 00000000 01000101 00000000 00010000 00000000 01010000"
SETTINGS = settings(max_examples=25, deadline=None)


# ---------------------------------------------------------------- bit arithmetic
def test_index_arithmetic_eq_4_1_4_2():
    for b in range(1, 585):
        assert R.child_idx(R.parent_idx(b), (b - 1) % 8) == b
    assert [R.depth_of(b) for b in (0, 1, 8, 9, 72, 73, 584)] == [0, 1, 1, 2, 2, 3, 3]
    assert [R.cell_size(b) for b in (0, 5, 40, 100)] == [8, 4, 2, 1]
    # child k = d*4 + h*2 + w: child 5 of the root is the 4³ cell at (4, 0, 4)
    assert R.cell_origin(R.child_idx(0, 5)) == (4, 0, 4)


def test_fig_4_5_bit_string_gives_drawn_tree():
    tree = R.tree_from_bitstring(FIG_4_5)
    assert R.tree_to_bitstring(tree) == FIG_4_5
    R.make_octree(tree[None], np.zeros((R.n_leaves_of_tree(tree), 1)), (1, 1, 1, 1))
    # root split; the four depth-1 cells with w = 1 are split ...
    assert [b for b in range(1, 9) if R.tree_bit(tree, b)] == [2, 4, 6, 8]
    assert [R.cell_origin(b) for b in (2, 4, 6, 8)] == [(0, 0, 4), (0, 4, 4), (4, 0, 4), (4, 4, 4)]
    # ... and 3 + 3 + 1 + 2 of their 2³ children
    assert [b for b in range(9, 73) if R.tree_bit(tree, b)] == [18, 20, 24, 34, 38, 40, 52, 66, 68]
    leaves = list(R.iter_leaves(tree))
    depths = [R.depth_of(b) for b in leaves]
    assert [depths.count(d) for d in (1, 2, 3)] == [4, 4 * 8 - 9, 9 * 8]
    assert R.n_leaves_of_tree(tree) == 1 + 7 * 14 == len(leaves)


def _naive_data_idx(tree, b):
    """Position of b in the breadth-first list of leaves, by enumeration."""
    order = [c for depth in (0, 1, 2, 3) for c in range(585) if R.depth_of(c) == depth
             and R.is_leaf(tree, c)]
    return order.index(b)


@SETTINGS
@given(st.integers(0, 2 ** 32 - 1), st.sampled_from([0.0, 0.4, 0.8, 1.0]))
def test_data_idx_eq_4_3_is_breadth_first_position(seed, p):
    tree = random_grid_octree_np(np.random.default_rng(seed), (1, 1, 1, 1), 1, p).trees[0]
    leaves = list(R.iter_leaves(tree))
    for b in leaves[:: max(1, len(leaves) // 12)]:
        assert R.data_idx(tree, b) == _naive_data_idx(tree, b)
    assert [R.data_idx(tree, b) for b in leaves] == list(range(len(leaves)))
    for d, h, w in itertools.product(range(0, 8, 3), repeat=3):
        b = R.bit_idx_of_voxel(tree, d, h, w)
        o, s = R.cell_origin(b), R.cell_size(b)
        assert R.is_leaf(tree, b) and all(o[i] <= v < o[i] + s for i, v in enumerate((d, h, w)))


def _octnet_data_idx(tree, b):
    """OctNet's tree_data_idx (core.h): counts zero bits instead of Eq. 4.3's set bits."""
    if b == 0:
        return 0
    zeros = lambda lo, hi: sum(1 - R.tree_bit(tree, i) for i in range(lo, min(hi, 73)))
    idx = zeros(0, b)
    pa = (b - 1) // 8
    if pa > 1:
        idx -= 8 * zeros(1, pa)
    if b > 72:
        idx += b - 73
    return idx


def _octnet_voxel_bit(d, h, w):
    """OctNet's tree_bit_idx_: the virtual depth-3 bit index of a voxel."""
    return (73 + (w % 2) + (w // 2 % 2) * 8 + (w // 4 % 2) * 64 + (h % 2) * 2 + (h // 2 % 2) * 16
            + (h // 4 % 2) * 128 + (d % 2) * 4 + (d // 2 % 2) * 32 + (d // 4 % 2) * 256)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2 ** 32 - 1), st.sampled_from([0.3, 0.7, 1.0]))
def test_data_idx_agrees_with_octnet_formula(seed, p):
    tree = random_grid_octree_np(np.random.default_rng(seed), (1, 1, 1, 1), 1, p).trees[0]
    for b in R.iter_leaves(tree):
        assert R.data_idx(tree, b) == _octnet_data_idx(tree, b)


def test_voxel_bit_index_agrees_with_octnet():
    full = R.tree_from_bitstring("1" * 73)
    for d, h, w in itertools.product(range(8), repeat=3):
        assert R.bit_idx_of_voxel(full, d, h, w) == _octnet_voxel_bit(d, h, w)


def test_table_4_1_bit_string_length_and_volume():
    # thesis Table 4.1: 1, 9, 73, 585, 4,681 bits; 8^t voxels (its first entry "1" is OCR of 8)
    assert [R.bit_string_length(t) for t in range(1, 6)] == [1, 9, 73, 585, 4681]
    assert [R.tree_volume(t) for t in range(2, 6)] == [64, 512, 4096, 32768]
    assert R.bit_string_length(3) == R.N_TREE_BITS


def test_set_bit_and_word_layout():
    tree = np.zeros(4, np.int32)
    R.set_bit(tree, 0); R.set_bit(tree, 31); R.set_bit(tree, 72)
    assert tree[0] == np.int32(-2 ** 31 + 1) and tree[2] == 1 << 8 and tree[3] == 0
    assert R.tree_bit(tree, 31) == 1 and R.tree_bit(tree, 30) == 0
    R.set_bit(tree, 31, False)
    assert tree[0] == 1
    with pytest.raises(ValueError, match="bit index"):
        R.set_bit(tree, 73)
    with pytest.raises(ValueError, match="root"):
        R.parent_idx(0)


# ---------------------------------------------------------------- container / validation
def test_validation_errors_name_tree_and_bit():
    o = random_grid_octree_np(np.random.default_rng(1), (2, 1, 1, 2), 2, 0.0)
    trees = o.trees.copy()
    R.set_bit(trees[3], 12)                       # parent 1 unset
    with pytest.raises(ValueError, match="tree 3 has bit 12 set but its parent bit 1 unset"):
        R.GridOctree(trees, o.data, o.prefix_leafs, o.grid).validate()
    with pytest.raises(ValueError, match="prefix_leafs"):
        R.GridOctree(o.trees, o.data, o.prefix_leafs + 1, o.grid).validate()
    with pytest.raises(ValueError, match=r"data: needs shape \(4, C\)"):
        R.GridOctree(o.trees, o.data[:3], o.prefix_leafs, o.grid).validate()
    bad = o.trees.copy(); bad[1, 3] = 1
    with pytest.raises(ValueError, match="tree 1 has bits >= 73"):
        R.GridOctree(bad, o.data, o.prefix_leafs, o.grid).validate()
    with pytest.raises(ValueError, match="grid"):
        R.GridOctree(o.trees, o.data, o.prefix_leafs, (2, 0, 1, 2)).validate()


def test_operations_validate_unvalidated_containers():
    # GridOctree(...) does not validate itself; every operation does (through leaf_cells /
    # leaf_index_map / the conv argument check), so a bad prefix or orphan bit is named, not an
    # IndexError deep inside numpy or a silently wrong result
    o = random_grid_octree_np(np.random.default_rng(2), (1, 2, 2, 2), 2, 0.6)
    prefix = o.prefix_leafs.copy()
    prefix[1] += 1000
    orphan = o.trees.copy()
    orphan[0] = 0
    R.set_bit(orphan[0], 20)                      # parent 2 and the root unset
    n = int(R.leaves_per_tree(orphan).sum())
    w = np.zeros((3, 2, 3, 3, 3))
    for bad, msg in [(R.GridOctree(o.trees, o.data, prefix, o.grid), "prefix_leafs.*tree 1"),
                     (R.GridOctree(orphan, np.zeros((n, 2)), R.container.exclusive_prefix(R.leaves_per_tree(orphan)), o.grid),
                      "tree 0 has bit 20 set but its parent bit 2 unset"),
                     (R.GridOctree(o.trees, o.data, o.prefix_leafs, (1, 2, 2, 4)), "trees: needs|x: needs shape"),
                     (R.GridOctree(o.trees, o.data[:, 0], o.prefix_leafs, o.grid), "data: needs shape")]:
        for op in (lambda: R.to_dense(bad), lambda: R.conv3x3x3(bad, w), lambda: R.conv3x3x3_literal(bad, w),
                   lambda: R.grid_pool(bad), lambda: R.grid_unpool(bad), lambda: R.ten2oc(R.to_dense(o), bad)):
            with pytest.raises(ValueError, match=msg):
                op()
    with pytest.raises(TypeError, match="real"):
        R.from_dense(np.zeros((1, 1, 8, 8, 8), complex))
    x = np.zeros((1, 1, 8, 8, 8))
    x[0, 0, 3, 4, 5] = np.nan                     # would leave the root unsplit, the whole tree NaN
    with pytest.raises(ValueError, match="NaN"):
        R.from_dense(x)
    with pytest.raises(TypeError, match="real"):
        R.ten2oc(np.zeros((1, 2, 16, 16, 16), complex), o)


@SETTINGS
@given(random_grid_octree(max_n=3, max_side=2))
def test_leaf_tables_cover_the_volume_once(o):
    cells = R.leaf_cells(o)
    m = R.leaf_index_map(o)
    assert np.bincount(m.ravel(), minlength=o.n_leaves).tolist() == (cells.size ** 3).tolist()
    # every leaf's first voxel maps back to the leaf
    assert np.array_equal(m[cells.n, cells.d, cells.h, cells.w], np.arange(o.n_leaves))
    for t in range(o.n_blocks):
        n_t = R.n_leaves_of_tree(o.trees[t])
        sel = cells.block == t
        assert sel.sum() == n_t
        assert [R.data_idx(o.trees[t], b) for b in cells.bit[sel]] == list(range(n_t))


# ---------------------------------------------------------------- conversions
def _naive_to_dense(o):
    """oc2ten by per-voxel bit_idx_of_voxel + data_idx (Eq. 4.6 read literally)."""
    n_, d_, h_, w_ = o.grid
    out = np.zeros(o.dense_shape, o.data.dtype)
    for n, gd, gh, gw in itertools.product(range(n_), range(d_), range(h_), range(w_)):
        t = ((n * d_ + gd) * h_ + gh) * w_ + gw
        for d, h, w in itertools.product(range(8), repeat=3):
            b = R.bit_idx_of_voxel(o.trees[t], d, h, w)
            out[n, :, 8 * gd + d, 8 * gh + h, 8 * gw + w] = \
                o.data[o.prefix_leafs[t] + R.data_idx(o.trees[t], b)]
    return out


@settings(max_examples=6, deadline=None)
@given(random_grid_octree(max_n=2, max_side=2))
def test_to_dense_matches_per_voxel_lookup(o):
    assert np.array_equal(R.to_dense(o), _naive_to_dense(o))


@SETTINGS
@given(random_grid_octree(max_n=3, max_side=2), st.integers(1, 3), st.sampled_from(R.convert.POOL_MODES))
def test_ten2oc_pools_each_cell(o, c, mode):
    rng = np.random.default_rng(o.n_leaves)
    x = rng.standard_normal((o.grid[0], c) + o.dense_shape[2:])
    got = R.ten2oc(x, o, mode).data
    m = R.leaf_index_map(o)
    fn = {"avg": np.mean, "max": np.max, "sum": np.sum}[mode]
    for leaf in range(0, o.n_leaves, max(1, o.n_leaves // 10)):
        np.testing.assert_allclose(got[leaf], fn(np.moveaxis(x, 1, -1)[m == leaf], axis=0), rtol=1e-12)
    # ten2oc(oc2ten(o)) == o for avg and max (piecewise constant input)
    assert np.allclose(R.ten2oc(R.to_dense(o), o, "avg").data, o.data, rtol=0, atol=1e-12)
    assert np.array_equal(R.ten2oc(R.to_dense(o), o, "max").data, o.data)


@SETTINGS
@given(random_grid_octree(max_n=3, max_side=2), st.sampled_from(R.convert.POOL_MODES))
def test_conversion_adjoints(o, mode):
    """<to_dense(o), y> = <o, to_dense_backward(y)>;  <ten2oc(x), g> = <x, ten2oc_backward(g)>."""
    rng = np.random.default_rng(7)
    y = rng.standard_normal(o.dense_shape)
    np.testing.assert_allclose(np.sum(R.to_dense(o) * y), np.sum(o.data * R.to_dense_backward(o, y)))
    x = rng.standard_normal(o.dense_shape)
    g = rng.standard_normal(o.data.shape)
    # ten2oc is linear for avg/sum and a gather of the argmax voxels for max
    np.testing.assert_allclose(np.sum(R.ten2oc(x, o, mode).data * g),
                               np.sum(x * R.ten2oc_backward(x, o, g, mode)))


def test_ten2oc_max_gradient_numeric():
    o = random_grid_octree_np(np.random.default_rng(3), (2, 1, 1, 1), 2, 0.5)
    rng = np.random.default_rng(4)
    x = rng.standard_normal(o.dense_shape)
    g = rng.standard_normal(o.data.shape)
    grad = R.ten2oc_backward(x, o, g, "max")
    eps = 1e-6
    for idx in [tuple(rng.integers(0, s) for s in x.shape) for _ in range(20)]:
        xp = x.copy(); xp[idx] += eps
        xm = x.copy(); xm[idx] -= eps
        num = (np.sum(R.ten2oc(xp, o, "max").data * g) - np.sum(R.ten2oc(xm, o, "max").data * g)) / (2 * eps)
        assert abs(num - grad[idx]) < 1e-6


# ---------------------------------------------------------------- builders
@SETTINGS
@given(random_grid_octree(max_n=3, max_side=2, dtype=np.float32))
def test_from_dense_round_trip_and_minimality(o):
    x = R.to_dense(o)
    built = R.from_dense(x)
    assert np.array_equal(R.to_dense(built), x)
    assert built.n_leaves <= o.n_leaves
    assert built.data.dtype == np.float32
    # every split cell of the built tree is not constant
    dense = np.moveaxis(x, 1, -1)
    cells = R.leaf_cells(built)
    for leaf in range(0, built.n_leaves, max(1, built.n_leaves // 8)):
        if cells.size[leaf] < 8:   # its parent (size 2s) is not constant
            s = 2 * cells.size[leaf]
            d, h, w = (cells.d[leaf] // s) * s, (cells.h[leaf] // s) * s, (cells.w[leaf] // s) * s
            block = dense[cells.n[leaf], d:d + s, h:h + s, w:w + s]
            assert np.ptp(block) > 0


def test_from_dense_atol_and_bad_sides():
    x = np.zeros((1, 1, 8, 8, 16)); x[0, 0, 0, 0, 0] = 1e-3
    assert R.from_dense(x, atol=1e-2).n_leaves == 2
    assert R.from_dense(x).n_leaves == 1 + 3 * 7 + 1
    with pytest.raises(ValueError, match="multiples of 8"):
        R.from_dense(np.zeros((1, 1, 8, 8, 12)))
    with pytest.raises(ValueError, match="atol"):
        R.from_dense(x, atol=-1)


@SETTINGS
@given(st.integers(0, 2 ** 32 - 1), st.sampled_from([0.0, 0.005, 0.05, 1.0]))
def test_from_occupancy_finest_level(seed, p):
    occ = np.random.default_rng(seed).random((2, 8, 16, 8)) < p
    o = R.from_occupancy(occ)
    assert np.array_equal(R.to_dense(o)[:, 0], occ.astype(np.float32))
    cells = R.leaf_cells(o)
    occupied_leaves = o.data[:, 0] > 0
    assert np.all(cells.size[occupied_leaves] == 1)
    # minimal: exactly the cells (8³, 4³, 2³) that contain an occupied voxel are split
    n_split = sum(occ.reshape(2, 8 // s, s, 16 // s, s, 8 // s, s).any(axis=(2, 4, 6)).sum()
                  for s in (8, 4, 2))
    assert o.n_leaves == o.n_blocks + 7 * n_split
    assert o.n_leaves == R.structure_from_finest_mask(occ).n_leaves


def test_from_points_averages_features():
    pts = np.array([[0.2, 0.5, 0.5], [0.9, 0.1, 0.3], [9.5, 3.2, 15.9]])
    feats = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, -1.0]])
    o = R.from_points(pts, feats, (2, 1, 2))
    dense = R.to_dense(o)
    np.testing.assert_allclose(dense[0, :, 0, 0, 0], [2.0, 3.0])
    np.testing.assert_allclose(dense[0, :, 9, 3, 15], [5.0, -1.0])
    assert np.count_nonzero(dense.any(axis=1)) == 2
    assert np.all(R.leaf_cells(o).size[o.data.any(axis=1)] == 1)
    with pytest.raises(ValueError, match="points"):
        R.from_points(pts + 100, feats, (2, 1, 2))
    with pytest.raises(ValueError, match="features"):
        R.from_points(pts, feats[:2], (2, 1, 2))


def test_from_mesh_surface_voxels():
    trimesh = pytest.importorskip("trimesh")
    voxelize = pytest.importorskip("thesislib.octree.voxelize")
    mesh = trimesh.creation.icosphere(subdivisions=2)
    o = R.from_mesh(mesh, 16)
    occ = voxelize.voxelize_mesh(mesh, 16)
    assert o.grid == (1, 2, 2, 2)
    assert np.array_equal(R.to_dense(o)[0, 0] > 0, np.asarray(occ, bool))
    with pytest.raises(ValueError, match="resolution"):
        R.from_mesh(mesh, 12)


# ---------------------------------------------------------------- io
@SETTINGS
@given(random_grid_octree(max_n=3, max_side=2, dtype=np.float32))
def test_oc_round_trip_bit_exact(tmp_path_factory, o):
    path = tmp_path_factory.mktemp("oc") / "x.oc"
    R.write_oc(o, path)
    back = R.read_oc(path)
    assert back.grid == o.grid
    assert back.trees.tobytes() == o.trees.tobytes()
    assert back.data.tobytes() == o.data.tobytes()
    assert back.prefix_leafs.tobytes() == o.prefix_leafs.tobytes()
    raw = path.read_bytes()
    header = np.frombuffer(raw[:28], "<i4")
    assert header.tolist() == [31193, *o.grid, o.channels, o.n_leaves]
    assert len(raw) == 28 + 16 * o.n_blocks + 4 * o.data.size + 4 * o.n_blocks


@pytest.mark.parametrize("cut, field", [(3, "magic"), (18, "grid_width"), (20, "feature_size"), (27, "n_leafs"),
                                        (40, "trees"), (-9, "data"), (-1, "prefix_leafs")])
def test_oc_truncated_names_field(tmp_path, cut, field):
    o = random_grid_octree_np(np.random.default_rng(0), (1, 1, 1, 2), 3, 0.5, np.float32)
    path = tmp_path / "x.oc"
    R.write_oc(o, path)
    raw = path.read_bytes()
    n_data_end = len(raw) - 4 * o.n_blocks
    cut = {-9: n_data_end - 2, -1: len(raw) - 1}.get(cut, cut)
    path.write_bytes(raw[:cut])
    with pytest.raises(ValueError, match=f"field '{field}'"):
        R.read_oc(path)


def test_oc_foreign_and_corrupt_files(tmp_path):
    path = tmp_path / "x.oc"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    with pytest.raises(ValueError, match="field 'magic'"):
        R.read_oc(path)
    o = random_grid_octree_np(np.random.default_rng(0), (1, 1, 1, 2), 1, 0.5, np.float32)
    R.write_oc(o, path)
    raw = bytearray(path.read_bytes())
    path.write_bytes(bytes(raw) + b"\0")
    with pytest.raises(ValueError, match="unexpected bytes"):
        R.read_oc(path)
    raw[28:32] = np.array([1 << 12], "<i4").tobytes()    # bit 12 set, parent 1 unset ... in tree 0
    raw[28:32] = np.array([(1 << 12) | 1], "<i4").tobytes()
    path.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="tree 0 has bit 12 set"):
        R.read_oc(path)


def test_write_oc_is_atomic(tmp_path, monkeypatch):
    o = random_grid_octree_np(np.random.default_rng(0), (1, 1, 1, 1), 1, 0.5, np.float32)
    path = tmp_path / "x.oc"
    R.write_oc(o, path)
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise OSError("disk full")
    monkeypatch.setattr(atomic.os, "replace", boom)  # the write goes through thesislib.atomic
    o2 = random_grid_octree_np(np.random.default_rng(1), (1, 1, 1, 1), 1, 1.0, np.float32)
    with pytest.raises(OSError):
        R.write_oc(o2, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.oc"]


def test_oc_bytes_follow_octnet_octree_write_cpu_field_order(tmp_path):
    # griegler/octnet core/src/io.cpp octree_write_cpu: int32 magic 31193, n, grid_depth,
    # grid_height, grid_width, feature_size, n_leafs; trees (4 int32 per block); data (float32,
    # n_leafs * feature_size); prefix_leafs (n_blocks int32) -- built here by hand with struct
    import struct
    trees = [[0, 0, 0, 0], [1 | (1 << 3), 0, 0, 0], [0, 0, 0, 0]]         # tree 1: root + child 2 split
    n_leafs = 1 + 15 + 1
    data = np.arange(2 * n_leafs, dtype="<f4") / 4
    raw = struct.pack("<7i", 31193, 1, 1, 1, 3, 2, n_leafs)
    raw += struct.pack(f"<{4 * 3}i", *sum(trees, []))
    raw += data.tobytes()
    raw += struct.pack("<3i", 0, 1, 16)
    (tmp_path / "octnet.oc").write_bytes(raw)
    o = R.read_oc(tmp_path / "octnet.oc")
    assert o.grid == (1, 1, 1, 3) and o.channels == 2 and o.n_leaves == n_leafs
    assert o.prefix_leafs.tolist() == [0, 1, 16]
    assert [R.tree_bit(o.trees[1], b) for b in range(4)] == [1, 0, 0, 1]
    np.testing.assert_array_equal(o.data.ravel(), data)
    R.write_oc(o, tmp_path / "back.oc")
    assert (tmp_path / "back.oc").read_bytes() == raw
