"""Checkers for the exercises of the training notebooks (02-08, 02-09).

Each checker calls the reader's function on random inputs and compares it with the library
(:mod:`thesislib.learning.optim`, :mod:`~thesislib.learning.conv`) or with ``torch``
(autograd, ``torch.nn.functional``); it raises :class:`~thesislib.checks.ExerciseError` with a
helpful message on a wrong answer and prints ``✓ <exercise>: correct`` on a right one.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from thesislib.checks._core import ExerciseError, check, check_close, passed
from thesislib.learning import conv, optim

__all__ = ["exercise_adam_step", "exercise_leaky_relu_std", "exercise_softmax_ce_grad",
           "exercise_conv_output_size", "exercise_max_pool_backward", "exercise_conv2d_weight_grad"]


def _call(fn: Callable, *args, **kwargs):
    """Call the reader's function; a missing solution becomes an :class:`ExerciseError`."""
    try:
        return fn(*args, **kwargs)
    except NotImplementedError as exc:
        raise ExerciseError(f"not implemented yet ({exc})") from exc


def exercise_adam_step(adam_step: Callable) -> None:
    """Check one Adam update ``adam_step(theta, grad, v, r, t, eta, beta1, beta2, eps)``.

    The function gets the parameters :math:`\\Theta`, the gradient, the moments
    :math:`v, r` of the previous step and the step number :math:`t \\ge 1` and must return the
    new ``(theta, v, r)`` with bias correction (§2.3.3).  It is run for 30 steps on random
    gradients (one block of tiny gradients, where the position of :math:`\\epsilon` matters)
    and compared after every step with :class:`thesislib.learning.optim.Adam`.
    """
    rng = np.random.default_rng(21)
    eta, beta1, beta2, eps = 0.05, 0.8, 0.99, 1e-8
    theta = rng.standard_normal(6)
    v, r = np.zeros(6), np.zeros(6)
    reference = [theta.copy()]
    adam = optim.Adam(eta=eta, beta1=beta1, beta2=beta2, eps=eps)
    scale = np.array([1.0, 1.0, 1.0, 1e-5, 1e-5, 1e-5])
    for t in range(1, 31):
        grad = scale * rng.standard_normal(6)
        out = _call(adam_step, theta.copy(), grad.copy(), v.copy(), r.copy(), t, eta, beta1,
                    beta2, eps)
        check(isinstance(out, tuple) and len(out) == 3,
              "adam_step must return a tuple (theta, v, r)")
        theta, v, r = (np.asarray(a, dtype=float) for a in out)
        adam.step(reference, [grad])
        check_close(v, adam.state[0]["v"], name=f"first moment v after step {t}")
        check_close(r, adam.state[0]["r"], name=f"second moment r after step {t}")
        check_close(theta, reference[0], name=f"theta after step {t}", rtol=1e-6, atol=1e-9)
    passed("Adam update step")


def exercise_leaky_relu_std(std_fn: Callable[[int, float], float]) -> None:
    """Check ``std_fn(n_in, a)``: the weight scale that keeps the variance through leaky ReLUs.

    For :math:`\\sigma(z) = \\max(z, a z)`, :math:`0 \\le a \\le 1`, and zero-mean symmetric
    pre-activations, :math:`\\mathbb E[\\sigma(z)^2] = \\frac{1 + a^2}{2}\\mathrm{Var}(z)`, so
    :math:`\\mathrm{Var}(z_l) = n_{in}\\mathrm{Var}(W)\\frac{1+a^2}{2}\\mathrm{Var}(z_{l-1})` and

    .. math:: \\mathrm{std}(W) = \\sqrt{\\frac{2}{(1 + a^2)\\,n_{in}}}

    (He's :math:`\\sqrt{2/n_{in}}` at :math:`a = 0`, LeCun's :math:`\\sqrt{1/n_{in}}` at
    :math:`a = 1`).  Checked for random fan-ins and slopes drawn here, and by pushing data
    through 30 layers of width 400 initialised with the answer: the variance must stay within
    a factor 10 of the first layer's.  (With the right scale the log of that ratio is a random
    walk with a standard deviation of about 0.41 over 30 layers, so a factor 3 would fail a
    correct answer about once in a hundred draws; a factor 10 is 5.6 standard deviations.  A
    wrong slope term, e.g. :math:`1 + a` for :math:`1 + a^2`, changes the variance by a factor
    :math:`((1+a^2)/(1+a))^{30} < 10^{-2}` at the slopes drawn for this part.)
    """
    rng = np.random.default_rng()
    for _ in range(8):
        n_in, a = int(rng.integers(1, 5000)), float(rng.uniform(0.0, 1.0))
        got = _call(std_fn, n_in, a)
        check(np.isscalar(got) or np.ndim(got) == 0,
              f"std_fn({n_in}, {a:.3g}) must return one number, got {type(got).__name__}")
        check_close(float(got), np.sqrt(2.0 / ((1.0 + a * a) * n_in)), name=f"std_fn({n_in}, a={a:.3g})",
                    rtol=1e-9)
    a, width = float(rng.uniform(0.3, 0.5)), 400
    h = rng.standard_normal((500, width))
    variances = []
    for _ in range(30):
        z = h @ (float(_call(std_fn, width, a)) * rng.standard_normal((width, width)))
        variances.append(z.var())
        h = np.maximum(z, a * z)
    ratio = variances[-1] / variances[0]
    check(1 / 10 < ratio < 10, f"with your scale the variance changes by {ratio:.3g} over 30 layers")
    passed("leaky-ReLU initialization scale")


def exercise_softmax_ce_grad(grad_fn: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
    """Check ``grad_fn(logits, labels)``: the gradient of the mean softmax cross-entropy.

    ``logits`` has shape (N, K), ``labels`` integer classes (N,); the answer is
    :math:`(\\mathrm{softmax}(x) - t)/N` (Eq. 2.129-2.132), compared with
    ``torch.nn.functional.cross_entropy`` autograd on random logits, including logits of size
    ~1000 where a softmax without the log-sum-exp shift overflows.
    """
    import torch
    import torch.nn.functional as F

    rng = np.random.default_rng(22)
    for n, k, scale in ((1, 3, 1.0), (5, 4, 3.0), (8, 10, 1.0), (4, 3, 1000.0)):
        logits = scale * rng.standard_normal((n, k))
        labels = rng.integers(0, k, n)
        x = torch.tensor(logits, requires_grad=True)
        F.cross_entropy(x, torch.tensor(labels)).backward()
        got = np.asarray(_call(grad_fn, logits.copy(), labels.copy()), dtype=float)
        check_close(got, x.grad.numpy(), name=f"gradient for logits of shape {(n, k)}"
                    f"{' (large logits)' if scale > 100 else ''}", rtol=1e-6, atol=1e-9)
    passed("softmax cross-entropy gradient")


def exercise_conv_output_size(size_fn: Callable[[int, int, int, int], int]) -> None:
    """Check ``size_fn(n, kernel, stride, padding)``: the output length of a convolution.

    Compared with the output shape of ``torch.nn.functional.conv2d`` for 60 random
    combinations drawn here, including strides that do not divide :math:`n + 2P - K`.
    """
    import torch
    import torch.nn.functional as F

    rng = np.random.default_rng()
    for _ in range(60):
        n, k, s, p = (int(v) for v in (rng.integers(1, 40), rng.integers(1, 8), rng.integers(1, 5),
                                       rng.integers(0, 4)))
        if n + 2 * p < k or p > k // 2:
            continue  # torch requires padding <= kernel / 2
        y = F.conv2d(torch.zeros(1, 1, n, 1), torch.zeros(1, 1, k, 1), stride=s, padding=(p, 0))
        got = _call(size_fn, n, k, s, p)
        check(got == y.shape[2],
              f"size_fn(n={n}, kernel={k}, stride={s}, padding={p}) returned "
              f"{got}, torch's conv2d gives {y.shape[2]}")
    passed("convolution output size")


def exercise_max_pool_backward(backward: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
    """Check ``backward(grad_y, x)``: the gradient of non-overlapping 2x2 max pooling.

    ``x`` has shape (N, C, H, W) with even H, W, ``grad_y`` shape (N, C, H/2, W/2); the answer
    routes every ``grad_y`` entry to the position of its window's maximum (Eq. 2.124) and is
    compared with :func:`thesislib.learning.conv.max_pool2d_backward` on random inputs.
    """
    rng = np.random.default_rng(23)
    for shape in ((1, 1, 2, 2), (2, 3, 4, 6), (1, 2, 8, 8)):
        x = rng.standard_normal(shape)
        grad_y = rng.standard_normal((shape[0], shape[1], shape[2] // 2, shape[3] // 2))
        got = np.asarray(_call(backward, grad_y.copy(), x.copy()), dtype=float)
        check_close(got, conv.max_pool2d_backward(grad_y, x, 2), name=f"gradient for x of "
                    f"shape {shape}", rtol=1e-12, atol=1e-12)
    passed("max-pooling backward")


def exercise_conv2d_weight_grad(weight_grad: Callable) -> None:
    """Check ``weight_grad(x, grad_y, kernel, stride, padding)``: :math:`\\partial L/\\partial W` of Eq. 2.121.

    For :math:`y_{o,h,w} = \\sum_{c,k_h,k_w} W_{o,c,k_h,k_w}\\, x_{c, Sh + k_h - P, Sw + k_w - P}`
    (zero outside the image) and a batch :math:`n`,

    .. math:: \\frac{\\partial L}{\\partial W_{o,c,k_h,k_w}} = \\sum_{n,h,w}
              \\frac{\\partial L}{\\partial y_{n,o,h,w}}\\; x_{n,c,Sh + k_h - P, Sw + k_w - P} ,

    a cross-correlation of the input with the (strided) output gradient.  ``x`` has shape
    ``(N, C_in, H, W)``, ``grad_y`` ``(N, C_out, H_out, W_out)``, the answer
    ``(C_out, C_in, kernel, kernel)``.  Compared with torch autograd of
    ``torch.nn.functional.conv2d`` on random shapes, strides and paddings drawn here.
    """
    import torch
    import torch.nn.functional as F

    rng = np.random.default_rng()
    for trial in range(5):
        n, ci, co = (int(v) for v in rng.integers(1, 4, 3))
        # the first case always has a kernel that a flip changes and a stride > 1, so that a
        # flipped (true-convolution) or stride-ignoring answer cannot pass by the luck of the draw
        k = int(rng.integers(2, 5)) if trial == 0 else int(rng.integers(1, 5))
        s = int(rng.integers(2, 4)) if trial == 0 else int(rng.integers(1, 4))
        p = int(rng.integers(0, k // 2 + 1))
        h, w = (int(v) for v in rng.integers(k, 12, 2))
        x = rng.standard_normal((n, ci, h, w))
        tw = torch.tensor(rng.standard_normal((co, ci, k, k)), requires_grad=True)
        y = F.conv2d(torch.tensor(x), tw, stride=s, padding=p)
        gy = rng.standard_normal(tuple(y.shape))
        y.backward(torch.tensor(gy))
        got = _call(weight_grad, x.copy(), gy.copy(), k, s, p)
        check_close(np.asarray(got, dtype=float), tw.grad.numpy(),
                    name=f"dL/dW for x {x.shape}, kernel {k}, stride {s}, padding {p}", rtol=1e-8, atol=1e-10)
    passed("convolution weight gradient")
