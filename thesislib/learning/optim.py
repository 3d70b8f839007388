"""First-order optimizers for network training, step for step equal to ``torch.optim``.

Thesis: §2.3.3 "Network Optimization", Algorithm 7 and the update rules that replace its
line 4 (momentum, Nesterov, Adagrad, RMSProp, Adam).

Every optimizer keeps its state (momentum buffers, squared-gradient sums, step counter) per
parameter and updates a list of numpy arrays *in place* with ``step(params, grads)``.  The
hyper-parameters carry the thesis's names; the defaults are PyTorch's.  Mapping of names:

=============  =====================  ===============================================
class          thesis                 ``torch.optim``
=============  =====================  ===============================================
SGD            eta                    ``SGD(lr=eta)``
Momentum       eta, beta              ``SGD(lr=eta, momentum=beta)``
Nesterov       eta, beta              ``SGD(lr=eta, momentum=beta, nesterov=True)``
Adagrad        eta, eps               ``Adagrad(lr=eta, eps=eps)``
RMSProp        eta, beta, eps         ``RMSprop(lr=eta, alpha=beta, eps=eps)``
Adam           eta, beta1, beta2, eps ``Adam(lr=eta, betas=(beta1, beta2), eps=eps)``
=============  =====================  ===============================================

Where the thesis's OCR'd formulas leave the position of ``eps`` open we follow PyTorch: it is
added to the square root, :math:`\\sqrt{r} + \\epsilon`.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from thesislib._validate import check_int, check_interval, check_nonneg, check_positive

__all__ = ["Optimizer", "SGD", "Momentum", "Nesterov", "Adagrad", "RMSProp", "Adam",
           "minibatch_sgd", "SGDHistory", "cosine_anneal"]


def cosine_anneal(t: float, total: float, start: float, end: float) -> float:
    r"""Cosine annealing (Loshchilov & Hutter, 2017) from ``start`` to ``end`` over ``total``.

    .. math:: \eta(t) = \eta_\text{end} + \tfrac12 (\eta_\text{start} - \eta_\text{end})
              \Big(1 + \cos\frac{\pi \min(t, T)}{T}\Big)

    The one formula behind the training scripts' schedules (per epoch in
    :func:`thesislib.depth.train.lr_factor`, per step in :func:`thesislib.fusion.train.lr_at`);
    a pure function of ``t``, so a resumed run uses exactly the rates of an uninterrupted one.

    Parameters
    ----------
    t : float
        Elapsed epochs or steps, :math:`t \ge 0`; past ``total`` the value stays ``end``.
    total : float
        :math:`T > 0`.
    start, end : float
        The values at :math:`t = 0` and :math:`t \ge T` (learning rates or factors).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If ``total <= 0`` or ``t < 0``.

    Thesis: §2.3.3 (Network Optimization: the learning rate is decreased during training)
    """
    if not total > 0:
        raise ValueError(f"cosine_anneal: total must be > 0, got {total!r}")
    if not t >= 0:
        raise ValueError(f"cosine_anneal: t must be >= 0, got {t!r}")
    return float(end + 0.5 * (start - end) * (1.0 + np.cos(np.pi * min(t, total) / total)))


class Optimizer:
    """Base class: validates ``step(params, grads)`` and keeps per-parameter state.

    Subclasses implement :meth:`_update`, which receives one parameter array, its gradient and
    its state dictionary and changes the parameter in place.  ``state[j]["step"]`` is the
    iteration counter :math:`i` of parameter ``j`` (1 after the first step).

    Parameters
    ----------
    eta : float
        Step size :math:`\\eta > 0` (torch ``lr``).

    Raises
    ------
    ValueError
        If ``eta <= 0`` or not finite.
    TypeError
        If a hyper-parameter is not a real number.

    Thesis: §2.3.3, line 4 of Algorithm 7.
    """

    def __init__(self, eta: float) -> None:
        self.eta = check_positive(eta, "eta", type(self).__name__)
        self.state: list[dict[str, np.ndarray | int]] | None = None

    def _validate(self, params: Sequence[np.ndarray], grads: Sequence[np.ndarray]) -> None:
        cls = type(self).__name__
        if len(params) != len(grads):
            raise ValueError(f"{cls}.step: got {len(params)} params but {len(grads)} grads")
        if self.state is not None and len(self.state) != len(params):
            raise ValueError(f"{cls}.step: optimizer holds state for {len(self.state)} "
                             f"parameters, got {len(params)}")
        for i, (p, g) in enumerate(zip(params, grads)):
            if not isinstance(p, np.ndarray) or not np.issubdtype(p.dtype, np.floating):
                raise TypeError(f"{cls}.step: params[{i}] must be a floating numpy array "
                                f"(updated in place), got {type(p).__name__}"
                                f"{'' if not isinstance(p, np.ndarray) else ' of ' + str(p.dtype)}")
            if not np.all(np.isfinite(p)):
                raise ValueError(f"{cls}.step: params[{i}] contains non-finite values")
            g = np.asarray(g)
            if not (np.issubdtype(g.dtype, np.floating) or np.issubdtype(g.dtype, np.integer)):
                raise TypeError(f"{cls}.step: grads[{i}] must be a real numeric array, "
                                f"got dtype {g.dtype}")
            if g.shape != p.shape:
                raise ValueError(f"{cls}.step: grads[{i}] has shape {g.shape}, "
                                 f"params[{i}] has shape {p.shape}")
            if not np.all(np.isfinite(g)):
                raise ValueError(f"{cls}.step: grads[{i}] contains non-finite values")

    def step(self, params: Sequence[np.ndarray], grads: Sequence[np.ndarray]) -> None:
        """Apply one update :math:`\\Theta \\leftarrow \\Theta + \\Delta\\Theta` in place.

        Parameters
        ----------
        params : list of ndarray
            The parameters :math:`\\Theta` (any shapes, floating dtype); changed in place.
        grads : list of ndarray
            The (sub-)gradients :math:`\\partial_\\Theta g(\\Theta)`, same shapes.

        Raises
        ------
        ValueError
            If the lists differ in length, a shape differs, or a parameter or gradient is not
            finite.
        TypeError
            If a parameter is not a floating numpy array or a gradient is not numeric.
        """
        self._validate(params, grads)
        if self.state is None:
            self.state = [{"step": 0} for _ in params]
        for p, g, s in zip(params, grads, self.state):
            s["step"] = int(s["step"]) + 1
            self._update(p, np.asarray(g, dtype=p.dtype), s)

    def _update(self, p: np.ndarray, g: np.ndarray, s: dict) -> None:  # pragma: no cover
        raise NotImplementedError


class SGD(Optimizer):
    """Vanilla (mini-batch) gradient descent, line 4 of Algorithm 7.

    .. math:: \\Delta\\Theta^{(i)} = -\\eta\\, \\partial_{\\Theta^{(i)}} g(\\Theta^{(i)})

    Parameters
    ----------
    eta : float
        Step size (learning rate) :math:`\\eta > 0`; torch ``lr``, default 1e-3.

    Raises
    ------
    ValueError
        If ``eta <= 0``.

    Thesis: §2.3.3, Algorithm 7.
    """

    def __init__(self, eta: float = 1e-3) -> None:
        super().__init__(eta)

    def _update(self, p, g, s):
        p -= self.eta * g


class Momentum(Optimizer):
    """Gradient descent with a momentum term (heavy ball).

    .. math::
        v^{(i)} = \\beta v^{(i-1)} + \\partial_{\\Theta^{(i)}} g(\\Theta^{(i)}), \\quad
        \\Delta\\Theta^{(i)} = -\\eta v^{(i)}, \\quad v^{(0)} = 0

    Parameters
    ----------
    eta : float
        Step size :math:`\\eta > 0`; torch ``lr``, default 1e-3.
    beta : float
        Momentum :math:`\\beta \\in [0, 1)`; torch ``momentum``.  torch's default is 0 (plain
        SGD); we use 0.9, the most common choice (the thesis mentions 0.99).

    Raises
    ------
    ValueError
        If ``eta <= 0`` or ``beta`` is outside [0, 1).

    Thesis: §2.3.3, "momentum term", update of line 4 of Algorithm 7.
    """

    def __init__(self, eta: float = 1e-3, beta: float = 0.9) -> None:
        super().__init__(eta)
        self.beta = check_interval(beta, "beta", type(self).__name__, 0, 1)

    def _velocity(self, g: np.ndarray, s: dict) -> np.ndarray:
        if "v" not in s:
            s["v"] = g.copy()  # v^(1) = beta * 0 + g
        else:
            s["v"] *= self.beta
            s["v"] += g
        return s["v"]

    def _update(self, p, g, s):
        p -= self.eta * self._velocity(g, s)


class Nesterov(Momentum):
    """Nesterov accelerated gradient in the look-ahead parametrization used by torch.

    The thesis evaluates the gradient at the look-ahead point,
    :math:`v^{(i)} = \\beta v^{(i-1)} + \\partial g(\\Theta^{(i)} - \\beta v^{(i-1)})`,
    with :math:`\\Delta\\Theta^{(i)} = -\\eta v^{(i)}`.  Since the momentum part of the step
    moves :math:`\\Theta` by :math:`-\\eta\\beta v^{(i-1)}`, the consistent look-ahead point is
    :math:`\\Theta^{(i)} - \\eta\\beta v^{(i-1)}` (the thesis's form with :math:`\\eta` absorbed
    into :math:`v`); we use that one.
    Writing the iteration in the shifted variable :math:`\\Phi = \\Theta - \\eta\\beta v`
    (the point where gradients are taken) gives the form that needs only the gradient at the
    current parameters, which is what torch (and this class) implements:

    .. math::
        v^{(i)} = \\beta v^{(i-1)} + \\partial g(\\Phi^{(i)}), \\quad
        \\Delta\\Phi^{(i)} = -\\eta\\,\\big(\\partial g(\\Phi^{(i)}) + \\beta v^{(i)}\\big)

    Parameters
    ----------
    eta : float
        Step size :math:`\\eta > 0`; torch ``lr``, default 1e-3.
    beta : float
        Momentum :math:`\\beta \\in [0, 1)`; torch ``momentum`` (with ``nesterov=True``),
        default 0.9.

    Raises
    ------
    ValueError
        If ``eta <= 0`` or ``beta`` is outside [0, 1).

    Thesis: §2.3.3, "Nesterov accelerated gradient".
    """

    def _update(self, p, g, s):
        v = self._velocity(g, s)
        p -= self.eta * (g + self.beta * v)


class Adagrad(Optimizer):
    """Adagrad: per-component step sizes from the running sum of squared gradients.

    .. math::
        r^{(i)} = r^{(i-1)} + \\partial g \\odot \\partial g, \\quad
        \\Delta\\Theta^{(i)} = -\\eta\\, \\frac{\\partial g}{\\sqrt{r^{(i)}} + \\epsilon},
        \\quad r^{(0)} = 0

    Parameters
    ----------
    eta : float
        Step size :math:`\\eta > 0`; torch ``lr``, default 1e-2.
    eps : float
        :math:`\\epsilon \\ge 0` added to the square root; torch ``eps``, default 1e-10.

    Raises
    ------
    ValueError
        If ``eta <= 0`` or ``eps < 0``.

    Thesis: §2.3.3, "Adagrad".
    """

    def __init__(self, eta: float = 1e-2, eps: float = 1e-10) -> None:
        super().__init__(eta)
        self.eps = check_nonneg(eps, "eps", type(self).__name__)

    def _update(self, p, g, s):
        s.setdefault("r", np.zeros_like(p))
        s["r"] += g * g
        p -= self.eta * g / (np.sqrt(s["r"]) + self.eps)


class RMSProp(Optimizer):
    """RMSProp: Adagrad with an exponentially decaying average of squared gradients.

    .. math::
        r^{(i)} = \\beta r^{(i-1)} + (1 - \\beta)\\, \\partial g \\odot \\partial g, \\quad
        \\Delta\\Theta^{(i)} = -\\eta\\, \\frac{\\partial g}{\\sqrt{r^{(i)}} + \\epsilon}

    Parameters
    ----------
    eta : float
        Step size :math:`\\eta > 0`; torch ``lr``, default 1e-2.
    beta : float
        Decay :math:`\\beta \\in [0, 1)`; torch ``alpha``, default 0.99.
    eps : float
        :math:`\\epsilon \\ge 0`; torch ``eps``, default 1e-8.

    Raises
    ------
    ValueError
        If ``eta <= 0``, ``beta`` outside [0, 1) or ``eps < 0``.

    Thesis: §2.3.3, "RMSProp".
    """

    def __init__(self, eta: float = 1e-2, beta: float = 0.99, eps: float = 1e-8) -> None:
        super().__init__(eta)
        self.beta = check_interval(beta, "beta", type(self).__name__, 0, 1)
        self.eps = check_nonneg(eps, "eps", type(self).__name__)

    def _update(self, p, g, s):
        s.setdefault("r", np.zeros_like(p))
        s["r"] *= self.beta
        s["r"] += (1.0 - self.beta) * g * g
        p -= self.eta * g / (np.sqrt(s["r"]) + self.eps)


class Adam(Optimizer):
    """Adam: bias-corrected first and second moments of the gradient.

    .. math::
        v^{(i)} = \\beta_1 v^{(i-1)} + (1 - \\beta_1) \\partial g, \\quad
        r^{(i)} = \\beta_2 r^{(i-1)} + (1 - \\beta_2) \\partial g \\odot \\partial g,

        \\hat v^{(i)} = \\frac{v^{(i)}}{1 - \\beta_1^i}, \\quad
        \\hat r^{(i)} = \\frac{r^{(i)}}{1 - \\beta_2^i}, \\quad
        \\Delta\\Theta^{(i)} = -\\eta\\, \\frac{\\hat v^{(i)}}{\\sqrt{\\hat r^{(i)}} + \\epsilon}

    Parameters
    ----------
    eta : float
        Step size :math:`\\eta > 0`; torch ``lr``, default 1e-3.
    beta1, beta2 : float
        Moment decays in [0, 1); torch ``betas``, defaults 0.9 and 0.999.
    eps : float
        :math:`\\epsilon \\ge 0`; torch ``eps``, default 1e-8.

    Raises
    ------
    ValueError
        If ``eta <= 0``, a beta outside [0, 1) or ``eps < 0``.

    Thesis: §2.3.3, "Adam".
    """

    def __init__(self, eta: float = 1e-3, beta1: float = 0.9, beta2: float = 0.999,
                 eps: float = 1e-8) -> None:
        super().__init__(eta)
        self.beta1 = check_interval(beta1, "beta1", type(self).__name__, 0, 1)
        self.beta2 = check_interval(beta2, "beta2", type(self).__name__, 0, 1)
        self.eps = check_nonneg(eps, "eps", type(self).__name__)

    def _update(self, p, g, s):
        s.setdefault("v", np.zeros_like(p))
        s.setdefault("r", np.zeros_like(p))
        t = int(s["step"])
        s["v"] *= self.beta1
        s["v"] += (1.0 - self.beta1) * g
        s["r"] *= self.beta2
        s["r"] += (1.0 - self.beta2) * g * g
        v_hat = s["v"] / (1.0 - self.beta1 ** t)
        r_hat = s["r"] / (1.0 - self.beta2 ** t)
        p -= self.eta * v_hat / (np.sqrt(r_hat) + self.eps)


@dataclass
class SGDHistory:
    """What :func:`minibatch_sgd` records: one loss per mini-batch step and per epoch.

    Attributes
    ----------
    step_loss : list of float
        Mini-batch loss of every iteration :math:`i` (before its update).
    epoch_loss : list of float
        Size-weighted mean of the mini-batch losses of each epoch.

    Thesis: §2.3.3, Algorithm 7.
    """

    step_loss: list[float] = field(default_factory=list)
    epoch_loss: list[float] = field(default_factory=list)


LossGrad = Callable[[Sequence[np.ndarray], np.ndarray, np.ndarray],
                    tuple[float, Sequence[np.ndarray]]]


def minibatch_sgd(loss_grad: LossGrad, params: Sequence[np.ndarray], inputs: np.ndarray,
                  targets: np.ndarray, *, batch_size: int, epochs: int,
                  optimizer: Optimizer | None = None, seed: int = 0,
                  callback: Callable[[int, Sequence[np.ndarray]], None] | None = None,
                  ) -> SGDHistory:
    """Mini-batch (sub-)gradient descent, Algorithm 7.

    Each epoch shuffles the training set with a seeded generator and walks through it in
    mini-batches :math:`\\mathcal{B}^{(i)}` of size :math:`B` (the last one may be smaller):

    .. math::
        \\partial_{\\Theta^{(i)}} g(\\Theta^{(i)}) \\approx \\frac{1}{|\\mathcal{B}^{(i)}|}
        \\sum_{(s,t) \\in \\mathcal{B}^{(i)}} \\partial_\\Theta
        \\mathcal{L}(f(s, \\Theta^{(i)}), t), \\qquad
        \\Theta^{(i+1)} = \\Theta^{(i)} + \\Delta\\Theta^{(i)}

    where :math:`\\Delta\\Theta^{(i)}` is the optimizer's update (plain SGD: line 4).

    Parameters
    ----------
    loss_grad : callable
        ``loss_grad(params, s_batch, t_batch) -> (loss, grads)``: the mean loss over the
        mini-batch and its gradients, one array per parameter.
    params : list of ndarray
        Initial parameters :math:`\\Theta^{(0)}`; updated in place.
    inputs, targets : ndarray
        Training set :math:`\\mathcal{D}`, samples along axis 0 (same length K).
    batch_size : int
        Mini-batch size :math:`B \\ge 1`.
    epochs : int
        Number of passes over :math:`\\mathcal{D}` (the "until converged" of line 1).
    optimizer : Optimizer, optional
        Update rule for line 4; default ``SGD(eta=0.01)``.
    seed : int
        Seed of the shuffling generator.
    callback : callable, optional
        Called as ``callback(epoch, params)`` after every epoch.

    Returns
    -------
    SGDHistory
        Mini-batch losses and mean loss per epoch.

    Raises
    ------
    ValueError
        If ``batch_size`` or ``epochs`` is not an int >= 1, or inputs and targets differ in
        length.

    Thesis: §2.3.3, Algorithm 7.
    """
    for name, value in (("batch_size", batch_size), ("epochs", epochs)):
        check_int(value, name, "minibatch_sgd", minimum=1)
    inputs, targets = np.asarray(inputs), np.asarray(targets)
    if len(inputs) != len(targets) or len(inputs) == 0:
        raise ValueError(f"minibatch_sgd: inputs and targets need the same non-zero length, "
                         f"got {len(inputs)} and {len(targets)}")
    optimizer = SGD(eta=0.01) if optimizer is None else optimizer
    rng = np.random.default_rng(seed)
    history = SGDHistory()
    for epoch in range(int(epochs)):
        order = rng.permutation(len(inputs))
        losses, sizes = [], []
        for start in range(0, len(order), int(batch_size)):
            idx = order[start:start + int(batch_size)]
            loss, grads = loss_grad(params, inputs[idx], targets[idx])
            optimizer.step(params, grads)
            losses.append(float(loss))
            sizes.append(len(idx))
        history.step_loss.extend(losses)
        history.epoch_loss.append(float(np.average(losses, weights=sizes)))
        if callback is not None:
            callback(epoch, params)
    return history
