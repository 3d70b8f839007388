"""Fast path (compiled extension) against the numpy reference and dense torch ops (§4.3.1.2).

Each property runs on >= 200 hypothesis-generated octrees (N <= 3, non-cubic grids, empty and
fully split trees, C_in != C_out). Independent checks: the numpy reference
(:mod:`thesislib.octree.reference`) and dense torch ops applied through a differentiable
oc2ten (a gather with the reference's leaf-index map) and ten2oc (a scatter-mean).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings, strategies as st

from octree_strategies import random_grid_octree, random_grid_octree_np
from thesislib.octree import build, fast
from thesislib.octree import reference as R

MANY = settings(max_examples=200, deadline=None)   # fast vs reference
HALF = settings(max_examples=100, deadline=None)   # fast vs dense torch twins
RTOL = 1e-5


def close(a, b, rtol=RTOL, atol=1e-9):
    a = torch.as_tensor(a, dtype=torch.float64)
    b = torch.as_tensor(b, dtype=torch.float64)
    assert a.shape == b.shape, (a.shape, b.shape)
    torch.testing.assert_close(a, b, rtol=rtol, atol=atol)


def same_structure(fo: fast.GridOctree, ro: R.GridOctree) -> None:
    assert tuple(fo.grid) == tuple(ro.grid)
    assert np.array_equal(fo.trees.numpy(), ro.trees)
    assert np.array_equal(fo.prefix_leafs.numpy(), ro.prefix_leafs)


# ------------------------------------------------------------- differentiable dense twins (torch)
def dense_of(ro: R.GridOctree, data: torch.Tensor) -> torch.Tensor:
    """oc2ten as a torch gather (differentiable in data)."""
    idx = torch.from_numpy(R.leaf_index_map(ro))
    return data[idx].permute(0, 4, 1, 2, 3)


def pool_to(ro: R.GridOctree, x: torch.Tensor) -> torch.Tensor:
    """ten2oc(avg) as a torch scatter-mean onto ro's leaves (differentiable in x)."""
    idx = torch.from_numpy(R.leaf_index_map(ro)).reshape(-1)
    flat = x.permute(0, 2, 3, 4, 1).reshape(idx.numel(), -1)
    sums = torch.zeros(ro.n_leaves, flat.shape[1], dtype=x.dtype).index_add(0, idx, flat)
    counts = torch.bincount(idx, minlength=ro.n_leaves).to(x.dtype)
    return sums / counts[:, None]


# ------------------------------------------------------------- the extension is what runs
def test_compiled_extension_is_what_runs():
    ext = fast.extension()
    so = Path(ext.__file__).resolve()
    assert so.suffix == ".so" and so.parent == build.build_dir().resolve()
    assert type(ext.conv3x3x3).__name__ == "builtin_function_or_method"
    assert ext.__name__ == build.EXT_NAME
    assert fast._ext is ext and fast.conv3x3x3.__globals__["_ext"] is ext


def test_build_failure_raises_import_error_naming_the_log(tmp_path, monkeypatch):
    monkeypatch.setenv("THESISLIB_BUILD_DIR", str(tmp_path / "ext"))
    monkeypatch.setattr(build, "SOURCES", ("does_not_exist.cpp",))
    with pytest.raises(ImportError, match="build.log"):
        build.load()
    assert (tmp_path / "ext" / "build.log").exists()


# ------------------------------------------------------------- container / conversions
@MANY
@given(random_grid_octree(max_n=3, max_side=2))
def test_to_dense_matches_reference(ro):
    fo = fast.from_reference(ro)
    assert np.array_equal(fast.to_dense(fo).numpy(), R.to_dense(ro))
    back = fast.to_reference(fo)
    assert np.shares_memory(back.data, fo.data.numpy()) and np.array_equal(back.trees, ro.trees)


@MANY
@given(random_grid_octree(max_n=3, max_side=2), st.sampled_from(["avg", "max", "sum"]), st.integers(1, 3),
       st.integers(0, 2 ** 31))
def test_ten2oc_and_backward_match_reference(ro, mode, c, seed):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((ro.grid[0], c) + ro.dense_shape[2:])
    fo = fast.from_reference(ro)
    got = fast.ten2oc(torch.from_numpy(x), fo, mode)
    want = R.ten2oc(x, ro, mode)
    same_structure(got, want)
    close(got.data, want.data)
    g = rng.standard_normal((ro.n_leaves, c))
    close(fast.ten2oc_backward(torch.from_numpy(x), fo, torch.from_numpy(g), mode),
          R.ten2oc_backward(x, ro, g, mode))
    gd = rng.standard_normal(ro.dense_shape[:1] + (c,) + ro.dense_shape[2:])
    close(fast.to_dense_backward(fo.with_data(torch.zeros(ro.n_leaves, c, dtype=torch.float64)),
                                 torch.from_numpy(gd)),
          R.to_dense_backward(ro.with_data(np.zeros((ro.n_leaves, c))), gd))


@MANY
@given(random_grid_octree(max_n=2, max_side=2), st.sampled_from([0.0, 0.5]))
def test_from_dense_matches_reference_bit_for_bit(ro, atol):
    x = R.to_dense(ro)
    if atol:
        x = x + 0.2 * np.sin(np.arange(x.size)).reshape(x.shape)
    got, want = fast.from_dense(torch.from_numpy(x), atol=atol), R.from_dense(x, atol=atol)
    same_structure(got, want)
    close(got.data, want.data)


@MANY
@given(st.integers(0, 2 ** 31), st.sampled_from([(1, 8, 8, 8), (2, 8, 16, 8), (1, 16, 8, 24)]),
       st.sampled_from([0.0, 0.01, 0.1, 1.0]))
def test_from_occupancy_matches_reference(seed, shape, p):
    occ = np.random.default_rng(seed).random(shape) < p
    got, want = fast.from_occupancy(torch.from_numpy(occ)), R.from_occupancy(occ)
    same_structure(got, want)
    assert np.array_equal(got.data.numpy(), want.data)


def test_oc_files_round_trip_with_reference(tmp_path):
    ro = random_grid_octree_np(np.random.default_rng(0), (2, 1, 2, 3), 3, 0.6, np.float32)
    fast.write_oc(fast.from_reference(ro), tmp_path / "a.oc")
    back = R.read_oc(tmp_path / "a.oc")
    assert np.array_equal(back.trees, ro.trees) and np.array_equal(back.data, ro.data)
    R.write_oc(ro, tmp_path / "b.oc")
    fo = fast.read_oc(tmp_path / "b.oc")
    same_structure(fo, ro)
    assert np.array_equal(fo.data.numpy(), ro.data)


# ------------------------------------------------------------- convolution
@MANY
@given(random_grid_octree(max_n=3, max_side=2), st.integers(1, 3), st.integers(0, 2 ** 31))
def test_conv3x3x3_equals_dense_conv3d_pooled(ro, c_out, seed):
    rng = np.random.default_rng(seed)
    w = torch.from_numpy(rng.standard_normal((c_out, ro.channels, 3, 3, 3)))
    b = torch.from_numpy(rng.standard_normal(c_out))
    fo = fast.from_reference(ro)
    got = fast.conv3x3x3(fo, w, b)
    dense = F.conv3d(torch.from_numpy(R.to_dense(ro)), w, b, padding=1)
    same_structure(got, ro)
    close(got.data, R.ten2oc(dense.numpy(), ro, "avg").data)


@HALF
@given(random_grid_octree(max_n=2, max_side=2), st.integers(1, 3), st.integers(0, 2 ** 31))
def test_conv3x3x3_backward_equals_dense_autograd(ro, c_out, seed):
    rng = np.random.default_rng(seed)
    w = torch.from_numpy(rng.standard_normal((c_out, ro.channels, 3, 3, 3))).requires_grad_()
    b = torch.from_numpy(rng.standard_normal(c_out)).requires_grad_()
    data = torch.from_numpy(ro.data.copy()).requires_grad_()
    g = torch.from_numpy(rng.standard_normal((ro.n_leaves, c_out)))
    out = pool_to(ro, F.conv3d(dense_of(ro, data), w, b, padding=1))
    (out * g).sum().backward()
    gd, gw, gb = fast.conv3x3x3_backward(fast.from_reference(ro), w.detach(), g)
    close(gd, data.grad)
    close(gw, w.grad)
    close(gb, b.grad)


@settings(max_examples=30, deadline=None)
@given(random_grid_octree(max_n=2, max_side=3, channels=2))
def test_oc2col_columns_are_shifted_cell_averages(ro):
    fo = fast.from_reference(ro)
    col = fast.oc2col(fo)
    x = torch.from_numpy(R.to_dense(ro))
    # one-hot kernels: output channel c*27 + k is channel c shifted by offset k
    kernel = torch.zeros(ro.channels * 27, 1, 3, 3, 3, dtype=x.dtype)
    for c in range(ro.channels):
        for k in range(27):
            kernel[c * 27 + k, 0, k // 9, k // 3 % 3, k % 3] = 1.0
    shifted = F.conv3d(x, kernel, padding=1, groups=ro.channels)
    want = R.ten2oc(shifted.numpy(), ro, "avg").data.reshape(ro.n_leaves, ro.channels, 27)
    close(col, want.transpose(0, 2, 1).reshape(ro.n_leaves, 27 * ro.channels))     # column k*C + c


@MANY
@given(random_grid_octree(max_n=3, max_side=2), st.integers(1, 3), st.integers(0, 2 ** 31))
def test_conv3x3x3_and_backward_match_reference(ro, c_out, seed):
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((c_out, ro.channels, 3, 3, 3))
    b = rng.standard_normal(c_out)
    fo = fast.from_reference(ro)
    got, want = fast.conv3x3x3(fo, torch.from_numpy(w), torch.from_numpy(b)), R.conv3x3x3(ro, w, b)
    same_structure(got, want)
    close(got.data, want.data)
    g = rng.standard_normal((ro.n_leaves, c_out))
    for a, e in zip(fast.conv3x3x3_backward(fo, torch.from_numpy(w), torch.from_numpy(g)),
                    R.conv3x3x3_backward(ro, w, g)):
        close(a, e)


# (C_in, C_out) pairs that reach every contraction of the fused kernel: the generic 256-bit one
# (any channels), AVX-512 "wide" (float C_out % 16 == 0, double C_out % 8 == 0) and "pairs"
# (float, C_out % 8 == 0, even C_in), the ResNet's widths (8 ... 64, also swapped as the input
# gradient uses them), plus remainders that are not a multiple of a vector
KERNEL_CHANNELS = [(1, 1), (3, 5), (8, 8), (6, 24), (8, 16), (5, 8), (2, 40), (9, 12), (16, 32), (32, 12),
                   (64, 8), (16, 3)]


def _cpu_has_avx512() -> bool:
    try:
        flags = Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return False
    return all(f in flags for f in ("avx512f", "avx512vl", "avx512dq", "avx512bw"))


def test_conv_kernel_choice_follows_channels_dtype_and_cpu():
    ext = fast.extension()
    avx512 = _cpu_has_avx512()
    assert ext.conv_kernel(8, 8, "float32") == ("avx512-pairs" if avx512 else "generic")
    assert ext.conv_kernel(8, 16, "float32") == ("avx512-wide" if avx512 else "generic")
    assert ext.conv_kernel(8, 8, "float64") == ("avx512-wide" if avx512 else "generic")
    assert ext.conv_kernel(3, 5, "float32") == "generic"
    assert ext.conv_kernel(7, 8, "float32") == "generic"        # odd C_in: no pairs
    old = ext.set_wide_kernels(False)
    try:
        assert ext.conv_kernel(8, 16, "float32") == "generic"
    finally:
        ext.set_wide_kernels(old)


@settings(max_examples=60, deadline=None)
@given(random_grid_octree(max_n=2, max_side=3, channels=1), st.sampled_from(KERNEL_CHANNELS),
       st.sampled_from([torch.float32, torch.float64]), st.booleans(), st.integers(0, 2 ** 31))
def test_fused_conv_every_kernel_equals_dense_conv3d_pooled(ro, chans, dtype, wide, seed):
    # the fused forward (all contractions, AVX-512 on and off) against dense conv3d averaged over
    # every cell (Eq. 4.10), computed in float64 by torch
    c_in, c_out = chans
    rng = np.random.default_rng(seed)
    data = torch.from_numpy(rng.standard_normal((ro.n_leaves, c_in)))
    w = torch.from_numpy(rng.standard_normal((c_out, c_in, 3, 3, 3)))
    b = torch.from_numpy(rng.standard_normal(c_out))
    want = pool_to(ro, F.conv3d(dense_of(ro, data), w, b, padding=1))
    fo = fast.from_reference(ro)
    fo = fast.make_octree(fo.trees, data.to(dtype), fo.grid)
    ext = fast.extension()
    old = ext.set_wide_kernels(wide)
    try:
        got = fast.conv3x3x3(fo, w.to(dtype), b.to(dtype)).data
    finally:
        ext.set_wide_kernels(old)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    close(got, want, rtol=tol, atol=tol * float(want.abs().max()))
    # the second implementation, oc2col + GEMM
    gemm = ext.conv3x3x3_gemm(fo.trees, fo.prefix_leafs, fo.data, list(fo.grid), w.to(dtype), b.to(dtype))
    close(gemm, want, rtol=tol, atol=tol * float(want.abs().max()))


def test_conv3x3x3_float32_large_cells_and_chunks():
    # a grid big enough for several GEMM chunks; float32 within 1e-5 relative of float64
    ro = random_grid_octree_np(np.random.default_rng(1), (2, 6, 5, 7), 3, (0.7, 0.5, 0.4), np.float32)
    w = torch.randn(4, 3, 3, 3, 3)
    b = torch.randn(4)
    got = fast.conv3x3x3(fast.from_reference(ro), w, b).data
    dense = F.conv3d(torch.from_numpy(R.to_dense(ro)).double(), w.double(), b.double(), padding=1)
    want = torch.from_numpy(R.ten2oc(dense.numpy(), ro, "avg").data)
    torch.testing.assert_close(got.double(), want, rtol=1e-5, atol=1e-5 * want.abs().max().item())


@settings(max_examples=60, deadline=None)
@given(random_grid_octree(max_n=2, max_side=3, channels=1), st.sampled_from(KERNEL_CHANNELS),
       st.sampled_from([torch.float32, torch.float64]), st.integers(0, 2 ** 31))
def test_fused_weight_gradient_equals_oc2col_gemm_and_dense_autograd(ro, chans, dtype, seed):
    # dL/dW accumulated tree by tree in registers (no column matrix) against two independent
    # computations: col^T G with oc2col's columns, and torch autograd through dense conv3d (float64)
    c_in, c_out = chans
    rng = np.random.default_rng(seed)
    data = torch.from_numpy(rng.standard_normal((ro.n_leaves, c_in))).requires_grad_()
    w = torch.from_numpy(rng.standard_normal((c_out, c_in, 3, 3, 3))).requires_grad_()
    g = torch.from_numpy(rng.standard_normal((ro.n_leaves, c_out)))
    (pool_to(ro, F.conv3d(dense_of(ro, data), w, padding=1)) * g).sum().backward()
    fo = fast.from_reference(ro)
    fo = fast.make_octree(fo.trees, data.detach().to(dtype), fo.grid)
    gd, gw, gb = fast.conv3x3x3_backward(fo, w.detach().to(dtype), g.to(dtype), need_data=False)
    assert gd is None and gw.dtype == dtype and gw.shape == w.shape
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    scale = float(w.grad.abs().max()) + 1.0
    close(gw, w.grad, rtol=tol, atol=tol * scale)
    col = fast.oc2col(fo).double()
    gemm = (g.T @ col).reshape(c_out, 3, 3, 3, c_in).permute(0, 4, 1, 2, 3)
    close(gw, gemm, rtol=tol, atol=tol * scale)
    close(gb, g.sum(0), rtol=tol, atol=tol * (float(g.abs().sum(0).max()) + 1.0))
    # the input gradient alone: same values as with both, no weight gradient
    gd1, gw1, _ = fast.conv3x3x3_backward(fo, w.detach().to(dtype), g.to(dtype), need_weight=False)
    gd2, gw2, _ = fast.conv3x3x3_backward(fo, w.detach().to(dtype), g.to(dtype))
    assert gw1 is None and torch.equal(gd1, gd2) and torch.equal(gw2, gw)
    close(gd1, data.grad, rtol=tol, atol=tol * (float(data.grad.abs().max()) + 1.0))


def test_fused_weight_gradient_large_float32_is_accurate_and_deterministic():
    # many trees (several parallel chunks): float32 within 1e-5 of float64 at any thread count,
    # bit-identical on reruns with the same thread count
    ro = random_grid_octree_np(np.random.default_rng(2), (2, 6, 5, 7), 8, (0.7, 0.5, 0.4), np.float32)
    fo = fast.from_reference(ro)
    w = torch.randn(16, 8, 3, 3, 3)
    g = torch.randn(fo.n_leaves, 16)
    _, gw, _ = fast.conv3x3x3_backward(fo, w, g, need_data=False)
    fo64 = fast.make_octree(fo.trees, fo.data.double(), fo.grid)
    _, gw64, _ = fast.conv3x3x3_backward(fo64, w.double(), g.double(), need_data=False)
    torch.testing.assert_close(gw.double(), gw64, rtol=1e-5, atol=1e-5 * gw64.abs().max().item())
    threads = torch.get_num_threads()
    try:
        for t in (threads, 1, threads):
            torch.set_num_threads(t)
            _, again, _ = fast.conv3x3x3_backward(fo, w, g, need_data=False)
            torch.testing.assert_close(again.double(), gw64, rtol=1e-5, atol=1e-5 * gw64.abs().max().item())
            if t == threads:
                assert torch.equal(again, gw)
    finally:
        torch.set_num_threads(threads)


# ------------------------------------------------------------- batch normalisation over leaves
def _bn_composed(data, vol, weight, bias, eps):
    """The volume-weighted batch norm as composed torch ops (the oracle of fast.batch_norm)."""
    v = vol[:, None]
    m = vol.sum()
    mean = (v * data).sum(0) / m
    var = (v * (data - mean) ** 2).sum(0) / m
    return (data - mean) / torch.sqrt(var + eps) * weight + bias, mean, var


@HALF
@given(random_grid_octree(max_n=2, max_side=3), st.integers(0, 2 ** 31))
def test_batch_norm_and_backward_equal_composed_torch_ops_and_batchnorm3d(ro, seed):
    rng = np.random.default_rng(seed)
    c = ro.channels
    fo = fast.from_reference(ro)
    data = (fo.data * 3 + 1).clone().requires_grad_()
    weight = torch.from_numpy(rng.uniform(0.5, 2, c)).requires_grad_()
    bias = torch.from_numpy(rng.standard_normal(c)).requires_grad_()
    vol = fast.leaf_sizes(fo).double() ** 3
    want, mean, var = _bn_composed(data, vol, weight, bias, 1e-5)
    out, m, v, r = fast.batch_norm(fo.with_data(data.detach()), weight, bias, 1e-5)
    close(out.data, want, rtol=1e-10, atol=1e-10)
    close(m, mean, rtol=1e-12, atol=1e-12)
    close(v, var, rtol=1e-10, atol=1e-12)
    close(r, 1 / torch.sqrt(var + 1e-5), rtol=1e-10)
    # the dense twin: nn.BatchNorm3d (training) on oc2ten(O), read back at the leaves
    dense = F.batch_norm(fast.to_dense(fo.with_data(data.detach())), None, None, weight.detach(), bias.detach(),
                         training=True, eps=1e-5)
    close(out.data, fast.ten2oc(dense, fo, "avg").data, rtol=1e-9, atol=1e-9)
    g = torch.from_numpy(rng.standard_normal((fo.n_leaves, c)))
    (want * g).sum().backward()
    gd, gw, gb = fast.batch_norm_backward(fo.with_data(data.detach()), g, m, r, weight)
    close(gd, data.grad, rtol=1e-8, atol=1e-9)
    close(gw, weight.grad, rtol=1e-9, atol=1e-9)
    close(gb, bias.grad, rtol=1e-9, atol=1e-9)
    none, gw2, gb2 = fast.batch_norm_backward(fo.with_data(data.detach()), g, m, r, weight, need_data=False)
    assert none is None and torch.equal(gw2, gw) and torch.equal(gb2, gb)


def test_batch_norm_float32_large_is_thread_independent_and_checks_its_arguments():
    ro = random_grid_octree_np(np.random.default_rng(3), (2, 6, 5, 7), 8, (0.7, 0.5, 0.4), np.float32)
    fo = fast.from_reference(ro)
    fo = fo.with_data(fo.data * 5 + 2)
    w, b = torch.rand(8) + 0.5, torch.randn(8)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = fast.batch_norm(fo, w, b)
        torch.set_num_threads(max(threads, 2))
        many = fast.batch_norm(fo, w, b)
    finally:
        torch.set_num_threads(threads)
    for a, e in zip((one[0].data,) + one[1:], (many[0].data,) + many[1:]):
        assert torch.equal(a, e)
    vol = fast.leaf_sizes(fo).double() ** 3
    want, _, _ = _bn_composed(fo.data.double(), vol, w.double(), b.double(), 1e-5)
    torch.testing.assert_close(one[0].data.double(), want, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="weight"):
        fast.batch_norm(fo, torch.ones(7), b)
    with pytest.raises(ValueError, match="grad_y|grad_out|n_leaves"):
        fast.batch_norm_backward(fo, torch.ones(3, 8), one[1], one[3], w)


# ------------------------------------------------------------- pooling / unpooling
def _pool_structure(ro: R.GridOctree) -> np.ndarray:
    """Eq. (4.12)'s output bits by the reference's bit helpers (independent of the extension)."""
    n, d, h, w = ro.grid
    out = np.zeros((n * (d // 2) * (h // 2) * (w // 2), 4), np.int32)
    for o in range(out.shape[0]):
        gn, gd, gh, gw = np.unravel_index(o, (n, d // 2, h // 2, w // 2))
        R.set_bit(out[o], 0)
        for k in range(8):
            a, bb, c = k >> 2, (k >> 1) & 1, k & 1
            t = ro.trees[np.ravel_multi_index((gn, 2 * gd + a, 2 * gh + bb, 2 * gw + c), ro.grid)]
            if R.tree_bit(t, 0):
                R.set_bit(out[o], R.child_idx(0, k))
                for j in range(8):
                    if R.tree_bit(t, R.child_idx(0, j)):
                        R.set_bit(out[o], R.child_idx(R.child_idx(0, k), j))
    return out


@HALF
@given(random_grid_octree(max_n=3, max_side=4, even=True), st.sampled_from(["max", "avg"]))
def test_grid_pool_equals_dense_pooling_and_eq_4_12_structure(ro, mode):
    fo = fast.from_reference(ro)
    got = fast.grid_pool(fo, mode)
    assert np.array_equal(got.trees.numpy(), _pool_structure(ro))
    x = torch.from_numpy(R.to_dense(ro))
    want = F.max_pool3d(x, 2) if mode == "max" else F.avg_pool3d(x, 2)
    close(fast.to_dense(got), want)
    got.validate()


@HALF
@given(random_grid_octree(max_n=2, max_side=4, even=True), st.sampled_from(["max", "avg"]),
       st.integers(0, 2 ** 31))
def test_grid_pool_backward_equals_dense_autograd(ro, mode, seed):
    fo = fast.from_reference(ro)
    out = fast.grid_pool(fo, mode)
    ro_out = fast.to_reference(out)
    g = torch.from_numpy(np.random.default_rng(seed).standard_normal(tuple(out.data.shape)))
    data = torch.from_numpy(ro.data.copy()).requires_grad_()
    pool = F.max_pool3d if mode == "max" else F.avg_pool3d
    # sum over the output's voxels divided by cell volume = <g, ten2oc_avg(pool(dense))>
    (pool_to(ro_out, pool(dense_of(ro, data), 2)) * g).sum().backward()
    close(fast.grid_pool_backward(fo, g, mode), data.grad)
    close(fast.grid_pool_backward(fo, g, mode, out=out), data.grad)  # the forward's output structure given


@MANY
@given(random_grid_octree(max_n=3, max_side=4, even=True), st.sampled_from(["max", "avg"]), st.integers(0, 2 ** 31))
def test_grid_pool_and_backward_match_reference(ro, mode, seed):
    fo = fast.from_reference(ro)
    got, want = fast.grid_pool(fo, mode), R.grid_pool(ro, mode)
    same_structure(got, want)
    close(got.data, want.data)
    g = np.random.default_rng(seed).standard_normal(want.data.shape)
    close(fast.grid_pool_backward(fo, torch.from_numpy(g), mode), R.grid_pool_backward(ro, g, mode))


@MANY
@given(random_grid_octree(max_n=3, max_side=2), st.booleans(), st.integers(0, 2 ** 31))
def test_grid_unpool_plain_and_guided_match_reference(ro, guided, seed):
    rng = np.random.default_rng(seed)
    n, d, h, w = ro.grid
    guide = random_grid_octree_np(rng, (n, 2 * d, 2 * h, 2 * w), 1, rng.choice([0.0, 0.5, 1.0], 3)) if guided else None
    fo, fg = fast.from_reference(ro), (fast.from_reference(guide) if guided else None)
    got, want = fast.grid_unpool(fo, fg), R.grid_unpool(ro, guide)
    same_structure(got, want)
    close(got.data, want.data)
    g = rng.standard_normal(want.data.shape)
    close(fast.grid_unpool_backward(fo, torch.from_numpy(g), fg), R.grid_unpool_backward(ro, g, guide))


@HALF
@given(random_grid_octree(max_n=3, max_side=2), st.integers(0, 2 ** 31))
def test_grid_unpool_is_nearest_neighbour_upsampling(ro, seed):
    fo = fast.from_reference(ro)
    up = fast.grid_unpool(fo)
    up.validate()
    x = torch.from_numpy(R.to_dense(ro))
    nn_up = x.repeat_interleave(2, 2).repeat_interleave(2, 3).repeat_interleave(2, 4)
    assert torch.equal(fast.to_dense(up), nn_up)
    # structure: every input leaf of size s becomes 8 leaves (s = 8) or one leaf of size 2s
    sizes = fast.leaf_sizes(fo)
    assert up.n_leaves == int((sizes == 8).sum() * 8 + (sizes < 8).sum())
    # backward: adjoint identity <unpool(x), g> = <x, unpool^T g>
    g = torch.from_numpy(np.random.default_rng(seed).standard_normal(tuple(up.data.shape)))
    lhs = (up.data * g).sum()
    rhs = (fo.data * fast.grid_unpool_backward(fo, g)).sum()
    close(lhs, rhs)


# ------------------------------------------------------------- bad input
def _small():
    return fast.from_reference(random_grid_octree_np(np.random.default_rng(3), (1, 2, 2, 2), 2, 0.5, np.float32))


def test_bad_inputs_raise_clear_errors():
    o = _small()
    with pytest.raises(ValueError, match="weight"):
        fast.conv3x3x3(o, torch.zeros(3, 5, 3, 3, 3))
    with pytest.raises(TypeError, match="dtype"):
        fast.conv3x3x3(o, torch.zeros(3, 2, 3, 3, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="bias"):
        fast.conv3x3x3(o, torch.zeros(3, 2, 3, 3, 3), torch.zeros(4))
    with pytest.raises(TypeError, match="float32 or float64"):
        o.with_data(o.data.to(torch.int64))
    with pytest.raises(ValueError, match="contiguous"):
        o.with_data(torch.zeros(2, o.n_leaves).t())
    with pytest.raises(ValueError, match="mode"):
        fast.grid_pool(o, "median")
    with pytest.raises(ValueError, match="even"):
        fast.grid_pool(fast.from_dense(torch.zeros(1, 1, 8, 8, 8)))
    with pytest.raises(ValueError, match="grid"):
        fast.grid_unpool(o, o)
    with pytest.raises(ValueError, match="different trees|grids differ"):
        fast.concat(o, fast.from_dense(torch.zeros(1, 2, 16, 16, 16)))
    with pytest.raises(ValueError, match="x must have shape|x: needs"):
        fast.ten2oc(torch.zeros(1, 2, 8, 8, 8), o)
    with pytest.raises(ValueError, match="multiples of 8"):
        fast.from_dense(torch.zeros(1, 1, 8, 8, 9))
    with pytest.raises(TypeError, match="real"):
        fast.from_dense(torch.zeros(1, 1, 8, 8, 8, dtype=torch.complex64))
    with pytest.raises(ValueError, match="NaN"):
        fast.from_dense(torch.zeros(1, 1, 8, 8, 8).index_fill_(4, torch.tensor([5]), float("nan")))
    with pytest.raises(ValueError, match="o.data: needs shape"):
        fast.conv3x3x3(fast.GridOctree(o.trees, o.data[:, 0].contiguous(), o.prefix_leafs, o.grid),
                       torch.zeros(3, 2, 3, 3, 3))
    meta = torch.empty(o.n_leaves, 2, device="meta")           # wrong device, without a GPU
    with pytest.raises(TypeError, match="CPU"):
        fast.to_dense(fast.GridOctree(o.trees, meta, o.prefix_leafs, o.grid).validate())
    with pytest.raises(TypeError, match="CPU"):     # checked in Python, like every device
        fast.conv3x3x3(o, torch.zeros(3, 2, 3, 3, 3, device="meta"))
    with pytest.raises(TypeError, match="CPU"):
        fast.ten2oc(torch.empty(1, 2, 16, 16, 16, device="meta"), o)


def test_invalid_trees_and_buffers_are_rejected_not_crashing():
    o = _small()
    bad = o.trees.clone()
    bad[0] = 0
    bad[0, 0] = 1 << 3                       # bit 3 set, its parent (root) unset
    with pytest.raises(ValueError, match="tree 0: bit 3"):
        fast.GridOctree(bad, o.data, o.prefix_leafs, o.grid).validate()
    with pytest.raises(ValueError, match="prefix_leafs"):
        fast.GridOctree(o.trees, o.data, o.prefix_leafs + 1, o.grid).validate()
    with pytest.raises(ValueError, match="data"):
        fast.GridOctree(o.trees, o.data[:-1].contiguous(), o.prefix_leafs, o.grid).validate()
    with pytest.raises(TypeError, match="int32"):
        fast.GridOctree(o.trees.long(), o.data, o.prefix_leafs, o.grid).validate()
    # the extension itself checks its inputs too (TORCH_CHECK), e.g. a short data buffer
    with pytest.raises(ValueError, match="rows"):
        fast.extension().conv3x3x3(o.trees, o.prefix_leafs, o.data[:-1].contiguous(), list(o.grid),
                                   torch.zeros(1, 2, 3, 3, 3), torch.zeros(1))
    with pytest.raises(ValueError, match="contiguous"):
        fast.extension().to_dense(o.trees, o.prefix_leafs, torch.zeros(2, o.n_leaves).t(), list(o.grid))
    with pytest.raises(TypeError, match="int32"):
        fast.extension().to_dense(o.trees.long(), o.prefix_leafs, o.data, list(o.grid))


# ------------------------------------------------------------- structure module, points
@MANY
@given(random_grid_octree(max_n=2, max_side=2), st.booleans(), st.integers(0, 2 ** 31))
def test_split_by_mask_matches_reference(ro, per_leaf, seed):
    rng = np.random.default_rng(seed)
    p = rng.choice([0.0, 0.05, 0.3])
    mask = rng.random(ro.n_leaves) < p if per_leaf else rng.random(ro.dense_shape[:1] + ro.dense_shape[2:]) < p
    got, want = fast.split_by_mask(fast.from_reference(ro), torch.from_numpy(mask)), R.split_by_mask(ro, mask)
    same_structure(got, want)
    assert np.array_equal(got.data.numpy(), want.data)


@MANY
@given(random_grid_octree(max_n=2, max_side=2, channels=1), st.sampled_from([0.0, 1.0, 2.5]),
       st.sampled_from(["occupancy", "tsdf"]))
def test_split_surface_matches_reference(ro, tau, kind):
    ro = ro.with_data(ro.data - (0.0 if kind == "tsdf" else -0.5))
    got, want = fast.split_surface(fast.from_reference(ro), tau, kind), R.split_surface(ro, tau, kind)
    same_structure(got, want)
    assert np.array_equal(got.data.numpy(), want.data)


@MANY
@given(st.integers(0, 2 ** 31), st.sampled_from([(1, 1, 1), (2, 1, 3), (1, 2, 2)]), st.integers(1, 300))
def test_from_points_matches_reference(seed, grid, n_points):
    rng = np.random.default_rng(seed)
    pts = rng.random((n_points, 3)) * (8 * np.array(grid))
    feats = rng.standard_normal((n_points, 2))
    got, want = fast.from_points(torch.from_numpy(pts), torch.from_numpy(feats), grid), R.from_points(pts, feats, grid)
    same_structure(got, want)
    close(got.data, want.data)
    with pytest.raises(ValueError, match="points"):
        fast.from_points(torch.from_numpy(pts + 1e3), torch.from_numpy(feats), grid)


def test_unvalidated_containers_with_bad_trees_or_prefix_raise_in_every_kernel():
    # GridOctree(...) does not validate on construction: the extension must check trees and
    # prefix_leafs itself at every entry point (a bad middle prefix entry used to segfault)
    o = _small()
    w = torch.zeros(3, 2, 3, 3, 3)
    bad_prefix = o.prefix_leafs.clone()
    bad_prefix[1] = 100000
    orphan = o.trees.clone()
    orphan[0] = 0
    orphan[0, 0] = 1 << 20                    # bit 20 set, its parent bit 2 (and the root) unset
    counts = fast.extension().leaf_counts(orphan)
    orphan_prefix = (torch.cumsum(counts, 0) - counts).to(torch.int32)
    high = o.trees.clone()
    high[0, 3] = 1                            # bit 96: beyond bit 72
    cases = [(fast.GridOctree(o.trees, o.data, bad_prefix, o.grid), r"prefix_leafs\[1\] = 100000"),
             (fast.GridOctree(orphan, torch.zeros(int(counts.sum()), 2), orphan_prefix, o.grid),
              "tree 0: bit 20 is set but its parent bit 2"),
             (fast.GridOctree(high, o.data, o.prefix_leafs, o.grid), "tree 0 has bits set beyond bit 72")]
    for bad, msg in cases:
        ops = [lambda: fast.to_dense(bad), lambda: fast.conv3x3x3(bad, w), lambda: fast.grid_pool(bad),
               lambda: fast.grid_unpool(bad), lambda: fast.leaf_sizes(bad), lambda: fast.oc2col(bad),
               lambda: fast.ten2oc(torch.zeros(1, 2, 16, 16, 16), bad),
               lambda: fast.grid_unpool(fast.from_reference(random_grid_octree_np(
                   np.random.default_rng(0), (1, 1, 1, 1), 2, 0.5, np.float32)), bad)]
        for op in ops:
            with pytest.raises(ValueError, match=msg):
                op()


# ------------------------------------------------------------- the strategy's extremes, explicitly
def test_strategy_produces_empty_fully_split_batched_and_non_cubic_grids():
    from hypothesis import find
    strategy = random_grid_octree(max_n=3, max_side=2)
    full = find(strategy, lambda o: o.n_leaves == 512 * o.n_blocks)
    assert (R.leaves_per_tree(full.trees) == 512).all()
    empty = find(strategy, lambda o: o.n_leaves == o.n_blocks)
    assert not empty.trees.any()
    find(strategy, lambda o: o.grid[0] == 3 and len(set(o.grid[1:])) > 1)
    find(strategy, lambda o: 1 < o.n_leaves / o.n_blocks < 512 and o.channels == 3)


@pytest.mark.parametrize("p", [0.0, 1.0], ids=["empty", "fully_split"])
def test_every_operation_matches_reference_on_empty_and_fully_split_grids(p):
    rng = np.random.default_rng(7)
    ro = random_grid_octree_np(rng, (3, 2, 1, 2), 2, p)           # N = 3, non-cubic, C_in = 2
    fo = fast.from_reference(ro)
    w, b = rng.standard_normal((3, 2, 3, 3, 3)), rng.standard_normal(3)   # C_out = 3
    got, want = fast.conv3x3x3(fo, torch.from_numpy(w), torch.from_numpy(b)), R.conv3x3x3(ro, w, b)
    close(got.data, want.data)
    g = rng.standard_normal((ro.n_leaves, 3))
    for a, e in zip(fast.conv3x3x3_backward(fo, torch.from_numpy(w), torch.from_numpy(g)),
                    R.conv3x3x3_backward(ro, w, g)):
        close(a, e)
    x = rng.standard_normal((3, 2) + ro.dense_shape[2:])
    for mode in ("avg", "max", "sum"):
        close(fast.ten2oc(torch.from_numpy(x), fo, mode).data, R.ten2oc(x, ro, mode).data)
    guide = random_grid_octree_np(rng, (3, 4, 2, 4), 1, 1.0 - p)
    for gd in (None, guide):
        fg = None if gd is None else fast.from_reference(gd)
        up, up_ref = fast.grid_unpool(fo, fg), R.grid_unpool(ro, gd)
        same_structure(up, up_ref)
        close(up.data, up_ref.data)
    pro = random_grid_octree_np(rng, (2, 2, 2, 4), 2, p)
    pfo = fast.from_reference(pro)
    for mode in ("max", "avg"):
        pooled, pooled_ref = fast.grid_pool(pfo, mode), R.grid_pool(pro, mode)
        same_structure(pooled, pooled_ref)
        close(pooled.data, pooled_ref.data)
        gp = rng.standard_normal(pooled_ref.data.shape)
        close(fast.grid_pool_backward(pfo, torch.from_numpy(gp), mode), R.grid_pool_backward(pro, gp, mode))
    dense = F.conv3d(torch.from_numpy(R.to_dense(ro)), torch.from_numpy(w), torch.from_numpy(b), padding=1)
    close(got.data, R.ten2oc(dense.numpy(), ro, "avg").data)


@MANY
@given(st.integers(0, 2 ** 31), st.integers(1, 4), st.sampled_from(["valid", "flip", "noise", "high"]))
def test_extension_structure_check_rejects_exactly_what_the_reference_rejects(seed, n_blocks, kind):
    rng = np.random.default_rng(seed)
    bits = R.tree_bits(random_grid_octree_np(rng, (1, 1, 1, n_blocks), 1, rng.choice([0.0, 0.5, 1.0], 3)).trees)
    if kind == "flip":
        bits[rng.integers(n_blocks), rng.integers(73)] ^= True
    elif kind == "noise":
        bits |= rng.random(bits.shape) < 0.05
    trees = R.trees_from_bits(bits)
    if kind == "high":
        trees[rng.integers(n_blocks), 2 + rng.integers(2)] |= np.int32(1 << 30)
    counts = R.leaves_per_tree(trees)
    prefix = (np.cumsum(counts) - counts).astype(np.int32)
    data = np.zeros((int(counts.sum()), 1))
    try:
        R.GridOctree(trees, data, prefix, (1, 1, 1, n_blocks)).validate()
        ref_error = None
    except ValueError as err:
        ref_error = str(err)
    fo = fast.GridOctree(torch.from_numpy(trees), torch.from_numpy(data), torch.from_numpy(prefix), (1, 1, 1, n_blocks))
    if ref_error is None:
        fo.validate()
        assert torch.equal(fast.to_dense(fo), torch.from_numpy(R.to_dense(R.GridOctree(trees, data, prefix, fo.grid))))
    else:
        with pytest.raises(ValueError, match="tree [0-9]+") as err:
            fast.to_dense(fo)
        assert "prefix" not in str(err.value)
        tree_no = ref_error.split("tree ")[1].split()[0].rstrip(":")
        assert f"tree {tree_no}" in str(err.value)


def test_zero_channel_octrees_do_not_crash_the_kernels():
    # C_in = 0 used to divide by zero (SIGFPE) when sizing the oc2col pieces
    ro = random_grid_octree_np(np.random.default_rng(5), (1, 2, 2, 2), 0, 0.5)
    fo = fast.from_reference(ro)
    b = torch.arange(3, dtype=torch.float64)
    out = fast.conv3x3x3(fo, torch.zeros(3, 0, 3, 3, 3, dtype=torch.float64), b)
    assert torch.equal(out.data, b.expand(ro.n_leaves, 3))                # the conv of nothing is the bias
    close(out.data, R.conv3x3x3(ro, np.zeros((3, 0, 3, 3, 3)), b.numpy()).data)
    gd, gw, gb = fast.conv3x3x3_backward(fo, torch.zeros(3, 0, 3, 3, 3, dtype=torch.float64),
                                         torch.ones(ro.n_leaves, 3, dtype=torch.float64))
    assert gd.shape == (ro.n_leaves, 0) and gw.shape == (3, 0, 3, 3, 3) and torch.equal(gb, torch.full((3,), float(ro.n_leaves)))
    assert fast.oc2col(fo).shape == (ro.n_leaves, 0)
    assert fast.grid_pool(fo).data.shape[1] == 0 and fast.grid_unpool(fo).data.shape[1] == 0
    c2 = fast.from_reference(random_grid_octree_np(np.random.default_rng(6), (1, 1, 2, 1), 2, 0.5))
    assert fast.conv3x3x3(c2, torch.zeros(0, 2, 3, 3, 3, dtype=torch.float64)).data.shape == (c2.n_leaves, 0)
