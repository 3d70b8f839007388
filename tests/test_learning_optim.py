"""thesislib.learning.optim: every optimizer equals torch.optim step for step (Algorithm 7)."""
import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from thesislib.learning import optim

SHAPES = [(3, 4), (5,), (2, 3, 2)]


def _pairs(**overrides):
    """(ours, torch factory) for every optimizer with non-default hyper-parameters."""
    return [
        (optim.SGD(eta=0.05), lambda p: torch.optim.SGD(p, lr=0.05)),
        (optim.Momentum(eta=0.03, beta=0.8),
         lambda p: torch.optim.SGD(p, lr=0.03, momentum=0.8)),
        (optim.Nesterov(eta=0.03, beta=0.7),
         lambda p: torch.optim.SGD(p, lr=0.03, momentum=0.7, nesterov=True)),
        (optim.Adagrad(eta=0.1, eps=1e-10), lambda p: torch.optim.Adagrad(p, lr=0.1, eps=1e-10)),
        (optim.RMSProp(eta=0.01, beta=0.9, eps=1e-8),
         lambda p: torch.optim.RMSprop(p, lr=0.01, alpha=0.9, eps=1e-8)),
        (optim.Adam(eta=0.02, beta1=0.85, beta2=0.99, eps=1e-8),
         lambda p: torch.optim.Adam(p, lr=0.02, betas=(0.85, 0.99), eps=1e-8)),
    ]


def _run_both(ours, torch_factory, rng, steps, grad_of=None):
    params = [rng.standard_normal(s) for s in SHAPES]
    tparams = [torch.tensor(p.copy(), requires_grad=True) for p in params]
    topt = torch_factory(tparams)
    for _ in range(steps):
        if grad_of is None:
            grads = [rng.standard_normal(s) for s in SHAPES]
        else:
            grads = grad_of(params)
        ours.step(params, grads)
        for tp, g in zip(tparams, grads):
            tp.grad = torch.tensor(g)
        topt.step()
        gap = max(np.abs(p - tp.detach().numpy()).max() for p, tp in zip(params, tparams))
        assert gap < 1e-6, f"{type(ours).__name__} departs from torch by {gap:.2e}"  # every step
    return params, [tp.detach().numpy() for tp in tparams]


@pytest.mark.parametrize("index", range(6))
def test_matches_torch_on_random_gradients(index):
    ours, factory = _pairs()[index]
    ps, ts = _run_both(ours, factory, np.random.default_rng(index), steps=25)
    for p, t in zip(ps, ts):
        np.testing.assert_allclose(p, t, rtol=0, atol=1e-6)


@pytest.mark.parametrize("index", range(6))
def test_matches_torch_over_many_steps(index):
    """500 steps: no drift between the trajectories (state, step counter, bias correction)."""
    ours, factory = _pairs()[index]
    ps, ts = _run_both(ours, factory, np.random.default_rng(100 + index), steps=500)
    for p, t in zip(ps, ts):
        np.testing.assert_allclose(p, t, rtol=0, atol=1e-6)
    assert all(s["step"] == 500 for s in ours.state)


@pytest.mark.parametrize("index", range(6))
def test_matches_torch_on_a_quadratic(index):
    """Gradients that depend on the iterate (g = A theta) must give the same trajectory."""
    ours, factory = _pairs()[index]
    scales = [np.linspace(0.5, 5, np.prod(s)).reshape(s) for s in SHAPES]
    ps, ts = _run_both(ours, factory, np.random.default_rng(10 + index), steps=30,
                       grad_of=lambda params: [a * p for a, p in zip(scales, params)])
    for p, t in zip(ps, ts):
        np.testing.assert_allclose(p, t, rtol=0, atol=1e-6)


@pytest.mark.parametrize("cls, factory", [
    (optim.SGD, lambda p: torch.optim.SGD(p)),
    (optim.Adagrad, lambda p: torch.optim.Adagrad(p)),
    (optim.RMSProp, lambda p: torch.optim.RMSprop(p)),
    (optim.Adam, lambda p: torch.optim.Adam(p)),
    (optim.Momentum, lambda p: torch.optim.SGD(p, momentum=0.9)),
    (optim.Nesterov, lambda p: torch.optim.SGD(p, momentum=0.9, nesterov=True)),
])
def test_defaults_are_torch_defaults(cls, factory):
    ps, ts = _run_both(cls(), factory, np.random.default_rng(3), steps=20)
    for p, t in zip(ps, ts):
        np.testing.assert_allclose(p, t, rtol=0, atol=1e-6)


@settings(max_examples=15, deadline=None)
@given(beta1=st.floats(0.0, 0.99), beta2=st.floats(0.5, 0.9999), eta=st.floats(1e-4, 0.5),
       seed=st.integers(0, 1000))
def test_adam_matches_torch_for_any_hyperparameters(beta1, beta2, eta, seed):
    ours = optim.Adam(eta=eta, beta1=beta1, beta2=beta2)
    ps, ts = _run_both(ours, lambda p: torch.optim.Adam(p, lr=eta, betas=(beta1, beta2)),
                       np.random.default_rng(seed), steps=20)
    for p, t in zip(ps, ts):
        np.testing.assert_allclose(p, t, rtol=0, atol=1e-6)


def test_nesterov_is_the_lookahead_method_of_the_thesis():
    """Theta-form (gradient at Theta - eta beta v) and torch's Phi-form agree via Phi = Theta - eta beta v."""
    a = np.array([1.0, 10.0])
    eta, beta = 0.05, 0.9
    theta, v = np.array([1.0, 1.0]), np.zeros(2)
    phi = [theta.copy()]
    opt = optim.Nesterov(eta=eta, beta=beta)
    for _ in range(30):
        v = beta * v + a * (theta - eta * beta * v)
        theta = theta - eta * v
        opt.step(phi, [a * phi[0]])
        np.testing.assert_allclose(phi[0], theta - eta * beta * v, atol=1e-12)


def test_minibatch_sgd_fits_least_squares():
    rng = np.random.default_rng(0)
    s = rng.standard_normal((200, 3))
    w_true = np.array([1.0, -2.0, 0.5])
    t = s @ w_true

    def loss_grad(params, sb, tb):
        r = sb @ params[0] - tb
        return 0.5 * np.mean(r ** 2), [sb.T @ r / len(tb)]

    params = [np.zeros(3)]
    hist = optim.minibatch_sgd(loss_grad, params, s, t, batch_size=16, epochs=30,
                               optimizer=optim.SGD(eta=0.1), seed=1)
    np.testing.assert_allclose(params[0], w_true, atol=1e-6)
    assert len(hist.step_loss) == 30 * 13 and len(hist.epoch_loss) == 30
    assert hist.epoch_loss[-1] < 1e-10 < hist.epoch_loss[0]


def test_minibatch_sgd_full_batch_equals_gradient_descent_and_is_seeded():
    rng = np.random.default_rng(1)
    s, t = rng.standard_normal((20, 2)), rng.standard_normal(20)

    def loss_grad(params, sb, tb):
        r = sb @ params[0] - tb
        return 0.5 * np.mean(r ** 2), [sb.T @ r / len(tb)]

    p = [np.zeros(2)]
    optim.minibatch_sgd(loss_grad, p, s, t, batch_size=20, epochs=5, optimizer=optim.SGD(0.1))
    q = np.zeros(2)
    for _ in range(5):
        q -= 0.1 * s.T @ (s @ q - t) / 20
    np.testing.assert_allclose(p[0], q, atol=1e-12)
    runs = []
    for _ in range(2):
        p = [np.zeros(2)]
        runs.append(optim.minibatch_sgd(loss_grad, p, s, t, batch_size=3, epochs=2, seed=7).step_loss)
    assert runs[0] == runs[1]


@pytest.mark.parametrize("make, match", [
    (lambda: optim.SGD(eta=-0.1), "eta must be"),
    (lambda: optim.SGD(eta=float("nan")), "eta must be"),
    (lambda: optim.Nesterov(beta=-0.5), "beta must lie"),
    (lambda: optim.Adagrad(eps=float("inf")), "eps must be"),
    (lambda: optim.RMSProp(beta=1.0), "beta must lie"),
    (lambda: optim.Adam(beta1=1.0), "beta1 must lie"),
    (lambda: optim.Adam(eta=0.0), "eta must be"),
    (lambda: optim.Momentum(beta=1.0), "beta must lie"),
    (lambda: optim.Adam(beta2=-0.1), "beta2 must lie"),
    (lambda: optim.RMSProp(eps=-1.0), "eps must be"),
])
def test_bad_hyperparameters(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize("make, match", [
    (lambda: optim.SGD(eta=None), "SGD: eta must be a real number"),
    (lambda: optim.Adam(eta="0.1"), "Adam: eta must be a real number"),
    (lambda: optim.Momentum(beta=None), "Momentum: beta must be a real number"),
    (lambda: optim.RMSProp(eps=[1e-8]), "RMSProp: eps must be a real number"),
])
def test_hyperparameters_of_the_wrong_type(make, match):
    with pytest.raises(TypeError, match=match):
        make()


def test_bad_step_input():
    opt = optim.Adam()
    with pytest.raises(ValueError, match="shape"):
        opt.step([np.zeros(3)], [np.zeros(4)])
    with pytest.raises(ValueError, match="non-finite"):
        opt.step([np.zeros(3)], [np.array([1.0, np.nan, 0.0])])
    with pytest.raises(ValueError, match="1 params but 2 grads"):
        opt.step([np.zeros(3)], [np.zeros(3), np.zeros(3)])
    with pytest.raises(TypeError, match="floating numpy array"):
        opt.step([[0.0, 1.0]], [np.zeros(2)])
    opt.step([np.zeros(3)], [np.ones(3)])
    with pytest.raises(ValueError, match="holds state for 1"):
        opt.step([np.zeros(3), np.zeros(2)], [np.ones(3), np.ones(2)])
    with pytest.raises(ValueError, match=r"params\[0\] contains non-finite"):
        optim.SGD().step([np.array([np.inf, 0.0])], [np.zeros(2)])
    with pytest.raises(TypeError, match=r"grads\[0\] must be a real numeric array"):
        optim.SGD().step([np.zeros(1)], [np.array(["a"])])
    noop = (lambda p, s, t: (0.0, [np.zeros(1)]))
    for kwargs, match in (({"batch_size": 0, "epochs": 1}, "batch_size must be an int >= 1"),
                          ({"batch_size": 2.5, "epochs": 1}, "batch_size must be an int"),
                          ({"batch_size": 2, "epochs": 0}, "epochs must be an int >= 1")):
        with pytest.raises(ValueError, match=match):
            optim.minibatch_sgd(noop, [np.zeros(1)], np.zeros(3), np.zeros(3), **kwargs)
    with pytest.raises(ValueError, match="same non-zero length"):
        optim.minibatch_sgd(noop, [np.zeros(1)], np.zeros(3), np.zeros(2), batch_size=1,
                            epochs=1)


def test_cosine_anneal_equals_torch_cosine_annealing_lr():
    """The schedule formula against torch's CosineAnnealingLR (an independent implementation)."""
    import torch

    from thesislib.learning.optim import cosine_anneal
    p = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.SGD([p], lr=0.3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=7, eta_min=0.01)
    for t in range(8):
        assert cosine_anneal(t, 7, 0.3, 0.01) == pytest.approx(sched.get_last_lr()[0], rel=1e-12)
        opt.step()
        sched.step()
    assert cosine_anneal(50, 7, 0.3, 0.01) == pytest.approx(0.01)   # stays at the end value
    assert cosine_anneal(3.5, 7, 1.0, 0.0) == pytest.approx(0.5)    # half way: the mean
    with pytest.raises(ValueError, match="total"):
        cosine_anneal(1, 0, 1.0, 0.0)
    with pytest.raises(ValueError, match="t must"):
        cosine_anneal(-1, 5, 1.0, 0.0)
