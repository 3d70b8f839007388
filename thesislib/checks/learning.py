"""Checkers for the exercises of the learning notebooks (02-06, 02-07).

Each checker calls the reader's function on random inputs and compares the result with the
library (:mod:`thesislib.learning`) or with numeric gradients (Eq. 2.116-2.117); it raises
:class:`~thesislib.checks.ExerciseError` with a helpful message on a wrong answer and prints
``✓ <exercise>: correct`` on a right one.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from thesislib.checks._core import ExerciseError, check, check_close, passed
from thesislib.learning import regression as rg
from thesislib.learning.autodiff import Value
from thesislib.learning.numgrad import central_difference

__all__ = [
    "exercise_least_squares",
    "exercise_bias_variance",
    "exercise_sigmoid_backward",
    "exercise_tanh_layer_backward",
    "exercise_expression_gradient",
    "exercise_ridge_bias_variance",
    "exercise_batchnorm_backward",
    "expression_g",
]


def _call(fn: Callable, *args):
    """Call the reader's function; a missing solution becomes an :class:`ExerciseError`."""
    try:
        return fn(*args)
    except NotImplementedError as exc:
        raise ExerciseError(f"not implemented yet ({exc})") from exc


def exercise_least_squares(fit: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
    """Check a closed-form least-squares fit ``fit(Phi, T) -> W`` (Eq. 2.110, 2.112).

    ``Phi`` has shape (L, K) (features as rows, one column per sample), ``T`` shape (M, K);
    the answer must be :math:`W = T\\Phi^T(\\Phi\\Phi^T)^{-1}` of shape (M, L), compared with
    :func:`thesislib.learning.regression.fit_basis` on random full-rank problems.
    """
    rng = np.random.default_rng(11)
    for L, M, K in ((3, 1, 10), (5, 2, 30), (1, 3, 4)):
        Phi, T = rng.standard_normal((L, K)), rng.standard_normal((M, K))
        got = np.asarray(_call(fit, Phi.copy(), T.copy()), dtype=np.float64)
        check_close(got, rg.fit_basis(Phi, T), name=f"W for Phi {Phi.shape}, T {T.shape}",
                    rtol=1e-6, atol=1e-8)
    passed("least-squares fit")


def exercise_bias_variance(bias_variance: Callable[[np.ndarray, np.ndarray], tuple]) -> None:
    """Check ``bias_variance(predictions, f_true) -> (bias2, variance)`` (Eq. 2.108).

    ``predictions`` has shape (D, J) (D trained models at J test inputs), ``f_true`` shape
    (J,); the variance is averaged with :math:`1/D` over the models and :math:`1/J` over the
    inputs; compared with :func:`thesislib.learning.regression.bias_variance_terms`.
    """
    rng = np.random.default_rng(12)
    for D, J in ((20, 7), (5, 50)):
        P = rng.standard_normal((D, J)) + rng.standard_normal(J)
        f = rng.standard_normal(J)
        got = _call(bias_variance, P.copy(), f.copy())
        check(isinstance(got, (tuple, list)) and len(got) == 2,
              f"bias_variance must return (bias2, variance), got {type(got).__name__}")
        b2, v = rg.bias_variance_terms(P, f)
        check_close(float(got[0]), b2, name="bias2", rtol=1e-8)
        check_close(float(got[1]), v, name="variance", rtol=1e-8)
    passed("bias and variance")


def _numeric_vjp(forward: Callable[[np.ndarray], np.ndarray], x: np.ndarray,
                 dy: np.ndarray) -> np.ndarray:
    """Numeric :math:`\\partial/\\partial x \\sum (\\text{forward}(x) \\odot dy)` by central differences."""
    return central_difference(lambda z: float(np.sum(forward(z) * dy)), x, eps=1e-6)


def exercise_sigmoid_backward(sigmoid_backward: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
    """Check ``sigmoid_backward(x, dy) -> dx`` against numeric gradients (§2.3.4).

    .. math:: dx = dy \\odot \\sigma(x)(1 - \\sigma(x))
    """
    rng = np.random.default_rng(13)
    x, dy = 2 * rng.standard_normal((4, 3)), rng.standard_normal((4, 3))
    got = np.asarray(_call(sigmoid_backward, x.copy(), dy.copy()), dtype=np.float64)
    check_close(got, _numeric_vjp(lambda z: 1 / (1 + np.exp(-z)), x, dy),
                name="dx of the sigmoid", rtol=1e-5, atol=1e-7)
    passed("sigmoid backward")


def exercise_tanh_layer_backward(backward: Callable) -> None:
    """Check ``backward(x, W, b, dy) -> (dx, dW, db)`` of the layer ``y = tanh(x W^T + b)``.

    ``x`` (B, N), ``W`` (M, N), ``b`` (M,), ``dy`` (B, M); every gradient is compared with
    central differences of :math:`\\sum (y \\odot dy)`.
    """
    rng = np.random.default_rng(14)
    B, N, M = 5, 3, 4
    x, W, b = rng.standard_normal((B, N)), rng.standard_normal((M, N)), rng.standard_normal(M)
    dy = rng.standard_normal((B, M))
    got = _call(backward, x.copy(), W.copy(), b.copy(), dy.copy())
    check(isinstance(got, (tuple, list)) and len(got) == 3,
          "backward must return the tuple (dx, dW, db)")
    layer = lambda x_, W_, b_: np.tanh(x_ @ W_.T + b_)
    check_close(got[0], _numeric_vjp(lambda z: layer(z, W, b), x, dy), name="dx", rtol=1e-5, atol=1e-7)
    check_close(got[1], _numeric_vjp(lambda z: layer(x, z, b), W, dy), name="dW", rtol=1e-5, atol=1e-7)
    check_close(got[2], _numeric_vjp(lambda z: layer(x, W, z), b, dy), name="db", rtol=1e-5, atol=1e-7)
    passed("tanh layer backward")


def expression_g(x, y):
    """The expression of exercise 02-07/3 on numbers or :class:`Value` nodes.

    .. math:: g(x, y) = x\\, e^{x y} + \\log(1 + y^2)
    """
    return x * (x * y).exp() + (1 + y ** 2).log() if isinstance(x, Value) else \
        x * np.exp(x * y) + np.log(1 + y ** 2)


def exercise_expression_gradient(grad_g: Callable[[float, float], tuple]) -> None:
    """Check a hand-derived gradient ``grad_g(x, y) -> (dg/dx, dg/dy)`` of :func:`expression_g`.

    The reference is the library's reverse-mode autodiff
    (:class:`thesislib.learning.autodiff.Value`), cross-checked with central differences.
    """
    rng = np.random.default_rng(15)
    for x0, y0 in rng.uniform(-1.5, 1.5, (6, 2)):
        got = _call(grad_g, float(x0), float(y0))
        check(isinstance(got, (tuple, list)) and len(got) == 2,
              "grad_g must return the tuple (dg/dx, dg/dy)")
        x, y = Value(x0, "x"), Value(y0, "y")
        expression_g(x, y).backward()
        check_close(np.array([float(got[0]), float(got[1])]), np.array([float(x.grad), float(y.grad)]),
                    name=f"(dg/dx, dg/dy) at (x, y) = ({x0:.3f}, {y0:.3f})", rtol=1e-6, atol=1e-9)
    passed("gradient of g")


def _ridge_bias_variance_reference(Phi_train, Phi_test, f_train, f_test, sigma, lam):
    """Exact bias² and variance of ridge regression with a fixed design (independent code)."""
    L = Phi_train.shape[0]
    A = np.linalg.solve(Phi_train @ Phi_train.T + lam * np.eye(L), Phi_train).T @ Phi_test
    mean = f_train @ A                                    # E{f_hat(s_j)}, shape (J,)
    return float(np.mean((mean - f_test) ** 2)), float(sigma ** 2 * np.sum(A ** 2) / A.shape[1])


def exercise_ridge_bias_variance(fn: Callable) -> None:
    """Check the exact bias² and variance of ridge regression on a fixed training design.

    With features :math:`\\Phi \\in \\mathbb R^{L\\times K}` of fixed training inputs, targets
    :math:`t = f + \\varepsilon`, :math:`\\varepsilon \\sim \\mathcal N(0, \\sigma^2 I)`, the fit
    :math:`W = t\\Phi^T(\\Phi\\Phi^T + \\lambda I)^{-1}` predicts
    :math:`\\hat f = t A` at the test features :math:`\\Phi_*` with
    :math:`A = \\Phi^T(\\Phi\\Phi^T + \\lambda I)^{-1}\\Phi_*`, a linear map of the noise, so

    .. math:: \\text{bias}^2 = \\frac1J\\|fA - f_*\\|^2, \\qquad
              \\text{variance} = \\frac{\\sigma^2}{J}\\|A\\|_F^2 .

    ``fn(Phi_train, Phi_test, f_train, f_test, sigma, lam)`` must return ``(bias2, variance)``;
    compared on random problems drawn here (including :math:`\\lambda = 0` with
    :math:`L < K`), and for one problem with a Monte Carlo estimate over 4000 noise draws.

    Thesis: §2.3.1, Eq. (2.102)-(2.108), (2.110), (2.112)
    """
    rng = np.random.default_rng(167)
    for L, K, J, lam in [(3, 10, 7, 0.0), (6, 12, 9, 0.5), (9, 15, 20, 3.0), (5, 40, 11, 0.01)]:
        Phi, Phi_t = rng.standard_normal((L, K)), rng.standard_normal((L, J))
        f, f_t = rng.standard_normal(K), rng.standard_normal(J)
        sigma = float(rng.uniform(0.1, 1.0))
        got = _call(fn, Phi.copy(), Phi_t.copy(), f.copy(), f_t.copy(), sigma, lam)
        check(isinstance(got, tuple) and len(got) == 2, "return the tuple (bias2, variance)")
        want = _ridge_bias_variance_reference(Phi, Phi_t, f, f_t, sigma, lam)
        check_close(np.array(got, dtype=float), np.array(want),
                    name=f"(bias2, variance) for L={L}, K={K}, J={J}, lambda={lam}", rtol=1e-8, atol=1e-12)
    # the reference itself against a simulation
    t = f[None, :] + sigma * rng.standard_normal((4000, K))
    W = np.linalg.solve(Phi @ Phi.T + lam * np.eye(L), Phi @ t.T).T
    preds = W @ Phi_t
    check(abs(np.mean(preds.var(axis=0)) - want[1]) < 0.1 * want[1] + 1e-9,
          "internal: the simulated variance disagrees with the closed form")
    passed("ridge bias and variance")


def exercise_batchnorm_backward(backward: Callable) -> None:
    """Check the backward pass of batch normalisation in training mode.

    Forward, per channel :math:`c` over the batch of :math:`N` rows:
    :math:`\\mu = \\frac1N\\sum_n x_n`, :math:`\\sigma^2 = \\frac1N\\sum_n (x_n - \\mu)^2`,
    :math:`\\hat x = (x - \\mu)/\\sqrt{\\sigma^2 + \\epsilon}`, :math:`y = \\gamma\\hat x + \\beta`.
    The backward pass must include the paths through :math:`\\mu` and :math:`\\sigma^2`:

    .. math:: \\frac{\\partial L}{\\partial x} = \\frac{\\gamma}{N\\sqrt{\\sigma^2+\\epsilon}}
              \\Big(N\\,\\delta - \\sum_n \\delta_n - \\hat x \\sum_n \\delta_n \\hat x_n\\Big),
              \\quad \\delta = \\frac{\\partial L}{\\partial y}

    ``backward(x, gamma, beta, dy, eps)`` must return ``(dx, dgamma, dbeta)``; compared with
    torch autograd of ``torch.nn.functional.batch_norm(training=True)`` in float64 on random
    inputs drawn here (batches of 2 to 33 rows, offsets and scales far from 0 and 1).
    """
    import torch

    rng = np.random.default_rng(204)
    for n, c in [(2, 3), (7, 1), (33, 5)]:
        x = rng.standard_normal((n, c)) * rng.uniform(0.1, 5.0, c) + rng.uniform(-3, 3, c)
        gamma, beta = rng.uniform(0.5, 2.0, c), rng.standard_normal(c)
        dy = rng.standard_normal((n, c))
        eps = 1e-5
        tx, tg, tb = (torch.tensor(a, requires_grad=True) for a in (x, gamma, beta))
        y = torch.nn.functional.batch_norm(tx, None, None, tg, tb, training=True, eps=eps)
        y.backward(torch.tensor(dy))
        got = _call(backward, x.copy(), gamma.copy(), beta.copy(), dy.copy(), eps)
        check(isinstance(got, tuple) and len(got) == 3, "return the tuple (dx, dgamma, dbeta)")
        for g, w, name in zip(got, (tx.grad, tg.grad, tb.grad), ("dx", "dgamma", "dbeta")):
            check_close(np.asarray(g, dtype=float), w.numpy(), name=f"{name} for a batch of {n} rows",
                        rtol=1e-6, atol=1e-9)
    passed("batch-norm backward")
