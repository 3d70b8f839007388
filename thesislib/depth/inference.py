"""Apply a trained SR network to a depth map of any size and value range (§3.4.1, §3.4.5).

:func:`super_resolve` takes a low-resolution map in its own units and returns the
high-resolution estimate in the same units: it maps the values into the network's [0, 1]
scale with the :class:`~thesislib.depth.patches.DepthScaling` recorded with the model,
pads the map (mirror) by the network's receptive field, runs the network, crops, and maps
back.  :func:`pretrained` loads the shipped weights (``data/weights/*.pt``, verified by
sha256 through :mod:`thesislib.data`); :func:`load_model` loads any checkpoint written by
:mod:`thesislib.depth.train`.

Importing this module does not import torch; the functions do.

Thesis: §3.4.1 (networks, scaling to [0, 1]), §3.4.5 (evaluation on Middlebury)
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .patches import DEFAULT_SCALING, DepthScaling

__all__ = ["PRETRAINED", "super_resolve", "load_model", "pretrained", "input_mapping"]

#: Shipped weights: name -> file under ``data/`` (registered in ``data/MANIFEST.md``).
PRETRAINED: dict[str, str] = {
    "net-x4": "weights/net-x4.pt",
    "net-x4-ft": "weights/net-x4-ft.pt",
    "net-x4-ft2": "weights/net-x4-ft2.pt",
    "net-x4-ft3": "weights/net-x4-ft3.pt",
    "net-x8": "weights/net-x8.pt",
    "net-x16": "weights/net-x16.pt",
    "pdnet-x8": "weights/pdnet-x8.pt",
    "pdnet-x16": "weights/pdnet-x16.pt",
    "net-x2": "weights/net-x2.pt",
    "net-x2-nf": "weights/net-x2-nf.pt",
    "net-x4-nf": "weights/net-x4-nf.pt",
    "pdnet-x4": "weights/pdnet-x4.pt",
    "pdnet-x4-ft": "weights/pdnet-x4-ft.pt",
    "pdnet-x4-ft-k30": "weights/pdnet-x4-ft-k30.pt",
    "pdnet-x4-ft3": "weights/pdnet-x4-ft3.pt",
    "pdnet-x4-ft4": "weights/pdnet-x4-ft4.pt",
    "guided-x4": "weights/guided-x4.pt",
    "pdnet-guided-x4": "weights/pdnet-guided-x4.pt",
}


def input_mapping(lr: np.ndarray, scaling: DepthScaling, value_range: Any = "auto"
                  ) -> tuple[float, float]:
    """The affine map :math:`d \\mapsto a d + b` that brings ``lr`` into the training range.

    .. math:: a = \\frac{d_{hi} - d_{lo}}{q_{hi} - q_{lo}}, \\quad b = d_{lo} - a\\, q_{lo}

    where :math:`[d_{lo}, d_{hi}]` is ``scaling.train_range`` and :math:`[q_{lo}, q_{hi}]` is

    * ``value_range=None``: no mapping (:math:`a = 1, b = 0`); the data are in the units the
      network was trained in (full-size disparity pixels);
    * ``value_range=(q_lo, q_hi)``: the given range;
    * ``value_range="auto"`` (default): no mapping when the 1st and 99th percentiles of ``lr``
      lie within :math:`[d_{lo}/3, 1.5\\, d_{hi}]` (e.g. every noisy Middlebury input);
      otherwise the 1st–99th percentile range of ``lr`` (a map in metres, an 8-bit map of
      another scale, a quarter-size disparity).

    Parameters
    ----------
    lr : ndarray, shape (h, w)
        Low-resolution input :math:`s`.
    scaling : DepthScaling
        The model's recorded scaling.
    value_range : None, "auto" or (float, float)

    Returns
    -------
    (a, b) : tuple of float

    Raises
    ------
    ValueError
        For a ``value_range`` that is not None, "auto" or an increasing finite pair.

    Thesis: §3.4.1 ("scaled to have a value range of [0, 1]")
    """
    lo, hi = scaling.train_range
    if value_range is None:
        return 1.0, 0.0
    if isinstance(value_range, str):
        if value_range != "auto":
            raise ValueError(f"super_resolve: value_range must be None, 'auto' or (lo, hi), "
                             f"got {value_range!r}")
        q_lo, q_hi = (float(v) for v in np.percentile(lr, [1.0, 99.0]))
        if q_lo >= lo / 3.0 and q_hi <= 1.5 * hi:
            return 1.0, 0.0
        if not q_hi > q_lo:  # (almost) constant map: shift it into the range
            return 1.0, 0.5 * (lo + hi) - q_lo
    else:
        try:
            q_lo, q_hi = (float(v) for v in value_range)
        except (TypeError, ValueError):
            raise ValueError(f"super_resolve: value_range must be None, 'auto' or (lo, hi), "
                             f"got {value_range!r}") from None
        if not (np.isfinite(q_lo) and np.isfinite(q_hi) and q_hi > q_lo):
            raise ValueError(f"super_resolve: value_range must be finite with lo < hi, "
                             f"got {value_range!r}")
    a = (hi - lo) / (q_hi - q_lo)
    return a, lo - a * q_lo


def super_resolve(model, lr, factor: int, guide=None, *, value_range: Any = "auto",
                  pad: int | None = None, ensemble: bool = False) -> np.ndarray:
    """Super-resolve a depth map of any size with a trained network.

    .. math:: \\hat t = \\frac1a\\Big(c\\, \\mathcal C\\big(f_\\theta\\big(\\tfrac{\\mathcal P(a s + b)
              - o}{c}\\big)\\big) + o - b\\Big)

    with the input mapping :math:`(a, b)` of :func:`input_mapping`, the network scaling
    :math:`(o, c)` (:class:`~thesislib.depth.patches.DepthScaling`), :math:`\\mathcal P` a
    mirror padding by ``pad`` low-resolution pixels and :math:`\\mathcal C` the crop of
    ``factor * pad`` output pixels.

    Parameters
    ----------
    model : torch.nn.Module or str
        A network of :mod:`thesislib.depth.networks` (its ``scaling`` attribute, set by
        :func:`load_model`, is used; :data:`DEFAULT_SCALING` otherwise), or the name of
        shipped weights (:func:`pretrained`).
    lr : array_like, shape (h, w)
        Low-resolution map :math:`s`, finite, in any units.
    factor : {2, 4, 8, 16}
        Up-sampling factor; must be the network's.
    guide : array_like, shape (factor h, factor w) or (factor h, factor w, 3), optional
        High-resolution guidance image, aligned with the output, for the guided models
        (``model.takes_guide``: :mod:`thesislib.depth.guided`, which need it): an intensity
        image in [0, 1] or an 8-bit grey/colour image (converted by
        :func:`~thesislib.depth.guided.guide_intensity`).  The unguided networks and PD-Net
        take none and raise if given one.
    value_range : None, "auto" or (float, float)
        See :func:`input_mapping`.
    pad : int, optional
        Mirror padding in input pixels (default: the receptive field).
    ensemble : bool
        Average the estimates of the 8 flips/transposes of the input (each transformed back),
        :math:`\\hat t = \\frac18 \\sum_{g} g^{-1} \\hat t(g\\, s)`; 8 times the cost.

    Returns
    -------
    ndarray, float64, shape (factor h, factor w)
        Estimate in the units of ``lr``.

    Raises
    ------
    ValueError
        If ``lr`` is not 2-D, has non-finite values or is smaller than the network's
        receptive field; if ``factor`` is not 2, 4, 8, 16 or not the network's factor; if a
        ``guide`` is given to a model that takes none, or none to a guided model; if the
        guide's size is not ``factor`` times the size of ``lr`` or its values are not an
        intensity image.
    TypeError
        If ``model`` is not a Module or a name.

    Thesis: §3.4.1, §3.4.5 (Tables 3.6, 3.7)
    """
    import torch

    from .._validate import check_int
    from .networks import _SRNet, _check_factor, receptive_field
    if isinstance(model, str):
        model = pretrained(model)
    if not isinstance(model, torch.nn.Module):
        raise TypeError(f"super_resolve: model must be a torch.nn.Module or a pretrained name, "
                        f"got {type(model).__name__}")
    takes_guide = bool(getattr(model, "takes_guide", False))
    if guide is not None and not takes_guide:
        raise ValueError(f"super_resolve: {type(model).__name__} takes no guidance image "
                         f"(guide=...); give guide=None or a guided model")
    if guide is None and takes_guide:
        raise ValueError(f"super_resolve: {type(model).__name__} is a guided model and needs "
                         f"guide=<high-resolution intensity image of shape (factor h, factor w)>")
    factor = _check_factor(factor, "super_resolve")
    net_factor = getattr(model, "factor", factor)
    if net_factor != factor:
        raise ValueError(f"super_resolve: factor={factor} but the network up-samples by "
                         f"{net_factor}")
    s = np.asarray(lr, dtype=np.float64)
    if s.ndim != 2:
        raise ValueError(f"super_resolve: lr must be a 2-D map (h, w), got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError(f"super_resolve: lr must be finite, got {int((~np.isfinite(s)).sum())} "
                         f"non-finite value(s)")
    core = model  # PD-Net: its network; guided PD-Net: its guided network's depth part
    while not isinstance(core, _SRNet) and isinstance(getattr(core, "net", None), torch.nn.Module):
        core = core.net
    rf = receptive_field(core)
    if min(s.shape) < rf:
        raise ValueError(f"super_resolve: lr of shape {s.shape} is smaller than the network's "
                         f"receptive field ({rf} x {rf} input pixels); give at least {rf} "
                         f"pixels on each side")
    gi = None
    if takes_guide:
        from .guided import check_guide
        gi = check_guide(guide, (factor * s.shape[0], factor * s.shape[1]), "super_resolve")
    if pad is None:
        pad = rf
    pad = min(check_int(pad, "pad", "super_resolve", minimum=0), min(s.shape) - 1)
    scaling = getattr(model, "scaling", DEFAULT_SCALING)
    a, b = input_mapping(s, scaling, value_range)
    x = scaling.to_net(np.pad(a * s + b, pad, mode="symmetric"))
    if gi is not None:  # the same mirror padding at the output resolution: still aligned
        gi = np.pad(gi, pad * factor, mode="symmetric")
    was_training = model.training
    model.eval()
    syms = [(t, k) for t in (False, True) for k in range(4)] if ensemble else [(False, 0)]
    try:
        with torch.no_grad():
            dtype = next(model.parameters()).dtype
            acc = 0.0
            for transpose, k in syms:
                xi = np.rot90(x.T if transpose else x, k)
                xt = torch.from_numpy(np.ascontiguousarray(xi)[None, None]).to(dtype)
                if gi is None:
                    yi = model(xt)
                else:
                    g = np.rot90(gi.T if transpose else gi, k)
                    yi = model(xt, torch.from_numpy(np.ascontiguousarray(g)[None, None]).to(dtype))
                yi = np.rot90(yi[0, 0].double().numpy(), -k)
                acc = acc + (yi.T if transpose else yi)
            y = acc / len(syms)
    finally:
        model.train(was_training)
    p = pad * factor
    y = y[p:y.shape[0] - p, p:y.shape[1] - p]
    return (scaling.from_net(y) - b) / a


def load_model(path: str | os.PathLike):
    """Load a network from a checkpoint of :mod:`thesislib.depth.train` (eval mode).

    .. math:: \\text{file} \\mapsto f_{\\theta^\\star}

    Parameters
    ----------
    path : path-like
        ``best.pt``/``last.pt`` or shipped weights: a dict with ``model`` (state dict),
        ``spec`` (``name``, ``factor`` and constructor arguments) and ``scaling``.

    Returns
    -------
    torch.nn.Module
        In eval mode, with attributes ``scaling`` (:class:`DepthScaling`) and ``spec``.

    Raises
    ------
    ValueError
        If the file is not such a checkpoint.

    Thesis: §3.4.1
    """
    import torch

    from .networks import build_network
    p = Path(path)
    try:
        state = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as exc:  # corrupt or not a torch file
        raise ValueError(f"load_model: {p} is not a readable checkpoint ({exc})") from exc
    if not isinstance(state, dict) or not {"model", "spec", "scaling"} <= set(state):
        raise ValueError(f"load_model: {p} lacks model/spec/scaling; not a checkpoint of "
                         f"thesislib.depth.train")
    if state["spec"].get("name") == "PDNet":  # a network + unrolled NLHuber_7 (§3.4.4)
        from .pdnet import load_pdnet
        return load_pdnet(p)
    from .guided import GUIDED
    if state["spec"].get("name") in GUIDED:  # guided networks / guided PD-Net (§3.4.6)
        from .guided import load_guided
        return load_guided(p)
    spec = dict(state["spec"])
    name, factor = spec.pop("name"), spec.pop("factor")
    model = build_network(name, factor, **spec)
    model.load_state_dict(state["model"])
    model.scaling = DepthScaling.from_dict(state["scaling"])
    model.spec = dict(state["spec"])
    return model.eval()


def pretrained(name: str = "net-x4", *, root: str | os.PathLike | None = None):
    """A shipped network in eval mode; its file is checked by sha256 first.

    .. math:: \\text{name} \\mapsto f_{\\theta^\\star}, \\quad
              \\operatorname{sha256}(\\text{file}) = \\text{manifest}

    Parameters
    ----------
    name : str
        One of :data:`PRETRAINED` (``"net-x4"``, ``"net-x2"``: MSRCNN(5, d, r) for ×4 and
        ×2, Huber loss, mostly noisy inputs, Table 3.7; ``"net-x4-nf"``, ``"net-x2-nf"``: the same
        fine-tuned on noise-free nearest-neighbour inputs, Table 3.6; ``"pdnet-x4"``: PD-Net,
        the ×4 Net + NLHuber_7-L2 trained end to end,
        :mod:`thesislib.depth.pdnet`; ``"pdnet-x4-ft"``: the same from the stronger ``"net-x4-ft"``,
        ``"pdnet-x4-ft-k30"`` with the thesis's K = 30 iterations; ``"net-x4-ft2"``: ``"net-x4-ft"``
        trained 20 more epochs with a cosine-decayed rate; ``"net-x4-ft3"``: ``"net-x4-ft2"`` trained on
        the thesis's 750 renders, ``"pdnet-x4-ft3"`` the PD-Net (K = 10) from it, ``"pdnet-x4-ft4"`` that trained
        24 epochs longer (the best unguided PD-Net); ``"net-x8"``:
        ``"net-x4-ft3"`` grown to ×8 and fine-tuned, ``"net-x16"`` that grown to ×16
        (Table 3.7's ×8, ×16 columns), ``"pdnet-x8"``, ``"pdnet-x16"`` the PD-Nets (K = 10) from them; ``"guided-x4"``: Guided Inverse Net(3), the ×4 Net with a
        guidance network (:mod:`thesislib.depth.guided`, needs ``guide=`` in
        :func:`super_resolve`); ``"pdnet-guided-x4"``: PD-Net*, guided-x4 +
        NLHuber_7-L2 with weights from the network and the guide, needs ``guide=``; cards in
        ``data/weights/<name>.md``).
    root : path-like, optional
        Data folder (see :func:`thesislib.data.data_dir`).

    Returns
    -------
    torch.nn.Module

    Raises
    ------
    ValueError
        If ``name`` is unknown (the known names are listed).
    thesislib.data.MissingDataError, thesislib.data.CorruptDataError
        If the file is missing or its checksum differs from the manifest.

    Thesis: §3.4.1 (MSRCNN(5, d, r)), §3.4.2 (Huber loss), Table 3.7 (Net)
    """
    from thesislib import data
    if name not in PRETRAINED:
        raise ValueError(f"pretrained: unknown name {name!r}; known: {sorted(PRETRAINED)}")
    return load_model(data.verify(PRETRAINED[name], root=root))
