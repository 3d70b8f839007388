"""thesislib.learning.regularization: penalties vs autograd and torch, dropout, early stopping."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from thesislib.learning import optim, regularization as reg


def _params(seed=0):
    rng = np.random.default_rng(seed)
    return [rng.standard_normal((3, 4)), rng.standard_normal(5)]


def test_penalties_and_gradients_equal_autograd():
    params, lam = _params(), 0.3
    tp = [torch.tensor(p, requires_grad=True) for p in params]
    wd = lam * sum((t ** 2).sum() for t in tp)
    wd.backward()
    assert reg.weight_decay_penalty(params, lam) == pytest.approx(wd.item())
    for g, t in zip(reg.weight_decay_grad(params, lam), tp):
        np.testing.assert_allclose(g, t.grad.numpy())
    tp = [torch.tensor(p, requires_grad=True) for p in params]
    l1 = lam * sum(t.abs().sum() for t in tp)
    l1.backward()
    assert reg.l1_penalty(params, lam) == pytest.approx(l1.item())
    for g, t in zip(reg.l1_penalty_grad(params, lam), tp):
        np.testing.assert_allclose(g, t.grad.numpy())


@pytest.mark.parametrize("ours, factory, atol", [
    (lambda: optim.SGD(eta=0.1),
     lambda p, wd: torch.optim.SGD(p, lr=0.1, weight_decay=wd), 1e-12),
    (lambda: optim.Momentum(eta=0.05, beta=0.9),
     lambda p, wd: torch.optim.SGD(p, lr=0.05, momentum=0.9, weight_decay=wd), 1e-6),
    (lambda: optim.Nesterov(eta=0.05, beta=0.9),
     lambda p, wd: torch.optim.SGD(p, lr=0.05, momentum=0.9, nesterov=True, weight_decay=wd), 1e-6),
    (lambda: optim.Adagrad(eta=0.1),
     lambda p, wd: torch.optim.Adagrad(p, lr=0.1, weight_decay=wd), 1e-6),
    (lambda: optim.RMSProp(eta=0.01, beta=0.9),
     lambda p, wd: torch.optim.RMSprop(p, lr=0.01, alpha=0.9, weight_decay=wd), 1e-6),
    (lambda: optim.Adam(eta=0.02),
     lambda p, wd: torch.optim.Adam(p, lr=0.02, weight_decay=wd), 1e-6),
], ids=["sgd", "momentum", "nesterov", "adagrad", "rmsprop", "adam"])
def test_weight_decay_gradient_equals_torch_weight_decay_for_every_optimizer(ours, factory, atol):
    """Eq. (2.133)'s gradient added to the loss gradient is torch's (coupled) weight_decay=2*lam
    for every optimizer of §2.3.3, over 200 steps (plain SGD to 1e-12, the others to 1e-6)."""
    params, lam = _params(3), 0.05
    tparams = [torch.tensor(p.copy(), requires_grad=True) for p in params]
    topt, opt = factory(tparams, 2 * lam), ours()
    rng = np.random.default_rng(4)
    for _ in range(200):
        grads = [rng.standard_normal(p.shape) for p in params]
        opt.step(params, [g + d for g, d in zip(grads, reg.weight_decay_grad(params, lam))])
        for t, g in zip(tparams, grads):
            t.grad = torch.tensor(g)
        topt.step()
    for p, t in zip(params, tparams):
        np.testing.assert_allclose(p, t.detach().numpy(), rtol=0, atol=atol)


def test_l1_proximal_fixed_point_is_sparse():
    """Subgradient descent on 0.5||theta - a||^2 + lam ||theta||_1 shrinks small entries to ~0."""
    a = np.array([2.0, 0.05, -0.1, -1.5])
    theta, lam = [a.copy()], 0.2
    for k in range(2000):
        g = theta[0] - a + reg.l1_penalty_grad(theta, lam)[0]
        theta[0] -= 0.5 / (k + 1) ** 0.6 * g
    np.testing.assert_allclose(theta[0], [1.8, 0.0, 0.0, -1.3], atol=0.02)  # soft threshold


def test_dropout_inverted_matches_torch_scaling_and_expectation():
    x = np.random.default_rng(3).standard_normal((400, 500)) + 2.0
    p = 0.3
    y, mask = reg.dropout(x, p, rng=0)
    np.testing.assert_allclose(y[mask], x[mask] / (1 - p))
    assert np.all(y[~mask] == 0)
    ty = F.dropout(torch.tensor(x), p=p, training=True).numpy()
    kept = ty != 0
    np.testing.assert_allclose(ty[kept], x[kept] / (1 - p))  # same scaling as torch
    n = x.size  # drop fraction within 5 binomial standard deviations
    assert abs((~mask).mean() - p) < 5 * np.sqrt(p * (1 - p) / n)
    assert abs(y.mean() - x.mean()) < 0.01  # E[y] = x
    y_eval, _ = reg.dropout(x, p, training=False)
    np.testing.assert_array_equal(y_eval, x)
    np.testing.assert_array_equal(F.dropout(torch.tensor(x), p, training=False).numpy(), y_eval)


def test_dropout_classic_scales_at_inference_and_backward_uses_the_mask():
    x = np.ones((300, 300))
    y, mask = reg.dropout(x, 0.5, rng=1, inverted=False)
    np.testing.assert_array_equal(y, mask.astype(float))
    y_eval, _ = reg.dropout(x, 0.5, training=False, inverted=False)
    assert abs(y.mean() - y_eval.mean()) < 0.01 and np.all(y_eval == 0.5)
    tx = torch.tensor(x, requires_grad=True)
    (tx * torch.tensor(mask) / 0.5).sum().backward()
    _, mask = reg.dropout(x, 0.5, rng=1)
    np.testing.assert_allclose(reg.dropout_backward(np.ones_like(x), mask, 0.5), tx.grad.numpy())


def test_early_stopping_restores_the_best_epoch():
    curve = [1.0, 0.8, 0.6, 0.55, 0.57, 0.6, 0.54999, 0.7, 0.8, 0.9, 1.0]
    stopper = reg.EarlyStopping(patience=3, min_delta=1e-3)
    stopped_at = None
    for epoch, loss in enumerate(curve):
        if stopper.update(loss, state={"epoch": epoch}):
            stopped_at = epoch
            break
    assert stopper.best_epoch == 3 and stopper.best_state == {"epoch": 3}  # 0.54999 < min_delta
    assert stopped_at == 6 and stopper.best_loss == 0.55


def test_early_stopping_copies_state():
    stopper = reg.EarlyStopping(patience=1)
    w = [np.zeros(2)]
    stopper.update(1.0, w)
    w[0] += 1
    np.testing.assert_array_equal(stopper.best_state[0], 0.0)


def test_flips_and_shifts():
    rng = np.random.default_rng(4)
    imgs = rng.standard_normal((6, 2, 5, 7))
    flipped = reg.random_flip(imgs, rng=0, prob=1.0, vertical=True)
    np.testing.assert_array_equal(flipped, torch.flip(torch.tensor(imgs), dims=(2, 3)).numpy())
    some = reg.random_flip(imgs, rng=1)
    for a, b in zip(some, imgs):
        assert np.array_equal(a, b) or np.array_equal(a, b[..., ::-1])
    shifted = reg.random_shift(imgs, 2, rng=2)
    for a, b in zip(shifted, imgs):  # each is b translated by some (dh, dw) with zero fill
        matches = []
        for dh in range(-2, 3):
            for dw in range(-2, 3):
                ref = np.zeros_like(b)
                src = b[..., max(0, -dh):5 - max(0, dh), max(0, -dw):7 - max(0, dw)]
                ref[..., max(0, dh):5 - max(0, -dh), max(0, dw):7 - max(0, -dw)] = src
                matches.append(np.array_equal(a, ref))
        assert any(matches)
    np.testing.assert_array_equal(reg.random_shift(imgs[:, 0], 0, rng=3), imgs[:, 0])
    assert reg.random_shift(imgs.astype(np.float32), 1, rng=0).dtype == np.float32


def test_bad_input():
    with pytest.raises(ValueError, match=r"p must lie in \[0, 1\), got 1.0"):
        reg.dropout(np.ones(3), 1.0)
    with pytest.raises(ValueError, match="p must lie in"):
        reg.dropout(np.ones(3), -0.1)
    with pytest.raises(ValueError, match="lam must be"):
        reg.weight_decay_penalty([np.ones(2)], -1.0)
    with pytest.raises(ValueError, match="non-finite"):
        reg.l1_penalty([np.array([np.nan])], 1.0)
    with pytest.raises(ValueError, match="patience must be"):
        reg.EarlyStopping(patience=0)
    with pytest.raises(ValueError, match="val_loss must be finite"):
        reg.EarlyStopping().update(float("nan"))
    with pytest.raises(ValueError, match="max_shift must be"):
        reg.random_shift(np.zeros((2, 4, 4)), 4)
    with pytest.raises(ValueError, match="images must be"):
        reg.random_flip(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="random_shift: images must be finite"):
        reg.random_shift(np.full((2, 4, 4), np.nan), 1)
    with pytest.raises(ValueError, match="mask has shape"):
        reg.dropout_backward(np.ones(3), np.ones(2, dtype=bool))
    with pytest.raises(ValueError, match=r"p must lie in \[0, 1\), got nan"):
        reg.dropout(np.ones(3), float("nan"))
    with pytest.raises(ValueError, match="p must lie in"):
        reg.dropout_backward(np.ones(3), np.ones(3, dtype=bool), 1.5)
    with pytest.raises(TypeError, match="dropout: dropout probability p must be a real number"):
        reg.dropout(np.ones(3), None)
    with pytest.raises(ValueError, match="dropout: x contains non-finite"):
        reg.dropout(np.array([1.0, np.inf]), 0.5)
    with pytest.raises(ValueError, match="grad_y contains non-finite"):
        reg.dropout_backward(np.array([np.nan]), np.ones(1, dtype=bool))
    with pytest.raises(TypeError, match="lam must be a real number"):
        reg.l1_penalty_grad([np.ones(2)], None)
