"""Checkers for the exercises of notebooks 02-02, 02-03 and 02-04 (convex analysis, §2.2).

Every checker compares the reader's function with the library on random inputs (and with a
mathematical property where one exists), raises :class:`thesislib.checks.ExerciseError` with a
message that says what is wrong, and prints a confirmation line when everything agrees.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from thesislib import imaging
from thesislib.checks._core import check, check_close, passed
from thesislib.convex import algorithms, conjugate, prox

__all__ = ["exercise_conjugate_on_grid", "exercise_biconjugate", "exercise_prox_l1",
           "exercise_moreau_sq_l2", "exercise_fista_step", "exercise_pd_rof_step",
           "exercise_huber_conjugate", "exercise_prox_group_lasso", "exercise_lasso_gap"]


def _nonconvex_samples(rng: np.random.Generator, x: np.ndarray) -> list[np.ndarray]:
    """Test functions on the grid ``x``: a parabola, |x|, a double well, a random wiggle."""
    return [0.5 * x ** 2, np.abs(x), np.minimum((x - 1) ** 2, (x + 1) ** 2),
            np.sin(3 * x) + 0.2 * x ** 2 + 0.1 * rng.standard_normal(x.size)]


def exercise_conjugate_on_grid(conj: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
                               ) -> None:
    """Check a reader's discrete convex conjugate ``conj(f_values, x_grid, y_grid)``.

    It must return :math:`f^*(y_j) = \\max_i x_i y_j - f(x_i)` (Eq. 2.49) for every slope:
    the conjugate of :math:`\\frac12 x^2` must be :math:`\\frac12 y^2`, and on further
    (non-convex) functions the values must match :func:`thesislib.convex.conjugate.conjugate_on_grid`.

    Raises
    ------
    thesislib.checks.ExerciseError
        If a shape or value differs.
    """
    rng = np.random.default_rng(21)
    x, y = np.linspace(-3, 3, 301), np.linspace(-2, 2, 41)
    got = np.asarray(conj(0.5 * x ** 2, x.copy(), y.copy()), dtype=float)
    check_close(got, 0.5 * y ** 2, name="conjugate of x^2/2 (should be y^2/2)", atol=1e-9)
    for k, f in enumerate(_nonconvex_samples(rng, x)):
        got = np.asarray(conj(f.copy(), x.copy(), y.copy()), dtype=float)
        check_close(got, conjugate.conjugate_on_grid(f, x, y), name=f"conjugate of test function {k}",
                    atol=1e-9)
    passed("Exercise: discrete convex conjugate")


def exercise_biconjugate(biconj: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
                         ) -> None:
    """Check a reader's biconjugate ``biconj(f_values, x_grid, y_grid)`` (Eq. 2.50).

    The result lives on ``x_grid``, never exceeds :math:`f`, equals 0 on :math:`[-1, 1]` for
    the double well :math:`\\min((x-1)^2, (x+1)^2)` (the convex envelope, Fig. 2.5c) and matches
    :func:`thesislib.convex.conjugate.biconjugate_on_grid` on further functions.

    Raises
    ------
    thesislib.checks.ExerciseError
        If a shape, the envelope property or a value is wrong.
    """
    rng = np.random.default_rng(22)
    x, y = np.linspace(-3, 3, 301), np.linspace(-8, 8, 801)
    for k, f in enumerate(_nonconvex_samples(rng, x)):
        got = np.asarray(biconj(f.copy(), x.copy(), y.copy()), dtype=float)
        check(got.shape == x.shape, f"biconjugate of test function {k}: expected shape "
                                    f"{x.shape} (values on x_grid), got {got.shape}")
        check(bool(np.all(got <= f + 1e-9)), f"biconjugate of test function {k} exceeds f: "
                                             "f** must be a lower bound of f")
        check_close(got, conjugate.biconjugate_on_grid(f, x, y),
                    name=f"biconjugate of test function {k}", atol=1e-9)
    passed("Exercise: biconjugate = convex envelope")


def exercise_prox_l1(prox_l1: Callable[[np.ndarray, float], np.ndarray]) -> None:
    """Check a reader's prox of :math:`\\tau\\|\\cdot\\|_1` (soft shrinkage, Eq. 2.67).

    Compared with :func:`thesislib.convex.prox.soft_shrink` for several shapes and thresholds
    (including :math:`\\tau = 0`, where the prox is the identity), and checked against the
    definition (Eq. 2.57) at random competitors.

    Raises
    ------
    thesislib.checks.ExerciseError
        If a value differs or a competitor has a lower prox objective.
    """
    rng = np.random.default_rng(23)
    for shape, tau in [((7,), 0.5), ((3, 4), 1.3), ((2, 3, 5), 0.0), ((50,), 0.05)]:
        x = 2 * rng.standard_normal(shape)
        got = np.asarray(prox_l1(x.copy(), tau), dtype=float)
        check_close(got, prox.soft_shrink(x, tau), name=f"prox_l1(x, tau={tau}) for shape {shape}",
                    atol=1e-10)
        obj = lambda z: tau * np.abs(z).sum() + 0.5 * np.sum((z - x) ** 2)  # noqa: E731
        for _ in range(20):
            z = got + 0.01 * rng.standard_normal(shape)
            check(obj(got) <= obj(z) + 1e-12, "a nearby point has a lower prox objective")
    passed("Exercise: prox of the l1 norm")


def exercise_moreau_sq_l2(prox_conj: Callable[[np.ndarray, float, np.ndarray, float], np.ndarray]
                          ) -> None:
    """Check a reader's prox of :math:`\\sigma g^*` for :math:`g = \\frac\\lambda2\\|\\cdot - f\\|^2`.

    ``prox_conj(y, sigma, f, lam)`` obtained by Moreau's decomposition (Eq. 2.63) from
    :func:`thesislib.convex.prox.prox_sq_l2` must equal the closed form
    :math:`\\lambda(y - \\sigma f)/(\\lambda + \\sigma)`
    (:func:`thesislib.convex.prox.prox_sq_l2_conjugate`) for several :math:`\\sigma \\ne 1`.

    Raises
    ------
    thesislib.checks.ExerciseError
        If a value differs.
    """
    rng = np.random.default_rng(24)
    for sigma, lam in [(1.0, 2.0), (0.3, 1.0), (4.0, 0.5), (2.5, 10.0)]:
        y, f = rng.standard_normal((4, 5)), rng.standard_normal((4, 5))
        got = np.asarray(prox_conj(y.copy(), sigma, f.copy(), lam), dtype=float)
        check_close(got, prox.prox_sq_l2_conjugate(y, sigma, f, lam),
                    name=f"prox of sigma g* (sigma={sigma}, lam={lam})", atol=1e-10)
    passed("Exercise: Moreau decomposition of the quadratic data term")


def _lasso(seed: int = 25) -> dict:
    rng = np.random.default_rng(seed)
    M, b, lam = rng.standard_normal((20, 40)), rng.standard_normal(20), 0.5
    return dict(grad=lambda x: M.T @ (M @ x - b), prox=lambda v, t: prox.soft_shrink(v, lam * t),
                step=1.0 / np.linalg.norm(M, 2) ** 2, n=40)


def exercise_fista_step(fista_step: Callable) -> None:
    """Check a reader's FISTA iteration ``fista_step(x_prev, y, t, grad_f, prox_g, step)``.

    It must return ``(x, y_next, t_next)`` of Algorithm 5: the prox-gradient step from ``y``,
    the update of :math:`t` and the extrapolation.  Thirty iterations on a LASSO problem,
    started at ``x_prev = y = 0``, ``t = 1``, must reproduce :func:`thesislib.convex.algorithms.fista`.

    Raises
    ------
    thesislib.checks.ExerciseError
        If an iterate differs.
    """
    p = _lasso()
    ref: list[np.ndarray] = []
    algorithms.fista(p["grad"], p["prox"], np.zeros(p["n"]), step=p["step"], n_iter=30,
                     callback=lambda k, x: ref.append(x.copy()))
    x_prev, y, t = np.zeros(p["n"]), np.zeros(p["n"]), 1.0
    for k, x_ref in enumerate(ref):
        out = fista_step(x_prev, y, t, p["grad"], p["prox"], p["step"])
        check(isinstance(out, tuple) and len(out) == 3,
              "fista_step must return the tuple (x, y_next, t_next)")
        x, y, t = out
        check_close(np.asarray(x, dtype=float), x_ref, name=f"x after iteration {k + 1}",
                    rtol=1e-8, atol=1e-10)
        x_prev = np.asarray(x, dtype=float)
    passed("Exercise: one FISTA step")


def exercise_pd_rof_step(pd_step: Callable) -> None:
    """Check a reader's primal–dual ROF iteration ``pd_step(u, u_bar, p, f, lam, tau, sigma)``.

    It must return ``(u, u_bar, p)`` after one iteration of Algorithm 6 for
    :math:`\\min_u \\|\\nabla u\\|_{2,1} + \\frac\\lambda2\\|u - f\\|^2` with :math:`K = \\nabla`
    (:func:`thesislib.imaging.grad`), :math:`K^* = -\\operatorname{div}`, the dual projection of
    Eq. (2.83), the primal prox of Eq. (2.84) and :math:`\\theta = 1`.  Twenty iterations on a
    small noisy image must reproduce :func:`thesislib.convex.algorithms.primal_dual`.

    Raises
    ------
    thesislib.checks.ExerciseError
        If an iterate differs.
    """
    rng = np.random.default_rng(26)
    f = np.kron(rng.uniform(size=(3, 3)), np.ones((4, 4))) + 0.05 * rng.standard_normal((12, 12))
    lam, tau, sigma = 8.0, 0.25, 0.45
    ref: list[tuple[np.ndarray, np.ndarray]] = []
    algorithms.primal_dual(imaging.grad, lambda q: -imaging.div(q),
                           lambda q, s: prox.project_l2_balls(q),
                           lambda v, t: prox.prox_sq_l2(v, t, f, lam), f, tau=tau, sigma=sigma,
                           norm_K=np.sqrt(8.0), n_iter=20,
                           callback=lambda k, x, y: ref.append((x.copy(), y.copy())))
    u, u_bar, p = f.copy(), f.copy(), np.zeros((2,) + f.shape)
    for k, (u_ref, p_ref) in enumerate(ref):
        out = pd_step(u, u_bar, p, f.copy(), lam, tau, sigma)
        check(isinstance(out, tuple) and len(out) == 3,
              "pd_step must return the tuple (u, u_bar, p)")
        u, u_bar, p = (np.asarray(a, dtype=float) for a in out)
        check_close(p, p_ref, name=f"dual p after iteration {k + 1}", rtol=1e-8, atol=1e-10)
        check_close(u, u_ref, name=f"primal u after iteration {k + 1}", rtol=1e-8, atol=1e-10)
    passed("Exercise: one primal-dual iteration of ROF")


def exercise_huber_conjugate(conj: Callable[[np.ndarray, float, float, float], np.ndarray]) -> None:
    """Check the conjugate of a scaled, shifted Huber function (Eq. 2.20, 2.49).

    For :math:`f(x) = \\alpha\\,h_\\varepsilon(x - c)` with the Huber function
    :math:`h_\\varepsilon` of Eq. (2.20),

    .. math:: f^*(y) = c\\,y + \\frac{\\varepsilon}{2\\alpha}\\,y^2 + \\delta_{[-\\alpha, \\alpha]}(y) ,

    (the rules :math:`(\\alpha g)^*(y) = \\alpha g^*(y/\\alpha)` and
    :math:`g(\\cdot - c)^*(y) = g^*(y) + c y` applied to :math:`h_\\varepsilon^* =
    \\frac\\varepsilon2 y^2 + \\delta_{[-1,1]}`).  ``conj(y, eps, alpha, c)`` is evaluated for
    random parameters drawn here, at slopes inside and outside :math:`[-\\alpha, \\alpha]`
    (where it must return ``inf``), and compared with the closed form and with the discrete
    conjugate :func:`thesislib.convex.conjugate.conjugate_on_grid` of the sampled function.

    Raises
    ------
    thesislib.checks.ExerciseError
        If a finite value differs or a slope outside the domain does not give ``inf``.
    """
    rng = np.random.default_rng()
    for _ in range(5):
        eps, alpha = float(rng.uniform(0.05, 2.0)), float(rng.uniform(0.3, 3.0))
        c = float(rng.uniform(-1.5, 1.5))
        inside = rng.uniform(-0.98, 0.98, 25) * alpha
        outside = np.concatenate([rng.uniform(1.02, 3.0, 5), -rng.uniform(1.02, 3.0, 5)]) * alpha
        y = np.concatenate([inside, outside])
        got = np.asarray(conj(y.copy(), eps, alpha, c), dtype=float)
        check(got.shape == y.shape, f"conj(y, ...) must have the shape of y {y.shape}, got {got.shape}")
        label = f"eps={eps:.3g}, alpha={alpha:.3g}, c={c:.3g}"
        check(bool(np.all(np.isposinf(got[len(inside):]))),
              f"f*(y) must be +inf for |y| > alpha ({label}): f grows only linearly, with slope "
              "alpha, so <x, y> - f(x) is unbounded")
        want = c * inside + eps / (2 * alpha) * inside ** 2
        check_close(got[:len(inside)], want, name=f"f*(y) for |y| < alpha ({label})", rtol=1e-9, atol=1e-10)
        x = np.linspace(c - 60.0, c + 60.0, 240001)
        hx = np.abs(x - c)
        f = alpha * np.where(hx <= eps, hx ** 2 / (2 * eps), hx - eps / 2)
        # the grid maximum of <x, y> - f(x) misses the true one by at most curvature * dx^2 / 8,
        # and the curvature of f is at most alpha / eps: the tolerance follows that bound
        dx = float(x[1] - x[0])
        check_close(got[:len(inside)], conjugate.conjugate_on_grid(f, x, inside),
                    name=f"f*(y) against the discrete conjugate ({label})", rtol=0,
                    atol=1e-9 + 1.01 * alpha / eps * dx ** 2 / 8)
    passed("Exercise: conjugate of the Huber function")


def _group_lasso_reference(y: np.ndarray, tau: float, labels: np.ndarray) -> np.ndarray:
    """Block shrinkage with weights sqrt(|g|), one group per label (independent of the reader)."""
    out = np.zeros_like(y)
    for g in np.unique(labels):
        m = labels == g
        n = float(np.linalg.norm(y[m]))
        t = tau * np.sqrt(m.sum())
        out[m] = 0.0 if n <= t else (1.0 - t / n) * y[m]
    return out


def exercise_prox_group_lasso(prox_group: Callable[[np.ndarray, float, np.ndarray], np.ndarray]
                              ) -> None:
    """Check the prox of the group-lasso norm :math:`\\sum_g \\sqrt{|g|}\\,\\|y_g\\|_2`.

    .. math:: \\operatorname{prox}_{\\tau\\Omega}(y)_g = \\max\\Big(0, 1 -
              \\frac{\\tau\\sqrt{|g|}}{\\|y_g\\|_2}\\Big)\\, y_g ,\\qquad
              \\Omega(y) = \\sum_g \\sqrt{|g|}\\,\\|y_g\\|_2

    for groups given by an integer label per entry (any shape, groups of different sizes,
    not contiguous).  Compared with an independent implementation on random inputs drawn
    here (including groups that are shrunk exactly to zero) and checked against the definition
    (Eq. 2.57) at random competitors.

    Raises
    ------
    thesislib.checks.ExerciseError
        If a value differs (element-wise shrinkage, a missing weight :math:`\\sqrt{|g|}`,
        or groups taken along an axis all do) or a competitor has a lower objective.
    """
    rng = np.random.default_rng()
    for shape in [(12,), (4, 5), (3, 4, 6)]:
        y = 2 * rng.standard_normal(shape)
        labels = rng.integers(0, 5, shape)
        tau = float(rng.uniform(0.2, 1.2))
        got = np.asarray(prox_group(y.copy(), tau, labels.copy()), dtype=float)
        want = _group_lasso_reference(y, tau, labels)
        check_close(got, want, name=f"prox of tau * group norm (tau={tau:.3g}, shape {shape})",
                    atol=1e-10)
        norm = lambda z: sum(np.sqrt((labels == g).sum()) * np.linalg.norm(z[labels == g])  # noqa: E731
                             for g in np.unique(labels))
        obj = lambda z: tau * norm(z) + 0.5 * np.sum((z - y) ** 2)  # noqa: E731
        for _ in range(20):
            z = got + 0.01 * rng.standard_normal(shape)
            check(obj(got) <= obj(z) + 1e-12, "a nearby point has a lower prox objective")
    passed("Exercise: prox of the group-lasso norm")


def _lasso_primal(x, M, b, mu):
    r = M @ x - b
    return 0.5 * float(r @ r) + mu * float(np.abs(x).sum())


def _lasso_gap_reference(x, M, b, mu):
    r = M @ x - b
    scale = min(1.0, mu / max(float(np.max(np.abs(M.T @ r))), 1e-300))
    y = scale * r
    primal = _lasso_primal(x, M, b, mu)
    dual = -0.5 * float(y @ y) - float(y @ b)
    return primal - dual


def exercise_lasso_gap(lasso_gap: Callable[[np.ndarray, np.ndarray, np.ndarray, float], float]
                       ) -> None:
    """Check a primal–dual gap for the LASSO (Eq. 2.73–2.75).

    For :math:`E(x) = \\frac12\\|Mx - b\\|^2 + \\mu\\|x\\|_1` the dual is
    :math:`D(y) = -\\frac12\\|y\\|^2 - \\langle y, b\\rangle` on
    :math:`\\|M^Ty\\|_\\infty \\le \\mu`; the dual point is the scaled residual
    :math:`y = s\\,(Mx - b)`, :math:`s = \\min(1, \\mu/\\|M^T(Mx - b)\\|_\\infty)`, and the gap
    :math:`E(x) - D(y)`.  Checked on random problems drawn here: equal to the reference,
    non-negative at random points (weak duality), and below :math:`10^{-8}\,\max(1, E(x^\star))` at the
    minimiser found by FISTA (problems from a fixed seed, so the check is deterministic; FISTA's last digits
    on an ill-conditioned draw left a gap of about :math:`10^{-8}` of a primal value above 1).

    Raises
    ------
    thesislib.checks.ExerciseError
        If a gap differs from the reference, is negative, or does not vanish at the minimiser.
    """
    rng = np.random.default_rng(20)
    for m, n in [(15, 30), (40, 20)]:
        M, b = rng.standard_normal((m, n)), rng.standard_normal(m)
        mu = float(rng.uniform(0.2, 2.0))
        for _ in range(4):
            x = rng.standard_normal(n) * rng.uniform(0.01, 2.0)
            got = float(lasso_gap(x.copy(), M.copy(), b.copy(), mu))
            want = _lasso_gap_reference(x, M, b, mu)
            check(got >= -1e-9, f"gap {got:.6g} < 0 at a random x: the dual point must be feasible "
                                "(scale the residual so that ||M^T y||_inf <= mu)")
            check_close(got, want, name=f"gap at a random x (M {m}x{n}, mu={mu:.3g})", rtol=1e-8, atol=1e-10)
        L = float(np.linalg.norm(M, 2) ** 2)
        x_star = algorithms.fista(lambda v: M.T @ (M @ v - b), lambda v, t: prox.soft_shrink(v, mu * t),
                                  np.zeros(n), L=L, n_iter=20000, tol=1e-15).x
        got = float(lasso_gap(x_star, M.copy(), b.copy(), mu))
        primal = _lasso_primal(x_star, M, b, mu)
        check(abs(got) < 1e-8 * max(1.0, primal), f"the gap at the minimiser should vanish, got {got:.3g} "
                                                  f"(primal value {primal:.3g})")
    passed("Exercise: primal-dual gap of the LASSO")
