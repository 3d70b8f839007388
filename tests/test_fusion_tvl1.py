"""TV-L1 fusion: the histogram prox, the primal-dual gap, and a 1-D linear-programming oracle."""
import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st
from scipy.optimize import linprog

from thesislib.fusion import tvl1 as T

C = torch.linspace(-1.0, 1.0, 10, dtype=torch.float64)


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.01, 3.0))
def test_prox_is_the_minimiser_of_its_objective(seed, step):
    g = torch.Generator().manual_seed(seed)
    h = torch.rand(10, 7, generator=g, dtype=torch.float64) * (torch.rand(10, 7, generator=g) > 0.4)
    v = (torch.randn(7, generator=g, dtype=torch.float64) * 2).clamp(-4, 4)
    u = T.prox_histogram_l1(v, step, h, C, lam=0.7)
    grid = torch.linspace(-8, 8, 32001, dtype=torch.float64)
    for i in range(7):
        obj = (grid - v[i]) ** 2 / (2 * step) + 0.7 * (h[:, i][None] * (grid[:, None] - C[None]).abs()).sum(1)
        u_i = torch.tensor(float(u[i]), dtype=torch.float64)
        val = (u_i - v[i]) ** 2 / (2 * step) + 0.7 * (h[:, i] * (u_i - C).abs()).sum()
        assert float(val) <= float(obj.min()) + 1e-9
        assert abs(float(grid[obj.argmin()]) - float(u[i])) < 1e-3


def test_prox_without_votes_is_the_identity():
    v = torch.randn(5, dtype=torch.float64)
    assert torch.allclose(T.prox_histogram_l1(v, 0.5, torch.zeros(10, 5, dtype=torch.float64), C), v)


def test_primal_dual_gap_closes_on_a_small_grid():
    g = torch.Generator().manual_seed(1)
    h = torch.rand(10, 6, 6, 6, generator=g, dtype=torch.float64) + 0.05
    lam = 0.05            # TV matters: the solution is far from the voxelwise medians
    u, y = T.tvl1_histogram(h, C, lam, 1500, return_dual=True, dtype=torch.float64)
    e, d = T.tvl1_energy(u, h, C, lam), T.tvl1_dual_bound(y, h, C, lam)
    assert d <= e + 1e-9
    assert (e - d) / e < 1e-4
    u0 = (h * C.reshape(-1, 1, 1, 1)).sum(0) / h.sum(0)
    assert e < T.tvl1_energy(u0, h, C, lam) - 1e-3


def _lp_1d(h, c, lam):
    """min sum |u_{i+1} - u_i| + lam sum_ik h_ik |u_i - c_k| as an LP (u, s_i, t_ik)."""
    k, n = h.shape
    nv = n + (n - 1) + n * k
    cost = np.concatenate([np.zeros(n), np.ones(n - 1), lam * h.T.ravel()])
    a, b = [], []
    for i in range(n - 1):            # |u_{i+1} - u_i| <= s_i
        for sgn in (1, -1):
            row = np.zeros(nv)
            row[i + 1], row[i], row[n + i] = sgn, -sgn, -1
            a.append(row)
            b.append(0.0)
    for i in range(n):                # |u_i - c_k| <= t_ik
        for j in range(k):
            for sgn in (1, -1):
                row = np.zeros(nv)
                row[i], row[2 * n - 1 + i * k + j] = sgn, -1
                a.append(row)
                b.append(sgn * c[j])
    bounds = [(None, None)] * n + [(0, None)] * (nv - n)
    res = linprog(cost, A_ub=np.array(a), b_ub=np.array(b), bounds=bounds, method="highs")
    assert res.status == 0
    return res.fun


def test_matches_a_linear_program_in_one_dimension():
    rng = np.random.default_rng(3)
    h = rng.random((10, 12)) * (rng.random((10, 12)) > 0.5)
    h[:, 4] = 0                                  # a voxel without votes: TV fills it in
    lam = 0.3
    u = T.tvl1_histogram(torch.from_numpy(h[:, :, None, None]), C, lam, 2500, dtype=torch.float64)
    e = T.tvl1_energy(u, torch.from_numpy(h[:, :, None, None]), C, lam)
    assert e == pytest.approx(_lp_1d(h, C.numpy(), lam), rel=1e-6, abs=1e-9)


def test_consistent_votes_give_that_value_and_bad_input_is_named():
    h = torch.zeros(10, 4, 4, 4, dtype=torch.float64)
    h[7] = 2.0
    u = T.tvl1_histogram(h, C, 1.0, 50, dtype=torch.float64)
    assert torch.allclose(u, torch.full_like(u, float(C[7])), atol=1e-9)
    with pytest.raises(ValueError, match="lam"):
        T.tvl1_histogram(h, C, 0.0, 5)
    with pytest.raises(ValueError, match="hist"):
        T.tvl1_histogram(h[:9], C, 1.0, 5)
    with pytest.raises(ValueError, match="centers"):
        T.tvl1_histogram(h, C.flip(0), 1.0, 5)
    assert T.STEP ** 2 * 12 < 1
