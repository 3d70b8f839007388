"""Tests of thesislib.variational.unrolled: primal–dual iterations as layers (§3.3.2, Eq. 3.43–3.47)."""
import math

import numpy as np
import pytest
import torch
from skimage.restoration import denoise_tv_chambolle

from thesislib import imaging
from thesislib import variational as V
from thesislib.convex import algorithms, prox
from thesislib.variational import nonlocal_grad as NL
from thesislib.variational.unrolled import (MODELS, UnrolledPrimalDual,
                                            weighted_nonlocal_grad,
                                            weighted_nonlocal_grad_adjoint)

LAM = 8.0


def _layer(model, K=3, **kw):
    if model.startswith("nl"):
        kw.setdefault("n", 3)
    return UnrolledPrimalDual(model, K, lam=kw.pop("lam", 2.0), **kw)


def _weights(model, B, H, W, seed=0):
    g = torch.Generator().manual_seed(seed)
    shape = (B, 4, H, W) if model.startswith("nl") else (B, H, W)
    return 0.2 + 0.7 * torch.rand(shape, generator=g, dtype=torch.float64)


# ------------------------------------------------------------------ one iteration

@pytest.mark.parametrize("model", MODELS)
def test_one_layer_is_the_public_primal_dual_step(model):
    """K = 1 equals primal_dual_step with the layer's operators bit for bit."""
    f = torch.rand(2, 5, 6, dtype=torch.float64)
    w = _weights(model, 2, 5, 6)
    layer = _layer(model, 1, eps=0.1) if "huber" in model else _layer(model, 1)
    out, (x, xb, y) = layer(f, w, return_state=True)
    ops = layer.operators(f, w)
    prm = ops.params
    x1, xb1, y1 = algorithms.primal_dual_step(ops.x0, ops.x0, ops.y0, K=ops.K,
                                              K_adjoint=ops.K_adjoint, prox_dual=ops.prox_dual,
                                              prox_primal=ops.prox_primal, tau=prm.tau,
                                              sigma=prm.sigma, theta=prm.theta)
    assert torch.equal(x, x1) and torch.equal(xb, xb1) and torch.equal(y, y1)


@pytest.mark.parametrize("model", ["tv", "huber"])
def test_one_layer_matches_chapter2_operators(model):
    """The same step written with the chapter-2 numpy operators and prox (Eq. 2.83–2.87)."""
    rng = np.random.default_rng(0)
    f = rng.random((7, 8))
    eps = 0.1 if model == "huber" else 0.0
    layer = _layer(model, 1, lam=LAM, eps=0.1) if eps else _layer(model, 1, lam=LAM)
    with torch.no_grad():
        prm = layer.params()
    s, t, th = float(prm.sigma), float(prm.tau), float(prm.theta)
    pd = (lambda p, ss: prox.prox_huber_dual(p, ss, eps)) if eps else \
        (lambda p, ss: prox.project_l2_balls(p))
    x, xb, y = algorithms.primal_dual_step(
        f, f, np.zeros((2, 7, 8)), K=imaging.grad, K_adjoint=lambda p: -imaging.div(p),
        prox_dual=pd, prox_primal=lambda v, tt: prox.prox_sq_l2(v, tt, f, LAM), tau=t,
        sigma=s, theta=th)
    with torch.no_grad():
        u, (xt, xbt, yt) = layer(torch.tensor(f)[None], return_state=True)
    np.testing.assert_allclose(xt[0].numpy(), x, atol=1e-14)
    np.testing.assert_allclose(yt[0].numpy(), y, atol=1e-14)


def test_nonlocal_layer_matches_numpy_definition():
    """NLHuber: p = clip((p + σ W ∇_N ū)/(1+σε), ±1), u = (u - τ ∇_N^T(W p) + τλ f)/(1+τλ)."""
    f = np.random.default_rng(2).random((6, 7))
    w = 0.2 + 0.7 * np.random.default_rng(3).random((12, 6, 7))
    layer = UnrolledPrimalDual("nlhuber", 2, lam=LAM, n=5, eps=0.05)
    with torch.no_grad():
        prm = layer.params()
        out = layer(torch.tensor(f)[None], torch.tensor(w)[None])
    s, t = float(prm.sigma), float(prm.tau)
    u, ub, p = f.copy(), f.copy(), np.zeros((12, 6, 7))
    for _ in range(2):
        p = np.clip((p + s * w * NL.nonlocal_grad(ub, 5)) / (1 + s * 0.05), -1, 1)
        un = (u - t * NL.nonlocal_grad_adjoint(w * p, 5) + t * LAM * f) / (1 + t * LAM)
        ub, u = 2 * un - u, un
    np.testing.assert_allclose(out[0].numpy(), u, atol=1e-13)


# ------------------------------------------------------------------ gradients

@pytest.mark.parametrize("model", MODELS)
def test_gradcheck_through_the_stack(model):
    """Gradients w.r.t. the input, the weights and λ, σ, τ, θ (float64, 3 layers)."""
    torch.manual_seed(0)
    layer = _layer(model, 3, eps=0.2) if "huber" in model else _layer(model, 3)
    f = torch.rand(2, 5, 6, dtype=torch.float64, requires_grad=True)
    w = _weights(model, 2, 5, 6).requires_grad_()
    c = torch.randn(2, 5, 6, dtype=torch.float64)
    names = [k for k, _ in layer.named_parameters()]

    def fn(f, w, *logs):
        out = torch.func.functional_call(layer, dict(zip(names, logs)), (f, w))
        return (out * c).sum(dim=(1, 2))

    logs = [p.detach().clone().requires_grad_() for p in layer.parameters()]
    assert torch.autograd.gradcheck(fn, (f, w, *logs), eps=1e-6, atol=1e-6)


def test_weighted_operators_adjoint_and_gradcheck():
    u = torch.randn(2, 5, 6, dtype=torch.float64, requires_grad=True)
    p = torch.randn(2, 12, 5, 6, dtype=torch.float64, requires_grad=True)
    w = torch.rand(2, 12, 5, 6, dtype=torch.float64, requires_grad=True)
    with torch.no_grad():
        lhs = (weighted_nonlocal_grad(u, w, 5) * p).sum()
        rhs = (u * weighted_nonlocal_grad_adjoint(p, w, 5)).sum()
    assert abs(float(lhs - rhs)) < 1e-12
    us, ps, ws = u[:1, :4, :4], p[:1, :, :4, :4], w[:1, :, :4, :4]  # small for gradcheck
    us, ps, ws = (t.detach().requires_grad_() for t in (us, ps, ws))
    assert torch.autograd.gradcheck(lambda a, b: weighted_nonlocal_grad(a, b, 5), (us, ws))
    assert torch.autograd.gradcheck(lambda a, b: weighted_nonlocal_grad_adjoint(a, b, 5),
                                    (ps, ws))
    wb = torch.rand(1, 12, 1, 1, dtype=torch.float64, requires_grad=True)  # broadcast weights
    assert torch.autograd.gradcheck(lambda a, b: weighted_nonlocal_grad(a, b, 5), (us, wb))


# ------------------------------------------------------------------ K -> infinity

@pytest.fixture(scope="module")
def small_batch():
    return np.random.default_rng(5).random((2, 8, 8))


@pytest.mark.parametrize("model", ["tv", "huber", "tgv"])
def test_converges_to_chapter2_minimiser(model, small_batch):
    """Fixed λ, K large: the layer's output is the chapter-2 solver's minimiser to 1e-6."""
    f = small_batch
    if model == "tv":
        ref = np.stack([V.rof(x, LAM, accelerated=False, tau=0.03, n_iter=3000, tol=None)
                        for x in f])
        # and an independent implementation: scikit-image, weight = 1/λ (same discretisation)
        sk = np.stack([denoise_tv_chambolle(x, weight=1 / LAM, eps=0, max_num_iter=20000)
                       for x in f])
        np.testing.assert_allclose(ref, sk, atol=2e-6)
        layer, K = UnrolledPrimalDual("tv", 1, lam=LAM, tau=0.03), 1000
    elif model == "huber":
        ref = np.stack([V.huber_rof(x, LAM, 0.05, accelerated=False, tau=0.03, n_iter=3000,
                                    tol=None) for x in f])
        layer, K = UnrolledPrimalDual("huber", 1, lam=LAM, eps=0.05, tau=0.03), 600
    else:
        ref = np.stack([V.tgv2(x, LAM, 1.0, 2.0, tau=0.01, n_iter=3000, tol=None) for x in f])
        layer, K = UnrolledPrimalDual("tgv", 1, lam=LAM, alpha1=1.0, alpha0=2.0, tau=0.01), 1500
    with torch.no_grad():
        u = layer(torch.tensor(f), n_iter=K).numpy()
    assert np.abs(u - ref).max() < 1e-6


@pytest.mark.parametrize("model", MODELS)
def test_large_lambda_returns_the_input(model):
    """λ → ∞: the data term dominates and the layer passes the network's estimate through."""
    f = torch.rand(2, 6, 6, dtype=torch.float64)
    layer = _layer(model, 10, lam=1e9)
    with torch.no_grad():
        u = layer(f.unsqueeze(1), _weights(model, 2, 6, 6))
    assert u.shape == (2, 1, 6, 6)
    assert (u[:, 0] - f).abs().max() < 1e-6


@pytest.mark.parametrize("model", MODELS)
def test_iterations_decrease_the_energy(model):
    """Many iterations lower the model's energy below that of the input (a descent check)."""
    f = torch.rand(1, 8, 8, dtype=torch.float64)
    w = _weights(model, 1, 8, 8)
    layer = _layer(model, 200, lam=LAM)
    with torch.no_grad():
        u, (x, _, _) = layer(f, w, return_state=True)
        v = x[:, 1:] if model == "tgv" else None
        assert float(layer.energy(u, f, w, v=v)) < float(layer.energy(f, f, w)) - 1e-3


def test_guide_weights_and_batches():
    f = torch.rand(3, 6, 7, dtype=torch.float64)
    g = torch.rand(3, 6, 7, dtype=torch.float64)
    layer = UnrolledPrimalDual("nltv", 4, lam=LAM, n=3, sigma_c=0.2)
    w = NL.guide_weights(g, 3, sigma_c=0.2)
    torch.testing.assert_close(layer(f, guide=g), layer(f, w))
    # a batch is the stack of its images
    single = torch.cat([layer(f[i:i + 1], w[i:i + 1]) for i in range(3)])
    torch.testing.assert_close(layer(f, w), single, rtol=0, atol=1e-14)
    local = UnrolledPrimalDual("tv", 4, lam=LAM, sigma_c=0.2)
    wl = torch.exp(-imaging.grad(g, ndim=2).norm(dim=1) / 0.2)
    torch.testing.assert_close(local(f, guide=g.unsqueeze(1)), local(f, wl))


def test_float32_and_steps_condition():
    layer = UnrolledPrimalDual("nlhuber", 5, lam=1.0)
    assert layer.n == 7 and layer.step_condition() == pytest.approx(0.99)
    out = layer(torch.rand(2, 1, 9, 9))
    assert out.dtype == torch.float32 and out.shape == (2, 1, 9, 9)


# ------------------------------------------------------------------ bad input

@pytest.mark.parametrize("kw, match", [
    (dict(lam=0.0), "lam"), (dict(lam=-1.0), "lam"), (dict(lam=1.0, sigma=-0.1), "sigma"),
    (dict(lam=1.0, tau=0.0), "tau"), (dict(lam=1.0, theta=0.0), "theta"),
    (dict(lam=1.0, sigma=0.5, tau=0.5), "sigma\\*tau\\*L\\^2 < 1"),
    (dict(lam=1.0, eps=0.0), "eps"), (dict(lam=1.0, n=4), "n"),
])
def test_bad_construction(kw, match):
    with pytest.raises(ValueError, match=match):
        UnrolledPrimalDual("nlhuber", 3, **kw)


def test_bad_construction_other():
    for K in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="n_iter"):
            UnrolledPrimalDual("tv", K, lam=1.0)
    with pytest.raises(ValueError, match="model"):
        UnrolledPrimalDual("tv-l1", 3, lam=1.0)
    with pytest.raises(ValueError, match="eps"):
        UnrolledPrimalDual("tv", 3, lam=1.0, eps=0.1)
    with pytest.raises(ValueError, match="n \\(the neighbourhood\\)"):
        UnrolledPrimalDual("huber", 3, lam=1.0, n=5)
    # the original code's steps (σ = 1/16, τ = 1/2) violate the condition for n = 7
    with pytest.raises(ValueError, match="sigma\\*tau"):
        UnrolledPrimalDual("nlhuber", 30, lam=5e-5, sigma=1 / 16, tau=1 / 2, n=7)


def test_bad_forward_input():
    layer = UnrolledPrimalDual("nltv", 2, lam=1.0, n=3)
    f = torch.rand(2, 6, 7)
    with pytest.raises(ValueError, match="guide must have the size of the depth map"):
        layer(f, guide=torch.rand(2, 12, 14))
    with pytest.raises(ValueError, match="weights must broadcast"):
        layer(f, torch.rand(2, 5, 6, 7))
    with pytest.raises(ValueError, match="\\[0, 1\\]"):
        layer(f, 2.0 * torch.ones(2, 4, 6, 7))
    with pytest.raises(ValueError, match="not both"):
        layer(f, torch.rand(2, 4, 6, 7), guide=torch.rand(2, 6, 7))
    with pytest.raises(ValueError, match="shape"):
        layer(torch.rand(6, 7))
    with pytest.raises(TypeError, match="f must be a floating"):
        layer(np.zeros((2, 6, 7)))
    with pytest.raises(ValueError, match="n_iter"):
        layer(f, n_iter=0)
    assert math.isfinite(float(layer(f).sum()))


# ------------------------------------------------------------------ trajectory (Table 3.3)

@pytest.mark.parametrize("model", MODELS)
def test_trajectory_equals_separate_runs(model):
    """One run of max(K) iterations gives exactly forward(n_iter=k) for every recorded k."""
    f = torch.rand(2, 7, 6, dtype=torch.float64)
    w = _weights(model, 2, 7, 6)
    layer = _layer(model, 5)
    tr = layer.trajectory(f, w, ks=[4, 1, 6])
    assert sorted(tr) == [1, 4, 6]
    for k, u in tr.items():
        torch.testing.assert_close(u, layer(f, w, n_iter=k), rtol=0, atol=0)


def test_trajectory_bad_ks():
    layer = _layer("tv", 2)
    f = torch.rand(1, 5, 5)
    for ks in ([], [0, 3], [2.5], [True], "10"):
        with pytest.raises(ValueError, match="ks"):
            layer.trajectory(f, ks=ks)


def test_isotropic_norm_gradient_is_finite_at_zero():
    """The fast sum-of-squares norm keeps a zero (not NaN) gradient where p = 0."""
    f = torch.zeros(1, 6, 6, dtype=torch.float64, requires_grad=True)
    for model in ("tv", "huber", "tgv"):
        u = _layer(model, 3)(f)
        g, = torch.autograd.grad(u.sum(), f)
        assert torch.isfinite(g).all()
        torch.testing.assert_close(u, f)  # a constant image is the minimiser: u = f
