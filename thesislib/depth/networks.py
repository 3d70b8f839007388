"""The depth super-resolution network zoo of §3.4.1 (Fig. 3.5, Fig. 3.6a–g, Table 3.1).

Every network maps a low-resolution depth map :math:`s` of shape ``(B, 1, h, w)`` to a
high-resolution estimate :math:`f` of shape ``(B, 1, f h, f w)`` for an up-sampling factor
:math:`f \\in \\{2, 4, 8, 16\\}`, in the network's value scale (disparities scaled to
:math:`[0, 1]`, §3.4.1; see :mod:`thesislib.depth.patches`).

Conventions (the thesis's Fig. 3.6 is not in the OCR text; where the text is silent we
follow the cited papers and write the choice down here, once):

* convolutions are :math:`3\\times 3` with 64 feature maps, zero "same" padding, and a ReLU
  after every layer but the last (§3.4.1, "filter size of 3 x 3 pixel and the same number of
  feature maps, i.e. 64"); ``width`` changes the 64;
* "bicubic up-sampling" inside a network is :func:`bicubic`, MATLAB's ``imresize`` (Keys'
  cubic, :math:`a=-0.5`, mirrored borders), the same as the bicubic baseline;
* a residual variant ("r", the mid-resolution input, §3.4.1) adds :func:`bicubic` of the input
  to the output of its last layer, so with the last layer zero it *is* bicubic up-sampling;
* a deconvolution ("d") that doubles the resolution is a transposed :math:`4\\times 4`
  convolution with stride 2 and padding 1; a pixel shuffle ("p", Fig. 3.5) is a :math:`3\\times 3`
  convolution to :math:`4 C` maps followed by :func:`torch.nn.functional.pixel_shuffle`;
* ``local_mean=k`` (0 in the thesis) removes the :math:`k\\times k` local mean :math:`\\bar s` of
  the input before the convolutions and adds :math:`\\uparrow_f \\bar s` back,
  :math:`f = g(s - \\bar s) + \\uparrow_f \\bar s`; for a residual network this is still
  :math:`\\uparrow_f s + g'(s)`, only the convolutions no longer see the large constant part of
  the disparities (with it, Adam needed far more steps than a CPU budget allows: the shipped
  networks use :math:`k = 7`);
* weights are initialised orthogonally (Saxe et al., the thesis's [202]; gain
  :math:`\\sqrt 2` before a ReLU, 1 otherwise) and biases to zero (§3.4.1).

The step-wise networks (MSNET, MSRCNN) expose :meth:`MSRCNN.features` (the last
high-resolution feature map) and ``head`` (its last convolution) so that the variational
layers of §3.3.2 can be put on the same trunk.

Thesis: §3.4.1, Fig. 3.5, Fig. 3.6, Table 3.1
"""
from __future__ import annotations

import math

import numpy as np

import torch
import torch.nn.functional as F
from torch import nn

from .._validate import check_int
from .baselines import upsample
from .degradation import FACTORS  # the up-sampling factors of the thesis (Tables 3.6, 3.7)

__all__ = ["FACTORS", "bicubic", "SRCNN", "ESPCNN", "VDSRCNN", "RED", "MSNET", "MSRCNN",
           "NETWORKS", "build_network", "grow_factor", "count_parameters", "receptive_field"]



def _check_factor(factor, where: str) -> int:
    """One of :data:`FACTORS` (Python or numpy int, not bool) as an ``int``."""
    if isinstance(factor, bool) or not isinstance(factor, (int, np.integer)) \
            or int(factor) not in FACTORS:
        raise ValueError(f"{where}: factor must be one of {FACTORS}, got {factor!r}")
    return int(factor)


def _check_int(value, name: str, where: str, lo: int) -> int:
    return check_int(value, name, where, minimum=lo)


def _check_input(x: torch.Tensor, where: str) -> None:
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{where}: input must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() != 4 or x.shape[1] != 1:
        raise ValueError(f"{where}: input must have shape (B, 1, h, w), got {tuple(x.shape)}")


def bicubic(x: torch.Tensor, factor: int) -> torch.Tensor:
    """Bicubic up-sampling of a batch of depth maps, exactly MATLAB's ``imresize(s, f)``.

    .. math:: \\uparrow_f s = U_r\\, s\\, U_c^\\top, \\qquad U_{x,j} = k(u_x - j), \\quad
              k(t) = \\begin{cases} 1.5|t|^3 - 2.5|t|^2 + 1 & |t| \\le 1 \\\\
              -0.5|t|^3 + 2.5|t|^2 - 4|t| + 2 & 1 < |t| < 2 \\end{cases}

    (Keys' kernel with :math:`a = -0.5`, MATLAB's pixel centres and mirrored borders): the
    bicubic baseline :func:`thesislib.depth.baselines.upsample`, applied as two dense,
    differentiable matrix products.

    Parameters
    ----------
    x : Tensor, shape (B, C, h, w)
        Low-resolution maps :math:`s`.
    factor : int
        Up-sampling factor :math:`f`.

    Returns
    -------
    Tensor, shape (B, C, f h, f w)

    Thesis: §3.4.1 (the "mid-resolution input" of the residual networks), Fig. 3.6
    """
    return upsample(x, factor, "bicubic")


def _conv(cin: int, cout: int, k: int = 3) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, k, padding=k // 2)


def _deconv(cin: int, cout: int) -> nn.ConvTranspose2d:
    return nn.ConvTranspose2d(cin, cout, 4, stride=2, padding=1)


def _chain(cin: int, width: int, n: int) -> list[nn.Module]:
    """n conv+ReLU layers, the first from cin channels."""
    layers: list[nn.Module] = []
    for i in range(n):
        layers += [_conv(cin if i == 0 else width, width), nn.ReLU(inplace=True)]
    return layers


def _init(module: nn.Module) -> None:
    """Orthogonal weights (gain sqrt 2 before a ReLU, 1 at the output), zero biases."""
    convs = [m for m in module.modules() if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
    for m in convs:
        gain = 1.0 if getattr(m, "_is_output", False) else math.sqrt(2.0)
        nn.init.orthogonal_(m.weight, gain=gain)
        nn.init.zeros_(m.bias)


def _mark_output(m: nn.Module) -> nn.Module:
    m._is_output = True
    return m


class _SRNet(nn.Module):
    """Common interface: factor, residual flag, input check, init."""

    name = "net"

    def __init__(self, factor: int, residual: bool, local_mean: int = 0):
        super().__init__()
        self.factor = _check_factor(factor, type(self).__name__)
        self.residual = bool(residual)
        if isinstance(local_mean, bool) or not isinstance(local_mean, int) or local_mean < 0 \
                or (local_mean and local_mean % 2 == 0):
            raise ValueError(f"{type(self).__name__}: local_mean must be 0 or an odd int >= 1, "
                             f"got {local_mean!r}")
        self.local_mean = local_mean

    def _split(self, x: torch.Tensor):
        """(x - m, m) with m the k x k local mean of the input (replicated borders), or (x, None)."""
        k = self.local_mean
        if not k:
            return x, None
        p = k // 2
        m = F.avg_pool2d(F.pad(x, (p, p, p, p), mode="replicate"), k, stride=1)
        return x - m, m

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Super-resolve ``x`` (B, 1, h, w) to (B, 1, f h, f w).

        .. math:: f = g(s - \\bar s) + \\uparrow_f \\bar s \\quad (\\bar s: k\\times k
                  \\text{ local mean, if } k = \\texttt{local\\_mean} > 0), \\qquad f = g(s)
                  \\text{ otherwise}

        Parameters
        ----------
        x : Tensor, shape (B, 1, h, w)

        Returns
        -------
        Tensor, shape (B, 1, f h, f w)

        Thesis: §3.4.1, Fig. 3.6
        """
        _check_input(x, type(self).__name__)
        z, m = self._split(x)
        y = self._net(z)
        return y if m is None else y + bicubic(m, self.factor)

    def _finish(self) -> None:
        _init(self)

    def _out(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return y + bicubic(x, self.factor) if self.residual else y

    def extra_repr(self) -> str:
        return f"factor={self.factor}, residual={self.residual}"


class SRCNN(_SRNet):
    """SRCNN of Dong et al.: bicubic up-sampling, then three convolutions (9-1-5).

    .. math:: f = W_3 * \\max(0, W_2 * \\max(0, W_1 * \\uparrow_f s + b_1) + b_2) + b_3

    with :math:`9\\times 9\\times 64`, :math:`1\\times 1\\times 32` and :math:`5\\times 5\\times 1`
    filters (the 9-1-5 network of the original paper); 8,129 parameters.

    Parameters
    ----------
    factor : int
        Up-sampling factor :math:`f \\in \\{2, 4, 8, 16\\}`.

    Thesis: §3.4.1, Fig. 3.6a, Table 3.1 (SRCNN)
    """

    def __init__(self, factor: int = 4, *, local_mean: int = 0):
        super().__init__(factor, False, local_mean)
        self.body = nn.Sequential(_conv(1, 64, 9), nn.ReLU(inplace=True),
                                  _conv(64, 32, 1), nn.ReLU(inplace=True),
                                  _mark_output(_conv(32, 1, 5)))
        self._finish()

    def _net(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(bicubic(x, self.factor))


class ESPCNN(_SRNet):
    """Efficient sub-pixel CNN of Shi et al.: n convolutions at low resolution, pixel shuffle.

    .. math:: f = \\mathrm{PS}_f(W_n * h_{n-1}) \\;[+ \\uparrow_f s], \\quad
              h_i = \\max(0, W_i * h_{i-1}), \\; h_0 = s

    The last convolution has :math:`f^2` output maps that the pixel shuffle (Fig. 3.5)
    rearranges into one map of :math:`f` times the resolution.

    Parameters
    ----------
    n : int
        Number of convolution layers (>= 2), the :math:`n` of ESPCNN(n).
    factor : int
        Up-sampling factor :math:`f`.
    residual : bool
        ESPCNN(n, r): learn the residual to the bicubic mid-resolution input.
    width : int
        Feature maps per hidden layer (64 in the thesis).

    Thesis: §3.4.1, Fig. 3.5, Fig. 3.6b, Table 3.1 (ESPCNN(n), ESPCNN(n, r))
    """

    def __init__(self, n: int = 8, factor: int = 4, residual: bool = False, width: int = 64, *,
                 local_mean: int = 0):
        super().__init__(factor, residual, local_mean)
        self.n = _check_int(n, "n", "ESPCNN", 2)
        width = _check_int(width, "width", "ESPCNN", 1)
        self.body = nn.Sequential(*_chain(1, width, n - 1),
                                  _mark_output(_conv(width, factor * factor)))
        self._finish()

    def _net(self, x: torch.Tensor) -> torch.Tensor:
        return self._out(x, F.pixel_shuffle(self.body(x), self.factor))


class VDSRCNN(_SRNet):
    """VDSR of Kim et al.: n convolutions on the bicubic input, learning the residual.

    .. math:: f = \\uparrow_f s + W_n * h_{n-1}, \\quad h_i = \\max(0, W_i * h_{i-1}),
              \\; h_0 = \\uparrow_f s

    Parameters: :math:`10w + (n-2)(9w^2 + w) + 9w + 1`; VDSRCNN(20): 665,921.

    Parameters
    ----------
    n : int
        Number of :math:`3\\times 3` convolution layers (>= 2), the :math:`n` of VDSRCNN(n).
    factor : int
        Up-sampling factor :math:`f`.
    width : int
        Feature maps per hidden layer (64).

    Thesis: §3.4.1, Fig. 3.6c, Table 3.1 (VDSRCNN(n))
    """

    def __init__(self, n: int = 20, factor: int = 4, width: int = 64, *, local_mean: int = 0):
        super().__init__(factor, True, local_mean)
        self.n = _check_int(n, "n", "VDSRCNN", 2)
        width = _check_int(width, "width", "VDSRCNN", 1)
        self.body = nn.Sequential(*_chain(1, width, n - 1), _mark_output(_conv(width, 1)))
        self._finish()

    def _net(self, x: torch.Tensor) -> torch.Tensor:
        up = bicubic(x, self.factor)
        return up + self.body(up)


class RED(_SRNet):
    """Residual encoder-decoder network of Mao et al. on the bicubic input.

    :math:`n/2` convolutions (encoder) and :math:`n/2` transposed convolutions (decoder),
    all :math:`3\\times 3` with stride 1; the output of every second encoder layer is added to
    the input of the decoder layer at the same depth (symmetric skips, Mao et al.), and the
    bicubic input to the output (:math:`m = n/2`):

    .. math:: e_i = \\max(0, W_i * e_{i-1}),\\; e_0 = \\uparrow_f s, \\qquad
              g_j = V_j \\star \\big(\\max(0, g_{j-1}) + [m - j \\text{ even}]\\, e_{m-j}\\big),
              \\; g_0 = V_1 \\star e_m, \\qquad f = \\uparrow_f s + g_m

    We read the :math:`n` of RED(n) as the total number of layers, as in Mao et al.'s RED10/20/30
    (the thesis's "pairs" would double that).

    Parameters
    ----------
    n : int
        Total number of layers, even (RED(20), RED(30) in Table 3.1).
    factor : int
        Up-sampling factor :math:`f`.
    width : int
        Feature maps per hidden layer (64).

    Thesis: §3.4.1, Fig. 3.6d, Table 3.1 (RED(n))
    """

    def __init__(self, n: int = 20, factor: int = 4, width: int = 64, *, local_mean: int = 0):
        super().__init__(factor, True, local_mean)
        self.n = _check_int(n, "n", "RED", 4)
        if n % 2:
            raise ValueError(f"RED: n must be even (n/2 convolutions and n/2 deconvolutions), "
                             f"got {n}")
        width = _check_int(width, "width", "RED", 1)
        half = n // 2
        self.encoder = nn.ModuleList([_conv(1 if i == 0 else width, width) for i in range(half)])
        dec = [nn.ConvTranspose2d(width, width, 3, padding=1) for _ in range(half - 1)]
        dec.append(_mark_output(nn.ConvTranspose2d(width, 1, 3, padding=1)))
        self.decoder = nn.ModuleList(dec)
        self._finish()

    def _net(self, x: torch.Tensor) -> torch.Tensor:
        up = bicubic(x, self.factor)
        h, skips = up, {}
        for i, conv in enumerate(self.encoder):
            h = F.relu(conv(h))
            if i % 2 == 1:
                skips[i] = h
        half = len(self.decoder)
        for j, deconv in enumerate(self.decoder):
            mirror = half - 1 - j          # the encoder output at the same depth
            if j > 0 and mirror in skips:
                h = h + skips[mirror]
            h = deconv(h)
            if j < half - 1:
                h = F.relu(h)
        return up + h


class _Stepwise(_SRNet):
    """Shared trunk of MSNET and MSRCNN: per doubling, n convolutions and one up-sampling."""

    def __init__(self, n: int, up: str, factor: int, residual: bool, width: int, where: str,
                 local_mean: int = 0):
        super().__init__(factor, residual, local_mean)
        self.n = _check_int(n, "n", where, 1)
        width = _check_int(width, "width", where, 1)
        if up not in ("p", "d"):
            raise ValueError(f"{where}: up must be 'p' (pixel shuffle) or 'd' (deconvolution), "
                             f"got {up!r}")
        self.up, self.width = up, width
        stages = []
        for k in range(int(math.log2(factor))):
            layers = _chain(1 if k == 0 else width, width, n)
            if up == "d":
                layers += [_deconv(width, width), nn.ReLU(inplace=True)]
            else:
                layers += [_conv(width, 4 * width), nn.PixelShuffle(2), nn.ReLU(inplace=True)]
            stages.append(nn.Sequential(*layers))
        self.stages = nn.ModuleList(stages)
        self.head = _mark_output(_conv(width, 1))
        self._finish()

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """The last feature map, at the output resolution: shape (B, width, f h, f w).

        .. math:: h_k = U_k(C_k^{(n)} \\circ \\dots \\circ C_k^{(1)}(h_{k-1})), \\; h_0 = s

        Parameters
        ----------
        x : Tensor, shape (B, 1, h, w)
            Low-resolution input in the network's value scale.

        Returns
        -------
        Tensor, shape (B, width, f h, f w)

        Thesis: §3.4.1, Fig. 3.6e–g
        """
        _check_input(x, type(self).__name__)
        return self._trunk(self._split(x)[0])

    def _trunk(self, h: torch.Tensor) -> torch.Tensor:
        for stage in self.stages:
            h = stage(h)
        return h

    def _net(self, x: torch.Tensor) -> torch.Tensor:
        return self._out(x, self.head(self._trunk(x)))


class MSNET(_Stepwise):
    """MS-Net of Hui et al.: one convolution and one deconvolution per doubling.

    .. math:: h_k = \\max(0, D_k \\star \\max(0, W_k * h_{k-1})), \\; h_0 = s, \\qquad
              f = W_{out} * h_{\\log_2 f}

    Parameters
    ----------
    factor : int
        Up-sampling factor :math:`f` (:math:`\\log_2 f` steps).
    width : int
        Feature maps (64).

    Thesis: §3.4.1, Fig. 3.6e, Table 3.1 (MSNET)
    """

    def __init__(self, factor: int = 4, width: int = 64, *, local_mean: int = 0):
        super().__init__(1, "d", factor, False, width, "MSNET", local_mean)


class MSRCNN(_Stepwise):
    """The thesis's multi-scale residual network MSRCNN(n, p|d[, r]).

    Per doubling of the resolution :math:`k = 1..\\log_2 f`: :math:`n` convolutions with ReLU,
    then one up-sampling layer :math:`U_k` (pixel shuffle "p", Fig. 3.6f, or deconvolution
    "d", Fig. 3.6g); a last convolution to one map, plus the bicubic mid-resolution input for
    the residual variant "r":

    .. math:: h_k = U_k\\big(C_k^{(n)} \\circ \\dots \\circ C_k^{(1)}(h_{k-1})\\big),\\;
              h_0 = s, \\qquad f = W_{out} * h_{\\log_2 f} \\;[+ \\uparrow_f s]

    Only the last stage works at the output resolution, which makes it fast (§3.4.1).
    Parameters: :math:`(9w + w) + (n k - 1)(9w^2 + w) + k\\,u + (9w + 1)` for
    :math:`k = \\log_2 f` stages of width :math:`w`, with :math:`u = 16 w^2 + w` ("d") or
    :math:`36 w^2 + 4w` ("p"); MSRCNN(5, d, r) for ×4 at :math:`w = 64`: 464,769.

    Parameters
    ----------
    n : int
        Convolutions per up-sampling module (3, 5, 7 in Table 3.1).
    up : {"d", "p"}
        Deconvolution or pixel-shuffle up-sampling.
    residual : bool
        The "r" variant (the thesis's choice: MSRCNN(5, d, r)).
    factor : int
        Up-sampling factor :math:`f`.
    width : int
        Feature maps (64 in the thesis).

    Thesis: §3.4.1, Fig. 3.6f–g, Table 3.1 (MSRCNN(n, p|d, r))
    """

    def __init__(self, n: int = 5, up: str = "d", residual: bool = True, factor: int = 4,
                 width: int = 64, *, local_mean: int = 0):
        super().__init__(n, up, factor, residual, width, "MSRCNN", local_mean)


#: Constructors by name (for configs).
NETWORKS = {"SRCNN": SRCNN, "ESPCNN": ESPCNN, "VDSRCNN": VDSRCNN, "RED": RED, "MSNET": MSNET,
            "MSRCNN": MSRCNN}


def grow_factor(model: nn.Module, factor: int) -> nn.Module:
    r"""A stepwise network for a larger factor, warm-started from a trained one.

    MSNET and MSRCNN up-sample by 2 per stage (:math:`k = \log_2 f` stages), and every stage
    after the first maps :math:`w` to :math:`w` channels.  The network for :math:`f' > f` keeps
    the trained stages and repeats the last one for the new doublings:

    .. math:: (C, U)_k' = (C, U)_{\min(k,\, k_0 - 1)}, \quad k = 0, \dots, \log_2 f' - 1,
              \qquad W_{out}' = W_{out}, \quad k_0 = \log_2 f

    so that it starts as "the ×f network, then its last ×2 stage once more" (a fine-tuning
    start for the ×8/×16 networks of Table 3.7 from the ×4 one, instead of a random one).

    Parameters
    ----------
    model : MSNET or MSRCNN
        Trained at factor :math:`f \ge 4` (a ×2 network has no w-to-w stage to repeat).
    factor : int
        The new factor :math:`f' > f`, a power of two.

    Returns
    -------
    nn.Module
        A new network of the same class and constructor arguments at ``factor`` (train mode).

    Raises
    ------
    TypeError
        If ``model`` is not a stepwise network.
    ValueError
        If ``factor`` is not a power of two larger than the model's, or the model is ×2.

    Thesis: §3.4.1, Fig. 3.6e–g (one up-sampling module per doubling); Table 3.7 (×8, ×16)
    """
    if not isinstance(model, _Stepwise):
        raise TypeError(f"grow_factor: model must be MSNET or MSRCNN, got {type(model).__name__}")
    new_factor = _check_factor(factor, "grow_factor")
    k0 = len(model.stages)
    if new_factor <= model.factor:
        raise ValueError(f"grow_factor: factor must exceed the model's {model.factor}, got "
                         f"{new_factor}")
    if k0 < 2:
        raise ValueError("grow_factor: a x2 network has no width-to-width stage to repeat; "
                         "start from a x4 (or larger) network")
    import inspect
    kwargs = {"n": model.n, "up": model.up, "residual": model.residual, "width": model.width,
              "local_mean": model.local_mean}
    takes = inspect.signature(type(model)).parameters  # MSNET fixes n, up and residual
    grown = type(model)(factor=new_factor, **{k: v for k, v in kwargs.items() if k in takes})
    src = model.state_dict()
    dst = grown.state_dict()
    for key in dst:
        if key.startswith("stages."):
            _, k, rest = key.split(".", 2)
            dst[key] = src[f"stages.{min(int(k), k0 - 1)}.{rest}"].clone()
        else:
            dst[key] = src[key].clone()
    grown.load_state_dict(dst)
    return grown


def build_network(name: str, factor: int, **kwargs) -> nn.Module:
    """Construct a network of the zoo by name, e.g. ``build_network("MSRCNN", 4, n=5, up="d")``.

    .. math:: \\text{name}, f, \\theta_0 \\mapsto f_\\theta : \\mathbb{R}^{h\\times w}
              \\to \\mathbb{R}^{f h \\times f w}

    Parameters
    ----------
    name : str
        One of :data:`NETWORKS`.
    factor : int
        Up-sampling factor :math:`f`.
    **kwargs
        The constructor's other arguments (``n``, ``up``, ``residual``, ``width``).

    Returns
    -------
    torch.nn.Module

    Raises
    ------
    ValueError
        If ``name`` is unknown (the known names are listed).

    Thesis: §3.4.1, Table 3.1
    """
    if name not in NETWORKS:
        raise ValueError(f"build_network: name must be one of {sorted(NETWORKS)}, got {name!r}")
    return NETWORKS[name](factor=factor, **kwargs)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters :math:`|\\theta|`.

    .. math:: |\\theta| = \\sum_{\\text{layers}} (C_{in} C_{out} k^2 + C_{out})

    Parameters
    ----------
    model : torch.nn.Module

    Returns
    -------
    int

    Thesis: §3.4.1, Table 3.1
    """
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def receptive_field(model: nn.Module) -> int:
    """Smallest low-resolution input side the network accepts, from its receptive field.

    .. math:: r = 1 + \\sum_\\ell (k_\\ell - 1)\\, \\prod_{m<\\ell} s_m^{-1}
              \\quad\\text{(in input pixels; at least one output block is unaffected by padding)}

    We return :math:`\\lceil r \\rceil` input pixels: a smaller input has no output pixel
    whose receptive field lies inside the image.

    Parameters
    ----------
    model : torch.nn.Module
        A network of this module.

    Returns
    -------
    int

    Thesis: §3.4.1 (patch-based training, 128 x 128 patches)
    """
    if not isinstance(model, _SRNet):
        raise TypeError(f"receptive_field: model must be a network of thesislib.depth.networks, "
                        f"got {type(model).__name__}")
    f = model.factor
    if isinstance(model, _Stepwise):
        extent, scale = 0.0, 1.0  # scale: input pixels per pixel of the current stage
        for stage in model.stages:
            for m in stage:
                if isinstance(m, nn.Conv2d):
                    extent += (m.kernel_size[0] - 1) * scale
                elif isinstance(m, nn.ConvTranspose2d):
                    extent += 1.0 * scale  # a 4x4 stride-2 kernel reads 2 input pixels
                elif isinstance(m, nn.PixelShuffle):
                    pass
            scale /= 2
        extent += (model.head.kernel_size[0] - 1) * scale
    elif isinstance(model, ESPCNN):
        extent = float(sum(m.kernel_size[0] - 1 for m in model.modules()
                           if isinstance(m, nn.Conv2d)))
    else:  # networks on the bicubic input: kernels in output pixels, bicubic support 4
        extent = sum(m.kernel_size[0] - 1 for m in model.modules()
                     if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))) / f + 3
    if model.local_mean:
        extent += model.local_mean - 1
    return int(math.ceil(extent)) + 1
