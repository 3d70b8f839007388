"""Octree 3x3x3 convolution (Eq. 4.10, Fig. 4.8): oracles, decomposition, counts, gradients."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st
from scipy import ndimage

from octree_strategies import random_grid_octree, random_grid_octree_np
from thesislib.octree import reference as R
from thesislib.octree.reference import conv as C

SETTINGS = settings(max_examples=15, deadline=None)


def dense_conv_oracle(x: np.ndarray, weight: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """Zero-padded 3³ cross-correlation with scipy.ndimage (independent of torch and the octree)."""
    n, c_in = x.shape[:2]
    out = np.zeros((n, weight.shape[0]) + x.shape[2:])
    for i in range(n):
        for co in range(weight.shape[0]):
            out[i, co] = bias[co] + sum(ndimage.correlate(x[i, ci], weight[co, ci], mode="constant")
                                        for ci in range(c_in))
    return out


def _weights(seed: int, c_out: int, c_in: int):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((c_out, c_in, 3, 3, 3)), rng.standard_normal(c_out)


@SETTINGS
@given(random_grid_octree(max_n=3, max_side=2, min_n=2), st.integers(1, 4), st.integers(0, 99))
def test_conv_equals_dense_conv_through_oc2ten_ten2oc(o, c_out, seed):
    weight, bias = _weights(seed, c_out, o.channels)
    expected = R.ten2oc(dense_conv_oracle(R.to_dense(o), weight, bias), o, "avg").data
    np.testing.assert_allclose(C.conv3x3x3(o, weight, bias).data, expected, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(C.conv3x3x3_literal(o, weight, bias).data, expected, rtol=1e-10, atol=1e-10)


def test_conv_non_cubic_channels_differ_against_torch():
    o = random_grid_octree_np(np.random.default_rng(5), (2, 1, 2, 3), 3, (1.0, 0.6, 0.3))
    weight, bias = _weights(6, 2, 3)
    dense = torch.nn.functional.conv3d(torch.from_numpy(R.to_dense(o)), torch.from_numpy(weight),
                                       torch.from_numpy(bias), padding=1).numpy()
    np.testing.assert_allclose(C.conv3x3x3(o, weight, bias).data, R.ten2oc(dense, o, "avg").data,
                               rtol=1e-10, atol=1e-10)


def test_conv_float32_preserved():
    o = random_grid_octree_np(np.random.default_rng(0), (2, 1, 1, 2), 2, 0.5, np.float32)
    weight, bias = _weights(1, 3, 2)
    out = C.conv3x3x3(o, weight.astype(np.float32), bias.astype(np.float32))
    assert out.data.dtype == np.float32 and out.channels == 3
    np.testing.assert_allclose(out.data, C.conv3x3x3_literal(o, weight, bias).data, rtol=1e-4, atol=1e-4)


# ------------------------------------------------------------- Fig. 4.8 on one cell
@pytest.mark.parametrize("s", [1, 2, 4, 8])
def test_cell_decomposition_equals_naive(s):
    rng = np.random.default_rng(s)
    nb = rng.standard_normal((2, s + 2, s + 2, s + 2))
    nb[:, 1:s + 1, 1:s + 1, 1:s + 1] = rng.standard_normal((2, 1, 1, 1))
    weight, bias = _weights(s, 3, 2)
    naive = C.conv3x3x3_cell_literal(nb, weight, bias)
    np.testing.assert_allclose(C.conv3x3x3_cell(nb, weight, bias), naive, rtol=1e-12, atol=1e-12)
    # and the dense oracle, averaged over the cell
    dense = dense_conv_oracle(nb[None], weight, bias)[0, :, 1:s + 1, 1:s + 1, 1:s + 1]
    np.testing.assert_allclose(naive, dense.mean(axis=(1, 2, 3)), rtol=1e-12, atol=1e-12)


def test_multiplication_count_reproduces_thesis():
    count = C.conv3x3x3_mult_count(8)
    assert count["naive"] == 13824 == 8 ** 3 * 27
    assert count["efficient"] == 3203
    assert (count["constant"], count["corners"], count["edges"], count["faces"]) == \
        (27, 8 * 19, 12 * 6 * 15, 6 * 6 ** 2 * 9)
    assert round(100 * count["ratio"], 2) == 23.17
    assert C.conv3x3x3_mult_count(4)["efficient"] == 27 + 8 * 19 + 12 * 2 * 15 + 6 * 4 * 9
    # counts scale with the channels: C_out * C_in per kernel application
    counter = C.MultiplicationCounter()
    nb = np.zeros((2, 4, 4, 4))
    C.conv3x3x3_cell(nb, np.zeros((3, 2, 3, 3, 3)), counter=counter)
    assert counter.total == 6 * C.conv3x3x3_mult_count(2)["efficient"]


def test_cell_input_errors():
    with pytest.raises(ValueError, match="constant"):
        C.conv3x3x3_cell(np.random.default_rng(0).standard_normal((1, 4, 4, 4)), np.zeros((1, 1, 3, 3, 3)))
    with pytest.raises(ValueError, match="weight"):
        C.conv3x3x3_cell(np.zeros((2, 4, 4, 4)), np.zeros((1, 1, 3, 3, 3)))
    with pytest.raises(ValueError, match="cell_size"):
        C.conv3x3x3_mult_count(0)


# ------------------------------------------------------------- gradients
@settings(max_examples=8, deadline=None)
@given(random_grid_octree(max_n=2, max_side=2, min_n=2), st.integers(1, 3), st.integers(0, 99))
def test_backward_matches_torch_autograd_of_dense_oracle(o, c_out, seed):
    weight, bias = _weights(seed, c_out, o.channels)
    g = np.random.default_rng(seed + 1).standard_normal((o.n_leaves, c_out))
    gd, gw, gb = C.conv3x3x3_backward(o, weight, g)
    x = torch.from_numpy(R.to_dense(o)).requires_grad_()
    w = torch.from_numpy(weight).requires_grad_()
    b = torch.from_numpy(bias).requires_grad_()
    y = torch.nn.functional.conv3d(x, w, b, padding=1)
    y.backward(torch.from_numpy(R.ten2oc_backward(y.detach().numpy(), o, g, "avg")))
    np.testing.assert_allclose(gw, w.grad.numpy(), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(gb, b.grad.numpy(), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(gd, R.to_dense_backward(o, x.grad.numpy()), rtol=1e-9, atol=1e-9)

    # the fast path's flags: an entry not asked for is None, the others are unchanged
    gd2, gw2, gb2 = C.conv3x3x3_backward(o, weight, g, need_data=False)
    assert gd2 is None and np.array_equal(gw2, gw) and np.array_equal(gb2, gb)
    gd3, gw3, _ = C.conv3x3x3_backward(o, weight, g, need_weight=False)
    assert gw3 is None and np.array_equal(gd3, gd)


def test_backward_numeric_differences():
    o = random_grid_octree_np(np.random.default_rng(11), (2, 1, 1, 2), 2, (1.0, 0.5, 0.5))
    weight, bias = _weights(12, 3, 2)
    g = np.random.default_rng(13).standard_normal((o.n_leaves, 3))
    gd, gw, gb = C.conv3x3x3_backward(o, weight, g)

    def loss(data=o.data, w=weight, b=bias):
        return float(np.sum(C.conv3x3x3(o.with_data(data), w, b).data * g))

    eps, rng = 1e-6, np.random.default_rng(14)
    for _ in range(6):
        i, c = rng.integers(o.n_leaves), rng.integers(2)
        d = np.zeros_like(o.data); d[i, c] = eps
        assert abs((loss(data=o.data + d) - loss(data=o.data - d)) / (2 * eps) - gd[i, c]) < 1e-6
        k = tuple(rng.integers(0, s) for s in weight.shape)
        dw = np.zeros_like(weight); dw[k] = eps
        assert abs((loss(w=weight + dw) - loss(w=weight - dw)) / (2 * eps) - gw[k]) < 1e-6
    db = np.zeros(3); db[1] = eps
    assert abs((loss(b=bias + db) - loss(b=bias - db)) / (2 * eps) - gb[1]) < 1e-6


def test_conv_bad_inputs():
    o = random_grid_octree_np(np.random.default_rng(0), (1, 1, 1, 1), 2, 0.5)
    with pytest.raises(ValueError, match=r"weight: needs shape \(C_out, 2, 3, 3, 3\)"):
        C.conv3x3x3(o, np.zeros((3, 1, 3, 3, 3)))
    with pytest.raises(ValueError, match="bias"):
        C.conv3x3x3_literal(o, np.zeros((3, 2, 3, 3, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="grad_out"):
        C.conv3x3x3_backward(o, np.zeros((3, 2, 3, 3, 3)), np.zeros((o.n_leaves, 2)))
