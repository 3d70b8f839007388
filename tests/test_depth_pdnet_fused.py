"""PD-Net's fused unrolled stack (thesislib.variational.unrolled._UnrolledNL, §3.3.2, Eq. 3.32-3.36).

The non-local models run their K primal-dual steps as one autograd node with a hand-written
backward; here it is checked against autograd through the per-edge operators (the layer's
``_run`` path, the old implementation), by gradcheck, and its shifted-difference operator
against the definition of the non-local gradient.
"""
import pytest
import torch

from thesislib.variational import nonlocal_grad as NL
from thesislib.variational.unrolled import (UnrolledPrimalDual, _edge_mask, _shift_diff,
                                            _shift_diff_adjoint, _UnrolledNL)


@pytest.mark.parametrize("n", [3, 5, 7, 9])
def test_masked_shift_difference_is_the_nonlocal_gradient_and_adjoint(n):
    """M ⊙ D = ∇_N exactly; ⟨D u, q⟩ = ⟨u, Dᵀ q⟩; Dᵀ(M ⊙ q) = ∇_Nᵀ q (also when n > H, W)."""
    g = torch.Generator().manual_seed(n)
    for H, W in ((9, 11), (3, 2)):
        u = torch.randn(2, H, W, dtype=torch.float64, generator=g)
        q = torch.randn(2, (n * n - 1) // 2, H, W, dtype=torch.float64, generator=g)
        M = _edge_mask(n, H, W, torch.float64, "cpu")
        assert torch.equal(_shift_diff(u, n) * M, NL.nonlocal_grad(u, n))
        assert set(M.unique().tolist()) <= {0.0, 1.0}
        lhs, rhs = (_shift_diff(u, n) * q).sum(), (u * _shift_diff_adjoint(q, n)).sum()
        assert abs(float(lhs - rhs)) < 1e-12 * float(q.abs().sum() * u.abs().max())
        torch.testing.assert_close(_shift_diff_adjoint(q * M, n), NL.nonlocal_grad_adjoint(q, n),
                                   rtol=0, atol=1e-13)


def _grads(layer, f, w, c, fused: bool, K):
    for t in (f, w):
        if t is not None:
            t.grad = None
    layer.zero_grad()
    if fused:
        u = layer(f, w, n_iter=K)
    else:  # autograd through the per-edge operators and the public step (the old path)
        (u, _), = layer._run(f, w, None, (K,)).values()
    (u * c).sum().backward()
    return [u.detach()] + [t.grad.clone() for t in (f, w) if t is not None] + \
        [p.grad.clone() for p in layer.parameters()]


@pytest.mark.parametrize("model,n,wshape", [("nlhuber", 7, "full"), ("nlhuber", 5, "broadcast"),
                                            ("nltv", 3, "full"), ("nlhuber", 3, None)])
def test_fused_stack_equals_autograd_through_the_old_operators(model, n, wshape):
    """Output and every gradient (input, weights, λ, σ, τ, θ) agree to float64 rounding."""
    torch.manual_seed(0)
    kw = {"eps": 0.05} if model == "nlhuber" else {}
    layer = UnrolledPrimalDual(model, 8, lam=4.0, n=n, **kw).double()
    m = (n * n - 1) // 2
    f = torch.rand(2, 10, 9, dtype=torch.float64, requires_grad=True)
    w = None if wshape is None else (0.1 + 0.9 * torch.rand(
        (2, m, 10, 9) if wshape == "full" else (1, m, 1, 1), dtype=torch.float64)).requires_grad_()
    c = torch.randn(2, 10, 9, dtype=torch.float64)
    a = _grads(layer, f, w, c, True, 8)
    b = _grads(layer, f, w, c, False, 8)
    for x, y in zip(a, b):
        torch.testing.assert_close(x, y, rtol=1e-10, atol=1e-12)
    # float32 (PD-Net's dtype): the same to float32 rounding
    f32 = f.detach().float().requires_grad_()
    w32 = None if w is None else w.detach().float().requires_grad_()
    a = _grads(layer, f32, w32, c.float(), True, 8)
    b = _grads(layer, f32, w32, c.float(), False, 8)
    for x, y in zip(a[:3], b[:3]):
        torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-5)


def test_gradcheck_of_the_fused_node_with_several_outputs():
    """_UnrolledNL returning u^(1), u^(3) (a trajectory) in float64: gradcheck of all inputs."""
    torch.manual_seed(1)
    n, m = 3, 4
    f = torch.rand(1, 4, 5, dtype=torch.float64, requires_grad=True)
    M = _edge_mask(n, 4, 5, torch.float64, "cpu")
    w = (0.2 + 0.7 * torch.rand(1, m, 4, 5, dtype=torch.float64)).requires_grad_()
    scal = [torch.tensor(v, dtype=torch.float64, requires_grad=True)
            for v in (3.0, 0.5, 0.3, 0.8)]

    def fn(f, w, lam, sigma, tau, theta):
        u1, u3 = _UnrolledNL.apply(f, w * M, lam, sigma, tau, theta, n, 0.2, (1, 3))
        return u1.sum() + (u3 * u3).sum()

    assert torch.autograd.gradcheck(fn, (f, w, *scal), eps=1e-6, atol=1e-7)


def test_trajectory_and_forward_run_the_same_node():
    layer = UnrolledPrimalDual("nlhuber", 4, lam=2.0, n=5)
    f = torch.rand(2, 1, 8, 8)
    w = torch.rand(2, 12, 8, 8)
    tr = layer.trajectory(f, w, ks=[2, 4])
    assert torch.equal(tr[4], layer(f, w)) and torch.equal(tr[2], layer(f, w, n_iter=2))
    with torch.no_grad():  # without autograd: the same iterations, no saved states
        assert torch.equal(layer(f, w), tr[4].detach())
