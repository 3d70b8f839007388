r"""Guided depth super-resolution (thesis §3.4.6, Fig. 3.19, Tables 3.9–3.10).

A high-resolution intensity image :math:`g` (shape ``(f h, f w)``) is available beside the
low-resolution depth :math:`s` (``(h, w)``).  The two cannot be concatenated at the input
(different resolutions), so the thesis proposes two ways to bring :math:`g` into
MSRCNN(5, d, r) (Fig. 3.19):

* :class:`GuidedStageNet` (n): a guidance network of n convolutions on :math:`g` whose
  features are concatenated with the **last** feature stage of the depth network, before
  its last convolution; n = 0 concatenates the intensities themselves.
* :class:`GuidedInverseNet` (n): the guidance network has one stage of n convolutions per
  resolution, with 2×2 max pooling between the stages (from :math:`f h` down to :math:`h`,
  the "inverse" of the depth network's up-sampling path); its features are concatenated
  with the depth features at **every** resolution: before the first convolution of every
  up-sampling module and before the last convolution.

:class:`GuidedPDNet` puts NLHuber\ :sub:`7`-L2 (K unrolled primal–dual iterations) on a
guided network, with the regularisation weights of Eq. (3.31) from the network's features
and, optionally, from the guidance image (:func:`guided_weights`).

Conventions (the thesis's Fig. 3.19 is not in the OCR text; written down once here):

* A concatenation followed by a convolution is computed as the sum of two convolutions,
  :math:`W * [h; G] = W_h * h + W_G * G`, with :math:`W_G` bias-free, so the depth part *is* an
  :class:`~thesislib.depth.networks.MSRCNN` (attribute ``net``) and the parameter count equals
  the concatenation's.  :math:`W_G` and the guidance convolutions feeding it are new; with
  :math:`W_G = 0` (the initialisation of :func:`from_unguided`) a guided network computes
  exactly the unguided Net it starts from — fine-tuning starts at the Net.
* Guidance convolutions are :math:`3\times3` with ``guide_width`` maps (16; the depth part of
  the shipped nets has 32, the thesis 64) and ReLU, orthogonal initialisation as
  :mod:`thesislib.depth.networks`; the network sees :math:`g - 1/2`.
* The guide is an intensity image in :math:`[0, 1]`: the renders' tone-mapped luminance
  (:func:`thesislib.depth.render.tonemap`) for training, the Rec. 709 luma of the
  (gamma-encoded) Middlebury colour view for evaluation (:func:`guide_intensity`); the thesis
  says only "intensity image".

Parameter counts (:math:`w` depth width, :math:`c` guide width, :math:`L = \log_2 f` stages,
:math:`P` the MSRCNN's count, :math:`a = 10c` the first guidance convolution,
:math:`b = 9c^2 + c` every further one):

.. math:: |\text{GSN}(0)| = P + 9, \qquad |\text{GSN}(n)| = P + a + (n-1) b + 9c, \qquad
          |\text{GIN}(n)| = P + a + ((L+1)n - 1) b + 9cwL + 9c

``python -m thesislib.depth.guided train --config C`` trains one model (resumable),
``tables --configs ... --out J`` evaluates finished runs (Tables 3.9, 3.10), ``export`` ships
the selected one.

Thesis: §3.4.6, Fig. 3.19, Tables 3.9–3.10; §3.3.2, Eq. (3.31)
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from thesislib.atomic import save_torch, write_json

from .thesis_tables import COLUMNS as _COLS
from .networks import MSRCNN, _check_input, _conv, _init, _mark_output, bicubic

__all__ = ["GUIDED", "guide_intensity", "check_guide", "GuidedStageNet", "GuidedInverseNet",
           "GuidedPDNet", "guided_weights", "from_unguided", "guided_parameter_count",
           "THESIS_TABLE_3_9", "THESIS_TABLE_3_10", "GUIDED_TRAIN_DEFAULTS",
           "load_guided_config", "build_guided", "train_guided", "load_guided",
           "edge_band", "evaluate_guided", "run_guided_tables", "write_guided_card", "main"]


# ------------------------------------------------------------------------------------------
# the guidance image
# ------------------------------------------------------------------------------------------
def guide_intensity(image) -> np.ndarray:
    r"""A guidance intensity image in :math:`[0, 1]` from a grey or colour image.

    .. math:: g = \frac{0.2126\, R + 0.7152\, G + 0.0722\, B}{255} \quad\text{(8-bit colour)},
              \qquad g = I / 255 \quad\text{(8-bit grey)}

    The Rec. 709 weights of the renders' tone mapping, applied to the gamma-encoded colour
    values (the renders' intensities are gamma-encoded too).  A float image already in
    :math:`[0, 1]` is returned as float64 unchanged (its mean over channels if it has 3).

    Parameters
    ----------
    image : array_like, shape (H, W) or (H, W, 3)
        uint8, or float in [0, 1].

    Returns
    -------
    ndarray, float64, shape (H, W)

    Raises
    ------
    ValueError
        For another shape, non-finite values, or floats outside [0, 1].

    Thesis: §3.4.6 ("an additional high-resolution intensity image as guidance")
    """
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 4:
        a = a[..., :3]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
        raise ValueError(f"guide_intensity: image must have shape (H, W) or (H, W, 3), got "
                         f"{a.shape}")
    if a.dtype == np.uint8:
        x = a.astype(np.float64) / 255.0
    else:
        x = a.astype(np.float64)
        if not np.all(np.isfinite(x)):
            raise ValueError("guide_intensity: image must be finite")
        if x.size and (x.min() < 0.0 or x.max() > 1.0):
            raise ValueError(f"guide_intensity: a float image must lie in [0, 1] (an "
                             f"intensity), got [{x.min():.4g}, {x.max():.4g}]; give uint8 for "
                             f"8-bit images")
    if x.ndim == 3:
        x = x @ np.array([0.2126, 0.7152, 0.0722])
    return x


def check_guide(guide, shape: tuple[int, int], where: str) -> np.ndarray:
    r"""The guide as an intensity image of the output's size, or a clear error.

    .. math:: g \in [0, 1]^{f h \times f w}

    Parameters
    ----------
    guide : array_like
        See :func:`guide_intensity`.
    shape : (int, int)
        The high-resolution size :math:`(f h, f w)` the guide must have.
    where : str
        Caller's name for the message.

    Returns
    -------
    ndarray, float64, shape ``shape``

    Raises
    ------
    ValueError
        If the guide's size differs from ``shape`` or it is not an intensity image.

    Thesis: §3.4.6
    """
    if guide is None:
        raise ValueError(f"{where}: guide is required for a guided model")
    try:
        g = guide_intensity(guide)
    except ValueError as exc:
        raise ValueError(f"{where}: guide: {exc}") from None
    if g.shape != tuple(shape):
        raise ValueError(f"{where}: guide must have the high-resolution size {tuple(shape)} "
                         f"(factor x the depth map's size), got {g.shape}; the guide and the "
                         f"depth map are misaligned or of different views")
    return g


def _check_guide_tensor(x: torch.Tensor, g: torch.Tensor, factor: int, where: str) -> None:
    if not isinstance(g, torch.Tensor):
        raise TypeError(f"{where}: guide must be a torch.Tensor, got {type(g).__name__}")
    want = (x.shape[0], 1, factor * x.shape[2], factor * x.shape[3])
    if tuple(g.shape) != want:
        raise ValueError(f"{where}: guide must have shape {want} (B, 1, f h, f w) for input "
                         f"{tuple(x.shape)}, got {tuple(g.shape)}")


def _gchain(cin: int, width: int, n: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(n):
        layers += [_conv(cin if i == 0 else width, width), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


def _fuse(cin: int, cout: int) -> nn.Conv2d:
    """The guidance half of a convolution on a concatenation (bias-free, zero-initialised)."""
    return nn.Conv2d(cin, cout, 3, padding=1, bias=False)


# ------------------------------------------------------------------------------------------
# the guided networks (Fig. 3.19)
# ------------------------------------------------------------------------------------------
class _Guided(nn.Module):
    """Common part: the MSRCNN depth network, the guide check, the interface of the zoo."""

    takes_guide = True
    name = "guided"

    def __init__(self, n_guide: int, factor: int, n: int, up: str, width: int,
                 guide_width: int, local_mean: int, lo: int):
        super().__init__()
        where = type(self).__name__
        if isinstance(n_guide, bool) or not isinstance(n_guide, int) or n_guide < lo:
            raise ValueError(f"{where}: n_guide (the n of {where}(n)) must be an int >= {lo}, "
                             f"got {n_guide!r}")
        if isinstance(guide_width, bool) or not isinstance(guide_width, int) or guide_width < 1:
            raise ValueError(f"{where}: guide_width must be an int >= 1, got {guide_width!r}")
        self.net = MSRCNN(n, up, True, factor, width, local_mean=local_mean)
        self.n_guide, self.guide_width = n_guide, guide_width
        self.factor = self.net.factor
        self.stages_n = len(self.net.stages)

    def _fd(self, x: torch.Tensor, g: torch.Tensor):
        raise NotImplementedError

    def estimate(self, x: torch.Tensor, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        r"""Estimate :math:`f_d` ``(B, 1, f h, f w)`` and the last feature map ``[h; G]``.

        .. math:: f_d = W_h * h_L + W_G * G_L + \uparrow_f s

        Thesis: §3.4.6, Fig. 3.19
        """
        where = type(self).__name__
        _check_input(x, where)
        _check_guide_tensor(x, g, self.factor, where)
        return self._fd(x, g)

    def forward(self, x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        r"""Super-resolve ``x`` ``(B, 1, h, w)`` with the guide ``g`` ``(B, 1, f h, f w)``.

        .. math:: f = \text{Net}(s, g)

        Thesis: §3.4.6, Fig. 3.19
        """
        return self.estimate(x, g)[0]

    def _finish_out(self, z, m, y):
        fd = self.net._out(z, y)
        return fd if m is None else fd + bicubic(m, self.factor)

    @property
    def features_width(self) -> int:
        """Channels of the feature map returned by :meth:`estimate`."""
        return self.net.width + self._gc

    def extra_repr(self) -> str:
        return f"n_guide={self.n_guide}, guide_width={self.guide_width}, factor={self.factor}"


class GuidedStageNet(_Guided):
    r"""Guided Stage Net(n): guidance features joined with the last feature stage (Fig. 3.19a).

    .. math:: G = C^{(n)} \circ \dots \circ C^{(1)}(g - \tfrac12) \;(G = g - \tfrac12
              \text{ for } n = 0), \qquad
              f = W_{out} * [h_L; G] + \uparrow_f s

    with :math:`h_L` the last feature map of MSRCNN(5, d, r) (at the output resolution).
    Parameters: :math:`P + 9` (n = 0), :math:`P + 10c + (n-1)(9c^2 + c) + 9c` (n ≥ 1).

    Parameters
    ----------
    n_guide : int
        n ≥ 0, the guidance network's convolutions.
    factor : int
        Up-sampling factor.
    n, up, width, local_mean
        The depth part, as :class:`~thesislib.depth.networks.MSRCNN` (the shipped Net: 5, "d",
        32, 7).
    guide_width : int
        c, feature maps of the guidance convolutions.

    Raises
    ------
    ValueError
        For a negative ``n_guide`` and as MSRCNN.

    Thesis: §3.4.6, Fig. 3.19a, Table 3.9 (Guided Stage Net(0), (3))
    """

    name = "GuidedStageNet"

    def __init__(self, n_guide: int = 0, factor: int = 4, *, n: int = 5, up: str = "d",
                 width: int = 32, guide_width: int = 16, local_mean: int = 7):
        super().__init__(n_guide, factor, n, up, width, guide_width, local_mean, 0)
        self._gc = 1 if n_guide == 0 else guide_width
        self.guide = _gchain(1, guide_width, n_guide)
        _init(self.guide)
        self.guide_head = _fuse(self._gc, 1)
        nn.init.zeros_(self.guide_head.weight)

    def _fd(self, x, g):
        net = self.net
        z, m = net._split(x)
        h = net._trunk(z)
        G = self.guide(g - 0.5)
        y = net.head(h) + self.guide_head(G)
        return self._finish_out(z, m, y), torch.cat([h, G], 1)


class GuidedInverseNet(_Guided):
    r"""Guided Inverse Net(n): a pooling guidance network joined at every resolution (Fig. 3.19b).

    .. math:: G_L = C_L^{(n)}\cdots C_L^{(1)}(g - \tfrac12), \quad
              G_{k-1} = C_{k-1}^{(n)}\cdots C_{k-1}^{(1)}\big(\mathrm{maxpool}_2(G_k)\big),

    .. math:: h_k = U_k\big(\dots \max(0, W_k * [h_{k-1}; G_{k-1}])\big),\; h_0 = s, \qquad
              f = W_{out} * [h_L; G_L] + \uparrow_f s

    :math:`G_k` has the resolution of :math:`h_k` (:math:`2^k h`); :math:`L = \log_2 f`.
    Parameters: :math:`P + 10c + ((L+1)n - 1)(9c^2 + c) + 9cwL + 9c`.

    Parameters
    ----------
    n_guide : int
        n ≥ 1, convolutions per guidance stage (1, 3, 5 in Table 3.9).
    factor, n, up, width, local_mean, guide_width
        As :class:`GuidedStageNet`.

    Raises
    ------
    ValueError
        For ``n_guide < 1`` and as MSRCNN.

    Thesis: §3.4.6, Fig. 3.19b, Table 3.9 (Guided Inverse Net(1), (3), (5))
    """

    name = "GuidedInverseNet"

    def __init__(self, n_guide: int = 3, factor: int = 4, *, n: int = 5, up: str = "d",
                 width: int = 32, guide_width: int = 16, local_mean: int = 7):
        super().__init__(n_guide, factor, n, up, width, guide_width, local_mean, 1)
        self._gc = guide_width
        L = self.stages_n
        # guide[j] works at resolution 2^(L - j) h: guide[0] on g, then pooled stages
        self.guide = nn.ModuleList([_gchain(1 if j == 0 else guide_width, guide_width, n_guide)
                                    for j in range(L + 1)])
        _init(self.guide)
        self.fuse = nn.ModuleList([_fuse(guide_width, width) for _ in range(L)])
        self.guide_head = _fuse(guide_width, 1)
        for m in list(self.fuse) + [self.guide_head]:
            nn.init.zeros_(m.weight)

    def pyramid(self, g: torch.Tensor) -> list[torch.Tensor]:
        r"""Guidance features :math:`[G_0, \dots, G_L]`, :math:`G_k` at resolution :math:`2^k h`.

        .. math:: G_{k-1} = C_{k-1}(\mathrm{maxpool}_2(G_k)), \quad G_L = C_L(g - \tfrac12)

        Thesis: §3.4.6, Fig. 3.19b
        """
        G = [self.guide[0](g - 0.5)]
        for conv in self.guide[1:]:
            G.append(conv(F.max_pool2d(G[-1], 2)))
        return G[::-1]

    def _fd(self, x, g):
        net = self.net
        z, m = net._split(x)
        G = self.pyramid(g)
        h = z
        for k, stage in enumerate(net.stages):
            h = stage[1:](stage[0](h) + self.fuse[k](G[k]))
        y = net.head(h) + self.guide_head(G[-1])
        return self._finish_out(z, m, y), torch.cat([h, G[-1]], 1)


#: Guided model constructors by name (for configs and checkpoints).
GUIDED = {"GuidedStageNet": GuidedStageNet, "GuidedInverseNet": GuidedInverseNet,
          "GuidedPDNet": None}


def guided_parameter_count(name: str, n_guide: int, factor: int = 4, *, n: int = 5,
                           up: str = "d", width: int = 32, guide_width: int = 16) -> int:
    r"""The documented parameter count of a guided network (module docstring).

    .. math:: |\text{GIN}(n)| = P + 10c + ((L+1)n - 1)(9c^2 + c) + 9cwL + 9c

    Parameters
    ----------
    name : {"GuidedStageNet", "GuidedInverseNet"}
    n_guide, factor, n, up, width, guide_width
        As the constructors.

    Returns
    -------
    int

    Thesis: §3.4.6, Fig. 3.19
    """
    w, c, L = width, guide_width, int(math.log2(factor))
    u = 16 * w * w + w if up == "d" else 36 * w * w + 4 * w
    P = 10 * w + (n * L - 1) * (9 * w * w + w) + L * u + 9 * w + 1
    a, b = 10 * c, 9 * c * c + c
    if name == "GuidedStageNet":
        return P + 9 if n_guide == 0 else P + a + (n_guide - 1) * b + 9 * c
    if name == "GuidedInverseNet":
        return P + a + ((L + 1) * n_guide - 1) * b + 9 * c * w * L + 9 * c
    raise ValueError(f"guided_parameter_count: name must be GuidedStageNet or GuidedInverseNet, "
                     f"got {name!r}")


def from_unguided(model: _Guided, net: nn.Module) -> _Guided:
    r"""Copy an unguided MSRCNN's weights into a guided network's depth part.

    .. math:: \theta_\text{depth} \leftarrow \theta_\text{Net}, \qquad W_G = 0
              \;\Rightarrow\; \text{Net}^*(s, g) = \text{Net}(s)

    Parameters
    ----------
    model : GuidedStageNet or GuidedInverseNet
    net : MSRCNN
        Of the same spec (n, up, width, local_mean, factor), e.g. ``pretrained("net-x4")``.

    Returns
    -------
    the ``model``, with ``scaling`` taken from ``net`` if it has one.

    Raises
    ------
    TypeError, ValueError
        If ``net`` is not an MSRCNN of the same shape.

    Thesis: §3.4.6 (the guided networks; fine-tuning from the unguided Net is our CPU budget)
    """
    if not isinstance(net, MSRCNN):
        raise TypeError(f"from_unguided: net must be an MSRCNN, got {type(net).__name__}")
    try:
        model.net.load_state_dict(net.state_dict())
    except RuntimeError as exc:
        raise ValueError(f"from_unguided: net does not match the guided network's depth part "
                         f"({exc})") from None
    if model.net.local_mean != net.local_mean:
        raise ValueError(f"from_unguided: local_mean {net.local_mean} != {model.net.local_mean}")
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.Conv2d) and m.bias is None:
                m.weight.zero_()
    if hasattr(net, "scaling"):
        model.scaling = model.net.scaling = net.scaling
    return model


# ------------------------------------------------------------------------------------------
# guided PD-Net
# ------------------------------------------------------------------------------------------
def guided_weights(fr: torch.Tensor | None, g: torch.Tensor | None, n: int, *,
                   sigma_c: float = 1.0, sigma_g: float | None = None) -> torch.Tensor:
    r"""Regularisation weights of Eq. (3.31) from network features and/or the guidance image.

    .. math:: w_k[\mathbf i] = \exp\Big(-\frac{|f_{r,k}[\mathbf i]|}{\sigma_c}\Big)\,
              \exp\Big(-\frac{|g[\mathbf i + n_k] - g[\mathbf i]|}{\sigma_g}\Big)
              \in (0, 1]

    The guide factor is Eq. (3.31)'s second exponential with the intensity difference along
    edge :math:`n_k` of :math:`\nabla_{\mathcal N}` (Eq. 3.32) in place of the proximity
    :math:`\|x_i - x_j\|`: edges that cross an intensity edge are regularised less.  Not
    normalised (as :class:`~thesislib.depth.pdnet.PDNet`).

    Parameters
    ----------
    fr : Tensor (B, |N|, H, W) or None
        Edge features of the network (None: factor 1).
    g : Tensor (B, 1, H, W) or (B, H, W), or None
        Guidance intensity (None: factor 1).
    n : int
        Neighbourhood extent (7: 24 edges).
    sigma_c, sigma_g : float
        :math:`\sigma_c > 0`; :math:`\sigma_g > 0` or None (no guide factor).

    Returns
    -------
    Tensor (B, |N|, H, W)

    Raises
    ------
    ValueError
        If both inputs are None, a sigma is not positive, or the shapes disagree.

    Thesis: §3.3.2, Eq. (3.31)–(3.32); §3.4.6
    """
    from thesislib.variational.nonlocal_grad import half_plane_offsets, nonlocal_grad
    if fr is None and (g is None or sigma_g is None):
        raise ValueError("guided_weights: give network features fr, or a guide g with sigma_g")
    if not sigma_c > 0 or (sigma_g is not None and not sigma_g > 0):
        raise ValueError(f"guided_weights: sigma_c and sigma_g must be > 0, got {sigma_c!r}, "
                         f"{sigma_g!r}")
    m = len(half_plane_offsets(n))
    logit = 0.0
    if fr is not None:
        if fr.dim() != 4 or fr.shape[1] != m:
            raise ValueError(f"guided_weights: fr must have shape (B, {m}, H, W) for n = {n}, "
                             f"got {tuple(fr.shape)}")
        logit = -fr.abs() / sigma_c
    if g is not None and sigma_g is not None:
        g3 = g[:, 0] if g.dim() == 4 else g
        if fr is not None and tuple(g3.shape) != (fr.shape[0],) + tuple(fr.shape[2:]):
            raise ValueError(f"guided_weights: guide of shape {tuple(g.shape)} does not match "
                             f"fr {tuple(fr.shape)}")
        logit = logit - nonlocal_grad(g3, n).abs() / sigma_g
    return torch.exp(logit)


class GuidedPDNet(nn.Module):
    r"""PD-Net\ :sup:`*`: a guided network + NLHuber\ :sub:`7`-L2 with K unrolled iterations.

    .. math:: u = \mathcal P^{(K)}\big(f_d(s, g);\, W, \lambda, \sigma, \tau, \theta\big), \qquad
              W = \exp(-|f_r|/\sigma_c)\,\exp(-|\nabla_{\mathcal N} g|/\sigma_g)

    (:func:`guided_weights`); the weight head :math:`f_r` (a convolution on the last features
    :math:`[h_L; G_L]`) starts at zero, so the untrained model is the guided Net followed by
    NLHuber\ :sub:`7`-L2 with guide weights (Net+PD\ :sup:`*`).

    Parameters
    ----------
    net : GuidedStageNet or GuidedInverseNet
    n_iter : int
        K.
    lam, eps, sigma, tau, theta : float
        Initial variational parameters (:class:`~thesislib.variational.unrolled.UnrolledPrimalDual`).
    n : int
        Neighbourhood (7).
    sigma_c : float
    sigma_g : float or None
        The guide factor's :math:`\sigma_g` in intensity units (None: weights from the
        network only, as the unguided PD-Net).
    head_bias : float
        Initial bias :math:`b_0 \ge 0` of the weight head (its kernel starts at zero, so
        :math:`f_r = b_0` and :math:`W = e^{-b_0/\sigma_c}\,W_g`).  With :math:`b_0 = 0` the
        untrained model is Net+PD\ :sup:`*` exactly, but the head never trains: autograd takes
        :math:`\partial|f_r|/\partial f_r = 0` at :math:`f_r = 0`, so its gradient is 0 for
        ever.  A small :math:`b_0` (1e-3) lets it learn.

    Raises
    ------
    TypeError
        If ``net`` is not a guided network.
    ValueError
        As UnrolledPrimalDual; non-positive ``sigma_c``/``sigma_g``.

    Thesis: §3.4.6.2 (PD-Net*, Net+PD*), Table 3.10; §3.3.2, Eq. (3.31)
    """

    takes_guide = True
    name = "GuidedPDNet"

    def __init__(self, net: _Guided, *, n_iter: int = 10, lam: float = 300.0, eps: float = 0.01,
                 sigma: float | None = None, tau: float | None = None, theta: float = 1.0,
                 n: int = 7, sigma_c: float = 1.0, sigma_g: float | None = 0.1,
                 head_bias: float = 0.0) -> None:
        super().__init__()
        from thesislib.variational.nonlocal_grad import half_plane_offsets
        from thesislib.variational.unrolled import UnrolledPrimalDual
        if not isinstance(net, _Guided):
            raise TypeError(f"GuidedPDNet: net must be a GuidedStageNet/GuidedInverseNet, got "
                            f"{type(net).__name__}")
        if not sigma_c > 0 or (sigma_g is not None and not sigma_g > 0):
            raise ValueError(f"GuidedPDNet: sigma_c and sigma_g must be > 0 (sigma_g may be "
                             f"None), got {sigma_c!r}, {sigma_g!r}")
        if not (isinstance(head_bias, (int, float)) and head_bias >= 0):
            raise ValueError(f"GuidedPDNet: head_bias must be a number >= 0, got {head_bias!r}")
        self.net, self.n = net, n
        self.variational = UnrolledPrimalDual("nlhuber", n_iter, lam=lam, eps=eps, sigma=sigma,
                                              tau=tau, theta=theta, n=n)
        self.weight_head = nn.Conv2d(net.features_width, len(half_plane_offsets(n)), 3, padding=1)
        nn.init.zeros_(self.weight_head.weight)
        nn.init.constant_(self.weight_head.bias, float(head_bias))
        self.sigma_c = float(sigma_c)
        self.sigma_g = None if sigma_g is None else float(sigma_g)
        self.factor = net.factor
        if hasattr(net, "scaling"):
            self.scaling = net.scaling

    def estimate(self, x: torch.Tensor, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        r"""The network's estimate :math:`f_d` and the weights :math:`W` (Eq. 3.31).

        .. math:: W = \exp(-|f_r|/\sigma_c)\exp(-|\nabla_{\mathcal N} g|/\sigma_g)

        Thesis: §3.3.2, Eq. (3.31)
        """
        fd, h = self.net.estimate(x, g)
        w = guided_weights(self.weight_head(h), g.to(fd.dtype), self.n, sigma_c=self.sigma_c,
                           sigma_g=self.sigma_g)
        return fd, w

    def forward(self, x: torch.Tensor, g: torch.Tensor, *, n_iter: int | None = None
                ) -> torch.Tensor:
        r"""Super-resolve ``x`` with the guide ``g``: :math:`u = \mathcal P^{(K)}(f_d; W)`.

        Thesis: §3.4.6.2 (PD-Net*)
        """
        fd, w = self.estimate(x, g)
        return self.variational(fd, w.to(fd.dtype), n_iter=n_iter)


# ------------------------------------------------------------------------------------------
# the thesis's numbers
# ------------------------------------------------------------------------------------------

#: Table 3.9 (×4): ``{row: {"val"|"test": {column: value}}}`` (OCR: "22,565" -> 22.565).
THESIS_TABLE_3_9 = {
    row: {"val": dict(zip(_COLS, v[0::2])), "test": dict(zip(_COLS, v[1::2]))}
    for row, v in {
        "Unguided Net": (3.280, 2.093, 0.910, 0.867, 21.712, 24.394, 1.433, 1.108, 0.609, 0.437),
        "Guided Stage Net(0)": (2.613, 2.128, 0.843, 0.879, 22.565, 25.315, 1.096, 1.071, 0.414,
                                0.435),
        "Guided Stage Net(3)": (2.537, 2.227, 0.884, 0.935, 24.683, 27.475, 1.148, 1.285, 0.382,
                                0.457),
        "Guided Inverse Net(1)": (2.519, 2.136, 0.822, 0.856, 22.594, 24.472, 0.942, 0.921,
                                  0.349, 0.418),
        "Guided Inverse Net(3)": (2.423, 2.158, 0.792, 0.845, 21.720, 23.427, 0.846, 0.947,
                                  0.324, 0.424),
        "Guided Inverse Net(5)": (2.287, 2.115, 0.789, 0.889, 22.030, 26.748, 0.811, 0.944,
                                  0.300, 0.431),
    }.items()}

#: Table 3.10, the ×4 columns of the thesis's rows (noisy Middlebury).
THESIS_TABLE_3_10 = {row: dict(zip(_COLS, v)) for row, v in {
    "Net": (2.124, 0.884, 25.325, 1.141, 0.447),
    "Net+PD": (2.037, 0.838, 22.413, 1.175, 0.435),
    "PD-Net": (2.046, 0.762, 18.305, 0.981, 0.437),
    "Net*": (2.158, 0.845, 23.427, 0.947, 0.424),
    "Net+PD*": (2.068, 0.786, 19.637, 0.954, 0.408),
    "PD-Net*": (2.062, 0.757, 18.563, 0.835, 0.427),
}.items()}


# ------------------------------------------------------------------------------------------
# training and evaluation
# ------------------------------------------------------------------------------------------
#: Keys of a guided training config (data, degradations, loss, validation maps: ``base``).
GUIDED_TRAIN_DEFAULTS: dict = {
    "base": "thesislib/depth/configs/net-x4.yaml",
    "init": "net-x4",      # unguided Net (PRETRAINED name) or a guided checkpoint path
    "model": {"name": "GuidedInverseNet", "n_guide": 3, "guide_width": 16},
    "pd": None,            # {"n_iter", "variational": {lam, eps, ratio, theta}, "sigma_c", "sigma_g",
                           #  "head_bias" (the weight head's initial bias, default 0)}
    "lr_net": 1e-4,        # the depth part (pre-trained); 0 freezes it
    "lr_new": 1e-3,        # guidance network, fusion convolutions, weight head
    "lr_head": None,       # the PD weight head's own rate (None: lr_new)
    "lr_var": 1e-2,        # log(lambda, sigma, tau, theta); 0 freezes them (Net only)
    "batch_size": 8,
    "epochs": 4,
    "patches_per_map": 2,
    "patch_size": 96,
    "val_size": 256,
    "seed": 0,
    "threads": 1,
    "out_dir": None,
}


def load_guided_config(path_or_dict) -> dict:
    r"""Read a guided training config, fill in :data:`GUIDED_TRAIN_DEFAULTS` and its ``base``.

    .. math:: \text{cfg} = \text{defaults} \oplus \text{file}

    Parameters
    ----------
    path_or_dict : path-like or dict

    Returns
    -------
    dict
        With ``train_cfg`` (the Net's full training config with our patch/val sizes).

    Raises
    ------
    ValueError
        For unknown keys, a missing ``out_dir``, an unknown model name or a non-positive
        learning rate.

    Thesis: §3.4.6 (trained on the renders' intensity images)
    """
    import copy
    from pathlib import Path

    import yaml

    from .pdnet import load_train_config
    user = copy.deepcopy(path_or_dict) if isinstance(path_or_dict, dict) else \
        yaml.safe_load(Path(path_or_dict).read_text())
    if not isinstance(user, dict):
        raise ValueError("load_guided_config: the config must be a mapping")
    unknown = set(user) - set(GUIDED_TRAIN_DEFAULTS)
    if unknown:
        raise ValueError(f"load_guided_config: unknown key(s) {sorted(unknown)}; known: "
                         f"{sorted(GUIDED_TRAIN_DEFAULTS)}")
    cfg = copy.deepcopy(GUIDED_TRAIN_DEFAULTS)
    cfg.update(user)
    if not cfg["out_dir"]:
        raise ValueError("load_guided_config: 'out_dir' is required")
    if cfg["model"].get("name") not in ("GuidedStageNet", "GuidedInverseNet"):
        raise ValueError(f"load_guided_config: model.name must be GuidedStageNet or "
                         f"GuidedInverseNet, got {cfg['model'].get('name')!r}")
    for key in ("lr_net", "lr_new", "lr_var", "lr_head"):  # lr_net 0: the depth part stays
        if key == "lr_head" and cfg[key] is None:
            continue
        ok = isinstance(cfg[key], (int, float)) and not isinstance(cfg[key], bool) and (
            cfg[key] >= 0 if key in ("lr_net", "lr_var") else cfg[key] > 0)
        if not ok:
            raise ValueError(f"load_guided_config: {key} must be > 0 (lr_net, lr_var >= 0: 0 "
                             f"freezes the depth part / the variational parameters), got "
                             f"{cfg[key]!r}")
    # the Net's data and degradations through the PD-Net config reader (one place)
    base = load_train_config({k: cfg[k] for k in ("base", "batch_size", "patches_per_map",
                                                   "patch_size", "val_size", "seed", "threads",
                                                   "out_dir")})
    cfg["train_cfg"] = base["train_cfg"]
    return cfg


def _spec(cfg: dict, net_spec: dict) -> dict:
    m = dict(cfg["model"])
    spec = {"name": m.pop("name"), "n_guide": int(m.pop("n_guide")),
            "guide_width": int(m.pop("guide_width", 16)), "net": dict(net_spec)}
    if cfg["pd"]:
        spec = {"name": "GuidedPDNet", "guided": spec, "n_iter": int(cfg["pd"]["n_iter"]),
                "n": 7, "sigma_c": float(cfg["pd"].get("sigma_c", 1.0)),
                "sigma_g": cfg["pd"].get("sigma_g")}
    return spec


def _build_from_spec(spec: dict) -> nn.Module:
    if spec["name"] == "GuidedPDNet":
        net = _build_from_spec(spec["guided"])
        return GuidedPDNet(net, n_iter=spec["n_iter"], n=spec["n"], sigma_c=spec["sigma_c"],
                           sigma_g=spec["sigma_g"], lam=1.0, sigma=0.1, tau=0.1)
    ns = dict(spec["net"])
    ns.pop("name", None)
    if not ns.get("residual", True):
        raise ValueError(f"guided: the depth part must be a residual MSRCNN, got {ns!r}")
    kw = {k: ns[k] for k in ("n", "up", "width") if k in ns}
    kw["local_mean"] = int(ns.get("local_mean", 0))  # MSRCNN's default
    return GUIDED[spec["name"]](spec["n_guide"], ns["factor"], guide_width=spec["guide_width"],
                                **kw)


def build_guided(cfg: dict) -> nn.Module:
    r"""The model of a guided config, initialised from ``init``.

    .. math:: \text{Net}^* = \text{Net} \oplus (\text{guide}, W_G = 0), \qquad
              \text{PD-Net}^* = \mathcal P^{(K)} \circ \text{Net}^*

    ``init`` an unguided Net: its weights fill the depth part (:func:`from_unguided`); a
    guided checkpoint: the whole guided network (for PD-Net\ :sup:`*`).

    Parameters
    ----------
    cfg : dict
        From :func:`load_guided_config`.

    Returns
    -------
    nn.Module
        With ``scaling`` and ``spec``.

    Thesis: §3.4.6
    """
    from pathlib import Path

    from .inference import PRETRAINED, load_model, pretrained
    from .pdnet import postprocess_layer
    init = cfg["init"]
    src = pretrained(init) if init in PRETRAINED else load_model(Path(init))
    if isinstance(src, _Guided):
        guided = src
        net_spec = dict(src.spec["net"])
    else:
        net_spec = dict(src.spec)
        spec = _spec({**cfg, "pd": None}, net_spec)
        guided = from_unguided(_build_from_spec(spec), src)
    guided.scaling = src.scaling
    guided.net.scaling = src.scaling
    spec = _spec(cfg, net_spec)
    if cfg["pd"]:
        pd = cfg["pd"]
        v = dict(pd["variational"])
        layer = postprocess_layer("nlhuber", 7, v, int(pd["n_iter"]))
        with torch.no_grad():
            p = layer.params()
        model = GuidedPDNet(guided, n_iter=int(pd["n_iter"]), lam=float(p.lam), eps=layer.eps,
                            sigma=float(p.sigma), tau=float(p.tau),
                            theta=float(v.get("theta", 1.0)), sigma_c=spec["sigma_c"],
                            sigma_g=spec["sigma_g"], head_bias=float(pd.get("head_bias", 0.0)))
    else:
        model = guided
    model.scaling = src.scaling
    model.spec = spec
    return model


def load_guided(path) -> nn.Module:
    r"""Load a guided checkpoint or shipped guided weights (eval mode).

    .. math:: \text{file} \mapsto \text{Net}^* \text{ or PD-Net}^*

    Parameters
    ----------
    path : path-like

    Returns
    -------
    nn.Module
        With ``scaling`` and ``spec``.

    Raises
    ------
    ValueError
        If the file is not a guided checkpoint.

    Thesis: §3.4.6
    """
    from .patches import DepthScaling
    state = torch.load(path, map_location="cpu", weights_only=False)
    spec = state.get("spec", {}) if isinstance(state, dict) else {}
    if spec.get("name") not in GUIDED:
        raise ValueError(f"load_guided: {path} is not a guided checkpoint (spec {spec!r})")
    model = _build_from_spec(spec)
    model.load_state_dict(state["model"])
    model.scaling = DepthScaling.from_dict(state["scaling"])
    model.net.scaling = model.scaling
    model.spec = dict(spec)
    return model.eval()


def load_guides(paths) -> list[np.ndarray]:
    """The renders' ``intensity`` images (float32 in [0, 1]) of the given sample files.

    Thesis: §3.3.3 (the intensity image is the guidance image)
    """
    import os
    out = []
    for p in paths:
        with np.load(os.fspath(p), allow_pickle=False) as z:
            if "intensity" not in z:
                raise ValueError(f"load_guides: {p} has no 'intensity' array")
            out.append(np.asarray(z["intensity"], np.float32))
    return out


def _guided_valset(tc: dict):
    """The Net's validation inputs with the aligned centre crops of the guides."""
    from .patches import load_maps
    from .train import _center_crop, _validation_set, resolve_files
    files = resolve_files(tc["val"])
    maps = load_maps(files)
    val = _validation_set(tc, maps)
    guides = [_center_crop(g, v, int(tc["val_size"]), tc["factor"])[0]
              for g, (_, v) in zip(load_guides(files), maps)]
    return [(s, t, m, g) for (s, t, m), g in zip(val, guides)]


def _validate(model, valset, factor: int) -> dict:
    from .inference import super_resolve
    from .metrics import evaluate, mean_metrics
    return mean_metrics([evaluate(super_resolve(model, s, factor, guide=g), t, m)
                         for s, t, m, g in valset])


def train_guided(config, *, resume: bool = True, progress: bool = True,
                 stop_after_epoch: int | None = None) -> dict:
    r"""Fine-tune a guided network (or guided PD-Net) on the renders; resumable.

    .. math:: \Theta^{e+1} = \mathrm{Adam}\Big(\Theta^e;\, \nabla \tfrac1B\textstyle\sum_b
              L_\epsilon\big(\text{Net}^*(s_b, g_b), t_b\big)\Big)

    Patches (with the aligned intensity patches :math:`g_b`), degradations, loss and
    validation maps are the Net's (``base``); three learning rates (pre-trained depth part: 0 freezes it,
    new guidance parts, variational parameters).  Epoch 0 (the untrained model) is validated
    first; the lowest validation MAE selects ``best.pt``.  Files: ``last.pt``, ``best.pt``,
    ``history.json`` (atomic).

    Parameters
    ----------
    config : path-like or dict
        See :func:`load_guided_config`.
    resume : bool
    progress : bool
    stop_after_epoch : int, optional

    Returns
    -------
    dict
        ``history``, ``best_epoch``, ``best``, ``out_dir``.

    Thesis: §3.4.6, Table 3.9; §3.4.6.2 (PD-Net*)
    """
    import json
    import os
    import time
    from pathlib import Path

    from .patches import load_maps, make_patches
    from .train import loss_fn, resolve_files
    cfg = load_guided_config(config)
    tc = cfg["train_cfg"]
    torch.set_num_threads(int(cfg["threads"]))
    out = Path(os.path.expandvars(str(cfg["out_dir"])))
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(int(cfg["seed"]))
    model = build_guided(cfg)
    scaling, factor = model.scaling, model.factor
    guided = model.net if isinstance(model, GuidedPDNet) else model
    depth = list(guided.net.parameters())
    ids = {id(p) for p in depth}
    var = list(model.variational.parameters()) if isinstance(model, GuidedPDNet) else []
    ids |= {id(p) for p in var}
    head = (list(model.weight_head.parameters())
            if isinstance(model, GuidedPDNet) and cfg["lr_head"] is not None else [])
    ids |= {id(p) for p in head}
    new = [p for p in model.parameters() if id(p) not in ids]
    groups = [{"params": new, "lr": float(cfg["lr_new"])}]
    if head:  # the new weight head of PD-Net* (as the unguided PD-Net's lr_head)
        groups.append({"params": head, "lr": float(cfg["lr_head"])})
    if float(cfg["lr_net"]) > 0:
        groups.append({"params": depth, "lr": float(cfg["lr_net"])})
    else:  # frozen: the guided model is the Net plus what the guide adds (attribution)
        for p in depth:
            p.requires_grad_(False)
    if var and float(cfg["lr_var"]) > 0:
        groups.append({"params": var, "lr": float(cfg["lr_var"])})
    else:  # lr_var 0 (Table 3.5 "Net only"): the layer keeps its (convergent) start setting
        for p in var:
            p.requires_grad_(False)
    opt = torch.optim.Adam(groups, betas=(0.9, 0.999))
    files = resolve_files(tc["train"])
    maps, guides = load_maps(files), load_guides(files)
    valset = _guided_valset(tc)
    fingerprint = json.dumps({k: v for k, v in cfg.items() if k not in ("out_dir", "threads",
                                                                          "epochs")},
                             sort_keys=True, default=str)
    info = {"spec": model.spec, "scaling": scaling.to_dict(),
            "config": {k: v for k, v in cfg.items() if k != "train_cfg"}}
    ck = out / "last.pt"
    history: list = []
    best = {"epoch": None, "metrics": None}
    start = 0

    def save_best(epoch, metrics):
        save_torch({"model": model.state_dict(), "epoch": epoch, "val": metrics, **info},
                   out / "best.pt")

    if resume and ck.is_file():
        state = torch.load(ck, map_location="cpu", weights_only=False)
        if state.get("fingerprint") != fingerprint:
            raise ValueError(f"train_guided: {ck} was written by another config; use another "
                             f"out_dir or resume=False")
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        history, best, start = state["history"], state["best"], int(state["epoch"])
    if start == 0 and not history:
        t0 = time.time()
        m0 = _validate(model, valset, factor)
        history.append({"epoch": 0, "train_loss": None, "steps": 0,
                        **{f"val_{k}": v for k, v in m0.items()},
                        "seconds": round(time.time() - t0, 2)})
        best = {"epoch": 0, "metrics": m0}
        save_best(0, m0)
        write_json(out / "history.json", {"history": history, "best": best})
        # epochs: 0 evaluates the untrained model only
        if progress:
            print(json.dumps(history[-1]), flush=True)
    b = int(cfg["batch_size"])
    n_patches = len(maps) * int(cfg["patches_per_map"])
    loss_name, eps = tc["loss"]["name"], float(tc["loss"].get("eps", 0.004))
    for epoch in range(start, int(cfg["epochs"])):
        t0 = time.time()
        g = torch.Generator().manual_seed(int(cfg["seed"]) * 1_000_003 + epoch)
        idx = torch.randperm(n_patches, generator=g).tolist()
        steps = len(idx) // b
        idx = idx[:steps * b]
        lr_np, hr_np, va_np, gd_np = make_patches(
            maps, idx, epoch=epoch, seed=int(cfg["seed"]), factor=factor,
            per_map=int(cfg["patches_per_map"]), size=int(cfg["patch_size"]),
            degradations=tc["degradations"], quantize=bool(tc["quantize"]), guides=guides)
        x_all = torch.from_numpy(scaling.to_net(lr_np))
        t_all = torch.from_numpy(scaling.to_net(hr_np))
        v_all, g_all = torch.from_numpy(va_np), torch.from_numpy(gd_np)
        model.train()
        losses = []
        for s in range(steps):
            sl = slice(s * b, (s + 1) * b)
            opt.zero_grad(set_to_none=True)
            loss = loss_fn(loss_name, model(x_all[sl], g_all[sl]), t_all[sl], v_all[sl], eps)
            loss.backward()
            opt.step()
            losses.append(loss.item())
        metrics = _validate(model, valset, factor)
        row = {"epoch": epoch + 1, "train_loss": float(np.mean(losses)), "steps": steps,
               **{f"val_{k}": v for k, v in metrics.items()},
               "seconds": round(time.time() - t0, 2)}
        if var:
            with torch.no_grad():
                p = model.variational.params()
            row.update({"lam": float(p.lam), "sigma": float(p.sigma), "tau": float(p.tau),
                        "theta": float(p.theta),
                        "step_condition": model.variational.step_condition()})
        history.append(row)
        if metrics["MAE"] < best["metrics"]["MAE"]:
            best = {"epoch": epoch + 1, "metrics": metrics}
            save_best(epoch + 1, metrics)
        save_torch({"model": model.state_dict(), "optimizer": opt.state_dict(),
                    "epoch": epoch + 1, "history": history, "best": best,
                    "fingerprint": fingerprint}, ck)
        write_json(out / "history.json", {"history": history, "best": best})
        if progress:
            print(json.dumps(row), flush=True)
        if stop_after_epoch is not None and epoch + 1 >= stop_after_epoch:
            break
    return {"history": history, "best_epoch": best["epoch"], "best": best["metrics"],
            "out_dir": str(out)}


def edge_band(target, valid=None, *, jump: float = 2.0, radius: int = 3) -> np.ndarray:
    r"""Pixels near a depth discontinuity of the ground truth (where the guide should help).

    .. math:: E = \big\{\mathbf i \in V : \exists\, \mathbf j,\; \|\mathbf j - \mathbf i\|_\infty
              \le r,\; \max_{\mathbf k \in \{\mathbf j + e_1, \mathbf j + e_2\}}
              |t_{\mathbf k} - t_{\mathbf j}| > \delta \big\}

    A jump larger than :math:`\delta` px between two 4-neighbours (both valid) marks both;
    the marks are dilated by a :math:`(2r+1)^2` square and restricted to the valid pixels.

    Parameters
    ----------
    target : array_like, shape (H, W)
        Ground truth :math:`t` (disparity px).
    valid : bool array, shape (H, W), optional
    jump : float
        :math:`\delta > 0`.
    radius : int
        :math:`r \ge 0`.

    Returns
    -------
    ndarray of bool, shape (H, W)

    Raises
    ------
    ValueError
        For a non-2-D target, a valid mask of another shape, ``jump <= 0`` or ``radius < 0``.

    Thesis: §3.4.6.2 ("most of the reduction of error seems to stem from reducing large
    errors ... especially for thin objects"): the band where the guide can help
    """
    from scipy.ndimage import binary_dilation
    t = np.asarray(target, dtype=np.float64)
    if t.ndim != 2:
        raise ValueError(f"edge_band: target must be 2-D, got shape {t.shape}")
    v = np.ones(t.shape, bool) if valid is None else np.asarray(valid, bool)
    if v.shape != t.shape:
        raise ValueError(f"edge_band: valid must have the target's shape {t.shape}, got {v.shape}")
    if not jump > 0 or isinstance(radius, bool) or not isinstance(radius, int) or radius < 0:
        raise ValueError(f"edge_band: jump must be > 0 and radius an int >= 0, got {jump!r}, "
                         f"{radius!r}")
    m = np.zeros(t.shape, bool)
    for ax in (0, 1):
        d = np.abs(np.diff(t, axis=ax)) > jump
        d &= (v[1:] & v[:-1]) if ax == 0 else (v[:, 1:] & v[:, :-1])
        if ax == 0:
            m[1:] |= d
            m[:-1] |= d
        else:
            m[:, 1:] |= d
            m[:, :-1] |= d
    if radius:
        m = binary_dilation(m, np.ones((2 * radius + 1,) * 2, bool))
    return m & v


def evaluate_guided(model, factor: int = 4, *, root=None,
                    scenes=("art", "books", "moebius")) -> dict:
    r"""Noisy Middlebury (Art, Books, Moebius) with the colour views as guides.

    .. math:: \hat t = \text{Net}^*\big(s_f, g\big), \qquad g = \text{luma}(\text{view}) / 255

    Parameters
    ----------
    model : nn.Module
        A guided model (or an unguided one: the guide is then not given).
    factor : int
    root : path-like, optional
    scenes : sequence of str
        Scenes of the benchmark (default all three, as Table 3.10).

    Returns
    -------
    dict
        ``{"scenes": {name: metrics}, "mean": metrics}``; metrics are the five columns and the
        same five, prefixed ``edges_``, on the :func:`edge_band` of the ground truth.

    Thesis: §3.4.6.2, Table 3.10
    """
    from thesislib import data

    from .inference import super_resolve
    from .metrics import evaluate, mean_metrics
    out = {}
    for s in (data.load_park_ferstl(sc, root=root) for sc in scenes):
        guide = guide_intensity(s.color) if getattr(model, "takes_guide", False) else None
        est = super_resolve(model, s.inputs[factor], factor, guide=guide)
        band = edge_band(s.target, s.valid)
        out[s.name.split("/")[-1]] = {**evaluate(est, s.target, s.valid),
                                      **{f"edges_{k}": v for k, v in
                                         evaluate(est[band], s.target[band]).items()}}
    return {"scenes": out, "mean": mean_metrics(out.values())}


def run_guided_tables(configs: dict, out_json, *, progress: bool = True,
                      scenes=("art", "books", "moebius")) -> dict:
    r"""Tables 3.9 and 3.10 (×4) from finished guided runs, beside the thesis's rows.

    .. math:: \text{row} \mapsto \big(m_\text{val}(\Theta^\star), m_\text{test}(\Theta^\star)\big)

    Parameters
    ----------
    configs : dict
        ``{row label: config path}`` (rows of Table 3.9: "Guided Stage Net(0)", ...; of
        Table 3.10: "Net*", "PD-Net*"); "Net+PD*" is the epoch-0 model of the PD-Net* run,
        "Net" (the unguided Net a run starts from, measured the same way) its epoch 0.
    out_json : path-like
        Rewritten atomically after every row; finished rows are skipped.
    progress : bool
    scenes : sequence of str
        Test scenes (:func:`evaluate_guided`).

    Returns
    -------
    dict

    Thesis: §3.4.6, Tables 3.9, 3.10
    """
    import json
    import os
    from pathlib import Path

    out_json = Path(out_json)
    res = json.loads(out_json.read_text()) if out_json.is_file() else {"rows": {}}
    res.update({"thesis_table_3_9": THESIS_TABLE_3_9,
                "thesis_table_3_10": THESIS_TABLE_3_10})
    for label, c in configs.items():
        cfg = load_guided_config(c)
        run = Path(os.path.expandvars(str(cfg["out_dir"])))
        hist = json.loads((run / "history.json").read_text())
        res["factor"] = int(cfg["train_cfg"]["factor"])
        todo = []
        if not cfg["pd"] and "Net" not in res["rows"]:
            # epoch 0 of a run from an unguided Net is that Net exactly (zero fusion): its row
            # on the same validation crops, and on the benchmark without a guide
            from .inference import PRETRAINED, load_model, pretrained
            init = cfg["init"]
            net = pretrained(init) if init in PRETRAINED else load_model(init)
            if not getattr(net, "takes_guide", False):
                todo.append(("Net", net, hist["history"][0], 0, 0))
        if cfg["pd"] and "Net+PD*" not in res["rows"]:
            todo.append(("Net+PD*", build_guided(cfg).eval(), hist["history"][0], 0, 0))
        if label not in res["rows"] and label != "Net+PD*":
            best = hist["best"]
            todo.append((label, load_guided(run / "best.pt"), best["metrics"], best["epoch"],
                         len(hist["history"]) - 1))
        for lab, model, val, epoch, epochs in todo:
            val = {k.removeprefix("val_"): v for k, v in val.items()
                   if k.startswith("val_")} or val
            h = hist["history"][:epochs + 1]
            test = evaluate_guided(model, model.factor, scenes=scenes)
            res["rows"][lab] = {"config": str(c), "val": val, "test": test,
                                "best_epoch": epoch, "epochs": epochs,
                                "steps": sum(r["steps"] for r in h),
                                "seconds": round(sum(r["seconds"] for r in h), 1),
                                "params": sum(p.numel() for p in model.parameters())}
            write_json(out_json, res, sort_keys=True)
            if progress:
                print(lab, "val MAE", round(val["MAE"], 4), "test MAE",
                      round(res["rows"][lab]["test"]["mean"]["MAE"], 4), flush=True)
    return res


def write_guided_card(weights, table_json, out_md, *, command: str, notes: str = "",
                      pdnet_json=None) -> str:
    r"""The card of shipped guided weights: command, seed, data, epochs, wall time, metrics.

    .. math:: \text{card} = (\text{command}, \text{seed}, \text{data}, e^\star,
              \text{wall time}, m_\text{val}, m_\text{test})

    Parameters
    ----------
    weights : path-like
        File written by ``export`` (:func:`thesislib.depth.experiments.export_weights`): a
        guided network (Net\ :sup:`*`) or a guided PD-Net (PD-Net\ :sup:`*`).
    table_json : path-like or sequence of path-likes
        Output(s) of :func:`run_guided_tables`; their rows are listed in order (a later file's
        row of the same label wins), the thesis's Table 3.10 rows beside them.
    out_md : path-like
        The card (Markdown), written atomically.
    command : str
        The commands that produced the weights.
    notes : str
        What was reduced from the thesis and why.
    pdnet_json : path-like, optional
        The unguided PD-Net's Table 3.5 results (:func:`thesislib.depth.pdnet.run_table_3_5`):
        its ``Net+PD`` and ``Both`` (``pdnet-x4``) rows on noisy Middlebury are listed too.

    Returns
    -------
    str

    Thesis: §3.4.6, Tables 3.9–3.10
    """
    import json
    from pathlib import Path

    w = torch.load(weights, map_location="cpu", weights_only=False)
    paths = [table_json] if isinstance(table_json, (str, Path)) else list(table_json)
    rows: dict = {}
    for t in paths:
        rows.update(json.loads(Path(t).read_text())["rows"])
    from .experiments import _card_training_lines, _finish_card, _metric_cells as fmt
    cfg, hist, spec = w["config"], w["history"], w["spec"]
    pd = spec["name"] == "GuidedPDNet"
    g = spec["guided"] if pd else spec
    frozen = float(cfg["lr_net"]) == 0.0
    n_train = len(load_guided_config({k: cfg[k] for k in GUIDED_TRAIN_DEFAULTS if k in cfg})
                  ["train_cfg"]["train"])
    stem = Path(weights).stem
    n_par = sum(v.numel() for v in w["model"].values())
    head = f"{g['name']}({g['n_guide']}) x{g['net']['factor']}"
    lines = [f"# {stem}: " + (f"PD-Net* = {head} + NLHuber_7-L2, K = {spec['n_iter']} "
                             f"(guided PD-Net, thesis §3.4.6.2)" if pd else
                             f"{head} (guided depth SR, thesis §3.4.6)"), "",
             f"- file: `data/weights/{Path(weights).name}` (sha256 in `data/MANIFEST.md`); "
             f"`thesislib.depth.pretrained(\"{stem}\")`, "
             f"`super_resolve(model, lr, 4, guide=image)`",
             f"- command: `{command}`",
             f"- network: {g['name']}(n = {g['n_guide']}), guide width {g['guide_width']}, "
             f"depth part {g['net']}"
             + (f"; weight head (3x3 conv, 24 edges) and NLHuber_7-L2 with K = {spec['n_iter']}"
                f" unrolled iterations, W = exp(-|f_r|/{spec['sigma_c']:g}) "
                f"exp(-|grad_N g|/{spec['sigma_g']:g}) (Eq. 3.31)" if pd else "")
             + f"; {n_par} parameters"]
    if pd:
        lines.append(
            f"- from `{cfg['init']}` (epoch 0 = Net+PD*: the guided Net, untrained NLHuber_7 "
            f"with the guide weights, initial setting {cfg['pd']['variational']}, weight head "
            f"bias {cfg['pd'].get('head_bias', 0.0):g}); "
            + ("every network parameter trained, the variational parameters kept at that "
               "setting (lr_var 0, Table 3.5 strategy Net only)" if float(cfg["lr_var"]) == 0
               else "trained end to end (Table 3.5 strategy Both)")
            + f": Adam, learning rates depth part "
            f"{cfg['lr_net']}, guidance network and fusion {cfg['lr_new']}, weight head "
            f"{cfg['lr_head'] if cfg.get('lr_head') is not None else cfg['lr_new']}, "
            f"variational log-parameters {cfg['lr_var']}; seed {cfg['seed']}; batch "
            f"{cfg['batch_size']} of {cfg['patch_size']}^2 patches, {cfg['patches_per_map']} "
            f"per map per epoch")
    else:
        lines.append(
            f"- from `{cfg['init']}` (from_unguided: epoch 0 is the Net exactly); depth part "
            + ("frozen (lr_net 0): only the guidance network and the fusion convolutions train"
               if frozen else f"fine-tuned at lr {cfg['lr_net']}")
            + f"; Adam lr {cfg['lr_new']} (new parts); seed {cfg['seed']}; batch "
            f"{cfg['batch_size']} of {cfg['patch_size']}^2 patches, {cfg['patches_per_map']} "
            f"per map per epoch")
    lines += [f"- data: {n_train} training renders of "
              f"`{cfg['base']}` (depth + intensity guide), its degradations and loss; validation "
              f"on {cfg['val_size']}^2 centre crops of its validation maps",
              *_card_training_lines(w, len(hist) - 1, "lowest validation MAE; epoch 0 = "
                                    + ("Net+PD*" if pd else "the unguided Net"))]
    if pd:
        last = hist[w["epoch"]] if w["epoch"] < len(hist) else hist[-1]
        if "lam" in last:
            lines.append(f"- variational parameters of the selected epoch: lam {last['lam']:.4g}, "
                         f"sigma {last['sigma']:.4g}, tau {last['tau']:.4g}, theta "
                         f"{last['theta']:.4g}, sigma*tau*L^2 {last['step_condition']:.4g}")
    lines += ["", "## Metrics, x4 (RMSE, MAE in disparity px; OL>x in %)", "",
              "Validation: the renders (benchmark noise). Test: noisy Middlebury (Art, Books, "
              "Moebius; the Park et al. inputs), guide = Rec. 709 luma of the colour view.", "",
              "| row | set | RMSE | MAE | OL>1 | OL>5 | OL>10 |", "|---|---|---|---|---|---|---|"]
    for lab, row in rows.items():
        lines.append(f"| {lab} (ours) | validation | {fmt(row['val'])} |")
        lines.append(f"| {lab} (ours) | noisy Middlebury | {fmt(row['test']['mean'])} |")
    if pdnet_json is not None:
        un = json.loads(Path(pdnet_json).read_text())["rows"]
        for lab, name in (("Net+PD", "Net+PD"), ("Both", "PD-Net (pdnet-x4)")):
            if lab in un:
                lines.append(f"| {name} (ours, unguided) | noisy Middlebury | "
                             f"{fmt(un[lab]['noisy']['mean'])} |")
    shown = ("Net", "Net+PD", "PD-Net", "Net*", "Net+PD*", "PD-Net*") if pd else ("Net", "Net*")
    for lab, row in THESIS_TABLE_3_10.items():
        if lab in shown:
            lines.append(f"| {lab} (thesis, Table 3.10) | noisy Middlebury | {fmt(row)} |")
    lines += ["", "Per scene (MAE): " + "; ".join(
        f"{lab}: " + ", ".join(f"{sc} {m['MAE']:.3f}" for sc, m in row["test"]["scenes"].items())
        for lab, row in rows.items())]
    return _finish_card(lines, notes, out_md)


def main(argv=None) -> int:
    """Command line: ``python -m thesislib.depth.guided {train,tables,export,card} ...``.

    .. math:: \\text{config} \\mapsto \\text{results under data/}

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status, 0.

    Thesis: §3.4.6 (Tables 3.9, 3.10)
    """
    import argparse
    import json
    import os
    ap = argparse.ArgumentParser(prog="python -m thesislib.depth.guided")
    sub = ap.add_subparsers(dest="cmd", required=True)
    tr = sub.add_parser("train")
    tr.add_argument("--config", required=True)
    tr.add_argument("--fresh", action="store_true")
    tb = sub.add_parser("tables")
    tb.add_argument("--rows", nargs="+", required=True, help="LABEL=CONFIG pairs")
    tb.add_argument("--out", required=True)
    ex = sub.add_parser("export")
    ex.add_argument("--run", required=True)
    ex.add_argument("--name", default="pdnet-guided-x4")
    cd = sub.add_parser("card")
    cd.add_argument("--weights", required=True)
    cd.add_argument("--results", required=True, nargs="+", help="run_guided_tables JSON(s)")
    cd.add_argument("--pdnet-results", default=None,
                    help="the unguided PD-Net's Table 3.5 JSON (its Net+PD and Both rows)")
    cd.add_argument("--out", required=True)
    cd.add_argument("--command", required=True)
    cd.add_argument("--notes", default="", help="file with the 'Reduced from the thesis' text")
    args = ap.parse_args(argv)
    torch.set_num_threads(int(os.environ.get("THESISLIB_THREADS", "1")))
    if args.cmd == "train":
        train_guided(args.config, resume=not args.fresh)
    elif args.cmd == "tables":
        run_guided_tables(dict(r.split("=", 1) for r in args.rows), args.out)
    elif args.cmd == "export":
        from .experiments import export_weights
        print(json.dumps(export_weights(os.path.expandvars(args.run), args.name), indent=1))
    else:
        from pathlib import Path
        notes = Path(args.notes).read_text() if args.notes else ""
        write_guided_card(args.weights, args.results, args.out, command=args.command,
                          notes=notes, pdnet_json=args.pdnet_results)
    return 0


if __name__ == "__main__":
    import sys

    # run the imported module's main, not this __main__ copy: classes of the checkpoints that
    # thesislib.depth.inference loads must be the ones isinstance() checks here
    from thesislib.depth.guided import main as _main
    sys.exit(_main())
