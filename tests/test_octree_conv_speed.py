"""The fast paths of the octree convolution against dense conv3d (Eq. 4.10 and its gradients).

The fused kernels take shortcuts for common cases: contractions compiled for C_in in
{1, 8, 16, 32, 64} with packed weights (C_out a multiple of the vector width), and the closed-form
column of an unsplit tree whose 26 neighbours are unsplit too (27 constant blocks, no patch).
Each must equal the definition: conv3d of the dense input averaged over every cell, and torch
autograd through that for dL/dW and dL/dO.  The structure below has all three kinds of tree
(split, unsplit next to a split one, unsplit among unsplit ones), which the test checks first.

Thesis: §4.3.1.2, Eq. (4.10), Fig. 4.8
"""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from octree_strategies import random_grid_octree_np
from test_octree_fast import dense_of, pool_to  # oc2ten / ten2oc(avg) as differentiable torch ops
from thesislib.octree import fast
from thesislib.octree import reference as R

# fixed channel counts with packed and unpacked C_out, and unfixed C_in (2, 4, 5) for contrast
CHANNELS = [(1, 8), (2, 8), (4, 16), (8, 8), (8, 12), (16, 32), (32, 64), (64, 8), (5, 8)]


@pytest.fixture(scope="module")
def structure() -> R.GridOctree:
    ro = random_grid_octree_np(np.random.default_rng(0), (1, 4, 4, 6), 1, (0.1, 0.5, 0.5), np.float64)
    split = (ro.trees[:, 0] & 1).astype(bool).reshape(4, 4, 6)
    pad = np.pad(split, 1)
    near = np.zeros_like(split)
    for e in np.ndindex(3, 3, 3):
        if e != (1, 1, 1):
            near |= pad[e[0]:e[0] + 4, e[1]:e[1] + 4, e[2]:e[2] + 6]
    kinds = (split.sum(), (~split & near).sum(), (~split & ~near).sum())
    assert min(kinds) > 0, kinds  # split, unsplit beside a split tree, unsplit among unsplit ones
    return ro


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("c_in,c_out", CHANNELS)
def test_conv_and_gradients_equal_dense_conv3d(structure, c_in, c_out, dtype):
    ro = structure
    rng = np.random.default_rng(c_in * 100 + c_out)
    data = torch.from_numpy(rng.standard_normal((ro.n_leaves, c_in))).requires_grad_()
    w = torch.from_numpy(rng.standard_normal((c_out, c_in, 3, 3, 3))).requires_grad_()
    b = torch.from_numpy(rng.standard_normal(c_out))
    g = torch.from_numpy(rng.standard_normal((ro.n_leaves, c_out)))
    want = pool_to(ro, F.conv3d(dense_of(ro, data), w, b, padding=1))
    (want * g).sum().backward()
    fo = fast.from_reference(ro)
    fo = fast.make_octree(fo.trees, data.detach().to(dtype), fo.grid)
    got = fast.conv3x3x3(fo, w.detach().to(dtype), b.to(dtype)).data
    gd, gw, gb = fast.conv3x3x3_backward(fo, w.detach().to(dtype), g.to(dtype))
    tol = 1e-12 if dtype == torch.float64 else 2e-5
    for a, e in ((got, want.detach()), (gd, data.grad), (gw, w.grad), (gb, g.sum(0))):
        assert a.dtype == dtype and a.shape == e.shape
        torch.testing.assert_close(a.double(), e, rtol=tol, atol=tol * (float(e.abs().max()) + 1.0))
