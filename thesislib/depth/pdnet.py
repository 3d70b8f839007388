r"""PD-Net: MSRCNN(5, d, r) with NLHuber\ :sub:`7`-L2 unrolled on top (thesis §3.4.4, Table 3.5).

The network gives the estimate :math:`f_d` (its residual output) and, from its last feature
map, one edge feature per half-plane neighbour, :math:`f_r` (24 for n = 7).  The weights are
the exponentials of Eq. (3.31), :math:`w_k = \exp(-|f_{r,k}|/\sigma_c) \in (0, 1]`, and K
primal–dual iterations of NLHuber\ :sub:`7`-L2 refine :math:`f_d`
(:class:`thesislib.variational.unrolled.UnrolledPrimalDual`).

Weights.  The original code (griegler/primal-dual-networks) normalises the weights over the
edges (a softmax) and uses them as the radius of the dual ball.  Here :math:`W` sits inside
the operator :math:`K = W\nabla_{\mathcal N}` and the step sizes are checked for all
:math:`W \in [0, 1]`; normalised weights (:math:`\approx 1/24`) would shrink :math:`\|K\|`
about 24 times below the bound the steps are set for, and K = 10–30 iterations would hardly
move :math:`f_d`.  So the weights are not normalised: the weight head is initialised to zero,
an untrained PD-Net has :math:`W = 1`, and it is exactly the Net + NLHuber\ :sub:`7`-L2
post-processing of Table 3.3 (``Net+PD``), from which the Table 3.5 strategies start.
But at :math:`f_r = 0` autograd takes :math:`\partial|f_r|/\partial f_r = 0`, so a head that
starts at exactly zero gets no gradient and never trains: the shipped ``pdnet-x4`` (head at
zero) has :math:`W = 1`, its "Both" trained the network and :math:`\lambda, \sigma, \tau,
\theta` only.  ``head_bias`` > 0 (the guided PD-Net\ :sup:`*` uses 1e-3) starts the head at
:math:`f_r = b_0`, :math:`W = e^{-b_0/\sigma_c}`, and lets it learn.

Defaults are the original code's (``nlhuber_l2-l.lua``) where they fit our units:
:math:`\lambda = 5\cdot10^{-5}`, :math:`\varepsilon = 0.01`, :math:`\sigma = 1/16`,
:math:`\theta = 1`, 24 half-plane neighbours, K = 30 (the thesis).  The original's
:math:`\tau = 1/2` gives :math:`\sigma\tau\|\nabla_{\mathcal N}\|^2 \approx 1.9 > 1` with the
bound :math:`\|\nabla_{\mathcal N}\|^2 \le 61.5` for n = 7, which the layer rejects; the
default here keeps :math:`\sigma = 1/16` and takes :math:`\tau = 0.99/(\sigma L^2)`.  The
shipped PD-Net uses the post-processing hyper-parameters found on the validation set
(:func:`run_table_3_3`) instead, in the network units :math:`x = (d - 145)/25`.

Training strategies (Table 3.5): ``"net"`` (Net only: the network, weight head included),
``"var"`` (Var only: :math:`\lambda, \sigma, \tau, \theta`), ``"both"``.

``python -m thesislib.depth.pdnet`` runs Table 3.3 (``table-3-3``), trains a strategy
(``train``), evaluates the runs on Tables 3.5–3.7 (``table-3-5``) and exports the selected
model (``export``).
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import torch
from torch import nn

from thesislib.atomic import save_torch, write_json
from thesislib.depth.networks import MSRCNN, bicubic
from thesislib.variational.nonlocal_grad import half_plane_offsets, nonlocal_weights
from thesislib.variational.unrolled import UnrolledPrimalDual

__all__ = ["PDNet", "STRATEGIES", "set_training_strategy", "TABLE_3_3_MODELS", "postprocess_grid",
           "postprocess_layer", "run_table_3_3", "THESIS_TABLE_3_3", "THESIS_TABLE_3_5",
           "TRAIN_DEFAULTS", "load_train_config",
           "build_pdnet", "starts_from_pdnet", "validate_pdnet", "train_pdnet", "load_pdnet",
           "run_table_3_5",
           "export_pdnet", "write_pdnet_card", "main"]

#: The strategies of Table 3.5.
STRATEGIES = ("net", "var", "both")


class PDNet(nn.Module):
    r"""MSRCNN + NLHuber\ :sub:`n`-L2 with K unrolled primal–dual iterations (PD-Net).

    .. math:: u = \mathcal P^{(K)}\big(f_d(s);\, W(f_r(s)), \lambda, \sigma, \tau, \theta\big),
              \qquad w_k = \exp(-|f_{r,k}|/\sigma_c)

    Parameters
    ----------
    net : MSRCNN, optional
        The trunk (default ``MSRCNN(5, "d", residual=True, factor=factor)``), e.g. the shipped,
        pre-trained Net.
    factor : int
        Up-sampling factor (when ``net`` is built here).
    n_iter : int
        Unrolled iterations K (30 in the thesis).
    lam, eps, sigma, tau, theta : float
        Initial variational parameters (see the module docstring for ``tau``).
    n : int
        Neighbourhood extent (7: 24 edges).
    sigma_c : float
        :math:`\sigma_c` of Eq. (3.31) on the weight head's output.
    head_bias : float
        Initial bias :math:`b_0 \ge 0` of the weight head (kernel at zero); 0 gives Net+PD
        exactly but a head that never trains (see the module docstring).

    Raises
    ------
    ValueError
        As :class:`~thesislib.variational.unrolled.UnrolledPrimalDual`.
    TypeError
        If ``net`` has no ``features``/``head`` (a step-wise network of
        :mod:`thesislib.depth.networks`).

    Thesis: §3.4.4, Table 3.5; §3.3.2, Eq. (3.31), (3.46)
    """

    def __init__(self, net: nn.Module | None = None, *, factor: int = 4, n_iter: int = 30,
                 lam: float = 5e-5, eps: float = 0.01, sigma: float = 1.0 / 16.0,
                 tau: float | None = None, theta: float = 1.0, n: int = 7,
                 sigma_c: float = 1.0, head_bias: float = 0.0) -> None:
        super().__init__()
        self.net = MSRCNN(5, "d", residual=True, factor=factor) if net is None else net
        if not (hasattr(self.net, "features") and hasattr(self.net, "head")):
            raise TypeError(f"PDNet: net must expose features() and head (MSRCNN/MSNET), got "
                            f"{type(self.net).__name__}")
        width = self.net.head.in_channels
        self.n = n
        self.variational = UnrolledPrimalDual("nlhuber", n_iter, lam=lam, eps=eps, sigma=sigma,
                                              tau=tau, theta=theta, n=n)
        self.weight_head = nn.Conv2d(width, len(half_plane_offsets(n)), 3, padding=1)
        if not sigma_c > 0:
            raise ValueError(f"PDNet: sigma_c must be > 0, got {sigma_c!r}")
        if not (isinstance(head_bias, (int, float)) and head_bias >= 0):
            raise ValueError(f"PDNet: head_bias must be a number >= 0, got {head_bias!r}")
        nn.init.zeros_(self.weight_head.weight)
        nn.init.constant_(self.weight_head.bias, float(head_bias))
        self.sigma_c = float(sigma_c)
        self.factor = self.net.factor
        if hasattr(self.net, "scaling"):  # the units of a loaded network (super_resolve)
            self.scaling = self.net.scaling

    #: PD-Net takes no guidance image (``super_resolve(..., guide=...)`` raises).
    takes_guide = False

    def estimate(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        r"""The network's estimate :math:`f_d` ``(B, 1, fh, fw)`` and weights :math:`W` ``(B, |N|, fh, fw)``.

        .. math:: f_d = \text{Net}(s), \qquad W = \exp(-|f_r|/\sigma_c) \in (0, 1]

        Thesis: §3.3.2, Eq. (3.31)
        """
        net = self.net
        z, m = net._split(x)  # the trunk once: the same f_d as net(x), and its features
        h = net._trunk(z)
        fd = net._out(z, net.head(h))
        if m is not None:
            fd = fd + bicubic(m, net.factor)
        w = nonlocal_weights(self.weight_head(h), self.n, sigma_c=self.sigma_c, normalize=False)
        return fd, w

    def forward(self, x: torch.Tensor, *, n_iter: int | None = None) -> torch.Tensor:
        r"""Super-resolve ``x`` ``(B, 1, h, w)`` to ``(B, 1, f h, f w)``.

        .. math:: u = \mathcal P^{(K)}(f_d; W)

        Thesis: §3.4.4
        """
        fd, w = self.estimate(x)
        return self.variational(fd, w.to(fd.dtype), n_iter=n_iter)


def set_training_strategy(model: PDNet, strategy: str) -> list[nn.Parameter]:
    r"""Select the parameters that train (Table 3.5) and freeze the others.

    .. math:: \Theta_{\text{train}} = \begin{cases} \Theta_n & \text{Net only} \\
              \{\lambda, \sigma, \tau, \theta\} & \text{Var only} \\
              \Theta_n \cup \{\lambda, \sigma, \tau, \theta\} & \text{Both} \end{cases}

    Parameters
    ----------
    model : PDNet
        The model.
    strategy : {"net", "var", "both"}
        Net only, Var only, Both.

    Returns
    -------
    list of nn.Parameter
        The trainable parameters (give them to the optimizer); the others get
        ``requires_grad = False``.

    Raises
    ------
    ValueError
        If ``strategy`` is unknown.
    TypeError
        If ``model`` is not a :class:`PDNet`.

    Thesis: §3.4.4, Table 3.5 (training strategies)
    """
    if not isinstance(model, PDNet):
        raise TypeError(f"set_training_strategy: model must be a PDNet, got "
                        f"{type(model).__name__}")
    if strategy not in STRATEGIES:
        raise ValueError(f"set_training_strategy: strategy must be one of {STRATEGIES}, got "
                         f"{strategy!r}")
    net = list(model.net.parameters()) + list(model.weight_head.parameters())
    var = list(model.variational.parameters())
    train = {"net": net, "var": var, "both": net + var}[strategy]
    ids = {id(p) for p in train}
    for p in model.parameters():
        p.requires_grad_(id(p) in ids)
    return train


# ------------------------------------------------------------------------------------------
# Table 3.3: the shipped Net + variational post-processing (no training of the network)
# ------------------------------------------------------------------------------------------
#: Table 3.3's rows (label -> model of :data:`thesislib.variational.unrolled.MODELS`, n).
TABLE_3_3_MODELS: dict[str, tuple[str, int | None]] = {
    "NLHuber7-L2": ("nlhuber", 7), "TV-L2": ("tv", None), "Huber-L2": ("huber", None),
    "TGV-L2": ("tgv", None), "NLTV3-L2": ("nltv", 3), "NLTV7-L2": ("nltv", 7),
}


#: Table 3.3 of the thesis (×4, Net + post-processing) for our rows: ``{row: {"val"|"test":
#: {"MAE"|"OL>1": (K=10, 20, 30, 100)}}}``.  OCR repairs: highlighted cells lost digits —
#: TV-L2 val MAE K=100 "OIS" is unreadable (NaN); NLHuber7-L2 test MAE "[0:82500:81970:812]" →
#: 0.825, 0.819, 0.812 and test OL>1 "[21418W20:9451" → 21.418, 20.945 (the text quotes 20.945 at
#: K = 30), val MAE "[0:864M0:862]" → 0.864, 0.862 and val OL>1 "[I91228WI8I99T" → 19.228,
#: 18.991 (read digit by digit; doubtful).
THESIS_TABLE_3_3 = {
    "TV-L2": {"val": {"MAE": (0.910, 0.886, 0.869, math.nan),
                      "OL>1": (21.717, 20.532, 19.776, 18.832)},
              "test": {"MAE": (0.867, 0.848, 0.841, 0.816),
                       "OL>1": (24.395, 23.180, 22.642, 21.007)}},
    "NLTV3-L2": {"val": {"MAE": (0.880, 0.873, 0.866, 0.854),
                         "OL>1": (20.249, 19.836, 19.435, 18.826)},
                 "test": {"MAE": (0.847, 0.842, 0.832, 0.815),
                          "OL>1": (23.117, 22.665, 22.004, 20.862)}},
    "Huber-L2": {"val": {"MAE": (0.910, 0.875, 0.876, 0.865),
                         "OL>1": (21.717, 20.031, 20.063, 19.491)},
                 "test": {"MAE": (0.867, 0.846, 0.841, 0.828),
                          "OL>1": (24.395, 22.997, 22.752, 21.897)}},
    "NLHuber7-L2": {"val": {"MAE": (0.910, 0.864, 0.862, 0.856),
                            "OL>1": (21.712, 19.228, 18.991, 18.659)},
                    "test": {"MAE": (0.867, 0.825, 0.819, 0.812),
                             "OL>1": (24.394, 21.418, 20.945, 20.528)}},
    "TGV-L2": {"val": {"MAE": (0.909, 0.906, 0.898, 0.884),
                       "OL>1": (21.638, 21.443, 21.025, 20.451)},
               "test": {"MAE": (0.866, 0.863, 0.858, 0.852),
                        "OL>1": (24.327, 24.165, 23.791, 23.336)}},
}

#: Table 3.5 of the thesis (×4, NLHuber7-L2, K = 30): ``{row: {"val"|"test": {column: v}}}``.
THESIS_TABLE_3_5 = {
    row: {"val": dict(zip(("RMSE", "MAE", "OL>1", "OL>5", "OL>10"), v[0::2])),
          "test": dict(zip(("RMSE", "MAE", "OL>1", "OL>5", "OL>10"), v[1::2]))}
    for row, v in {
        "Net only": (3.295, 2.038, 0.833, 0.793, 17.873, 20.168, 1.303, 0.995, 0.609, 0.432),
        "Var only": (3.237, 2.046, 0.864, 0.824, 19.241, 21.483, 1.474, 1.129, 0.613, 0.429),
        "Both": (3.234, 2.050, 0.819, 0.768, 18.194, 18.574, 1.195, 0.975, 0.585, 0.437),
    }.items()}


def _padded_net_output(net: nn.Module, lr: np.ndarray, factor: int):
    """The network's output in its units on the mirror-padded input, as in ``super_resolve``.

    Returns ``(y, crop, a, b)``: ``y`` ``(1, 1, fH, fW)`` float32, the output crop in pixels,
    and the input mapping; :func:`_finish` turns a post-processed ``y`` into disparities.
    """
    from .inference import input_mapping
    from .networks import receptive_field
    s = np.asarray(lr, dtype=np.float64)
    scaling = net.scaling
    a, b = input_mapping(s, scaling, "auto")
    pad = min(receptive_field(net), min(s.shape) - 1)
    x = scaling.to_net(np.pad(a * s + b, pad, mode="symmetric"))
    with torch.no_grad():
        y = net(torch.from_numpy(np.ascontiguousarray(x)[None, None]).float())
    return y, pad * factor, a, b


def _finish(u: torch.Tensor, crop: int, a: float, b: float, scaling) -> np.ndarray:
    y = u[0, 0].double().numpy()
    y = y[crop:y.shape[0] - crop, crop:y.shape[1] - crop]
    return (scaling.from_net(y) - b) / a


def postprocess_grid(model: str, grid: dict | None = None) -> list[dict]:
    r"""The hyper-parameter settings searched for one model of Table 3.3.

    .. math:: \Lambda \times R \,(\times E), \qquad \tau = \frac{\sqrt s}{L\sqrt r},\;
              \sigma = \frac{\sqrt s\sqrt r}{L},\; s = 0.99

    :math:`\lambda` from a per-model list, the step ratio :math:`r = \sigma/\tau` (with
    :math:`\sigma\tau L^2 = 0.99`) and, for the Huber models, :math:`\varepsilon` (network
    units, 1 unit = 25 px of disparity).  The non-local models (W = 1, |N| edges) regularise
    about |N| times more strongly, hence their larger :math:`\lambda`.

    Parameters
    ----------
    model : str
        One of :data:`thesislib.variational.unrolled.MODELS`.
    grid : dict, optional
        Overrides: ``{"lam": [...], "ratio": [...], "eps": [...]}``.

    Returns
    -------
    list of dict
        ``{"lam", "ratio"[, "eps"]}`` per setting.

    Raises
    ------
    ValueError
        For an unknown model.

    Thesis: §3.4.3 (hyper-parameters set on a subset of the validation set)
    """
    from thesislib.variational.unrolled import MODELS
    if model not in MODELS:
        raise ValueError(f"postprocess_grid: model must be one of {MODELS}, got {model!r}")
    g = {"lam": ([100.0, 200.0, 400.0] if model in ("nltv", "nlhuber")
                 else [1.0, 2.0, 3.0, 5.0, 10.0]),
         "ratio": [30.0, 100.0], "eps": [0.01, 0.04] if model in ("huber", "nlhuber") else [None]}
    g.update(grid or {})
    return [{"lam": float(lam), "ratio": float(r), **({} if e is None else {"eps": float(e)})}
            for lam in g["lam"] for r in g["ratio"] for e in g["eps"]]


def postprocess_layer(model: str, n: int | None, setting: dict, n_iter: int = 30):
    r"""The unrolled layer of one Table 3.3 setting (:func:`postprocess_grid`), W = 1.

    .. math:: \mathcal P^{(K)}(f_d; \lambda, \sigma, \tau), \qquad
              \sigma\tau L^2 = 0.99,\; \sigma/\tau = r

    Parameters
    ----------
    model : str
        Variational model.
    n : int or None
        Neighbourhood of the non-local models.
    setting : dict
        ``lam``, ``ratio`` and (Huber) ``eps``.
    n_iter : int
        K.

    Returns
    -------
    UnrolledPrimalDual

    Thesis: §3.4.3, Eq. (3.43)–(3.47)
    """
    from thesislib.convex.algorithms import primal_dual_step_sizes
    from thesislib.variational.nonlocal_grad import nonlocal_grad_norm_sq_bound
    if model in ("nltv", "nlhuber"):
        L2 = nonlocal_grad_norm_sq_bound(n)
    else:
        L2 = 8.0 if model != "tgv" else (math.sqrt(8.0) + 1.0) ** 2
    tau, sigma = primal_dual_step_sizes(math.sqrt(L2), ratio=setting["ratio"])
    kw = {"n": n} if n is not None else {}
    if "eps" in setting:
        kw["eps"] = setting["eps"]
    return UnrolledPrimalDual(model, n_iter, lam=setting["lam"], sigma=sigma, tau=tau, **kw)


def _val_inputs(cfg: dict):
    """The fixed validation inputs of a training config (the Net's own validation set)."""
    from .patches import load_maps
    from .train import _validation_set, load_config, resolve_files
    full = load_config(cfg)
    return _validation_set(full, load_maps(resolve_files(full["val"])))


def run_table_3_3(config, out_json, *, rows=None, progress: bool = True) -> dict:
    r"""Table 3.3: the shipped Net's estimates post-processed by K unrolled iterations.

    .. math:: \hat t_{m,K} = \mathcal P_m^{(K)}\big(f_d(s); \theta^\star_{m,K}\big), \qquad
              \theta^\star_{m,K} = \arg\min_{\theta \in \Theta_m}
              \mathrm{MAE}_\text{val}\big(\mathcal P_m^{(K)}(f_d; \theta)\big)

    For every model m and every K the setting with the lowest validation MAE (the metric the
    Net was selected by) is kept; one run of :math:`\max K` iterations scores every K of a
    setting (:meth:`~thesislib.variational.unrolled.UnrolledPrimalDual.trajectory`).  Then
    the selected settings are run on the noisy Middlebury ×4 inputs (Art, Books, Moebius).
    The variational models work on the network output in its units, on the mirror-padded
    map, as :func:`thesislib.depth.inference.super_resolve` would.

    Parameters
    ----------
    config : path-like or dict
        ``weights`` (a :data:`~thesislib.depth.inference.PRETRAINED` name), ``val_config``
        (the training config whose validation set is used), ``val_size``, ``ks``, ``rows``
        (labels of :data:`TABLE_3_3_MODELS`), optional ``grid`` overrides per model.
    out_json : path-like
        Results, rewritten atomically after every row; finished rows are skipped on restart.
    rows : list of str, optional
        Override ``rows``.
    progress : bool
        Print one line per setting.

    Returns
    -------
    dict

    Thesis: §3.4.3, Table 3.3
    """
    import copy
    import json
    import time
    from pathlib import Path

    import yaml
    from thesislib import data

    from .inference import pretrained
    from .metrics import evaluate, mean_metrics
    cfg = copy.deepcopy(config) if isinstance(config, dict) else yaml.safe_load(
        Path(config).read_text())
    net = pretrained(cfg.get("weights", "net-x4"))
    sc, f = net.scaling, net.factor
    ks = [int(k) for k in cfg.get("ks", [10, 20, 30, 100])]
    rows = list(rows or cfg.get("rows", list(TABLE_3_3_MODELS)))
    out_json = Path(out_json)
    res = json.loads(out_json.read_text()) if out_json.is_file() else {}
    vcfg = yaml.safe_load(Path(cfg["val_config"]).read_text())
    vcfg["val_size"] = int(cfg.get("val_size", 256))
    val = _val_inputs(vcfg)
    val_out = [_padded_net_output(net, s, f) for s, _, _ in val]
    test = data.noisy_middlebury()
    test_out = [_padded_net_output(net, s.inputs[f], f) for s in test]

    def score_val(us):
        return mean_metrics([evaluate(_finish(u, c, a, b, sc), t, m)
                             for u, (_, c, a, b), (_, t, m) in zip(us, val_out, val)])

    def score_test(us):
        scenes = {s.name.split("/")[-1]: evaluate(_finish(u, c, a, b, sc), s.target, s.valid)
                  for u, (_, c, a, b), s in zip(us, test_out, test)}
        return {"scenes": scenes, "mean": mean_metrics(scenes.values())}

    res.setdefault("rows", {})
    res.update({"weights": cfg.get("weights", "net-x4"), "factor": f, "ks": ks,
                "val": {"maps": len(val), "size": vcfg["val_size"], "config": cfg["val_config"]},
                "selection": "lowest validation MAE per model and K",
                "net": {"val": score_val([y for y, *_ in val_out]),
                        "test": score_test([y for y, *_ in test_out])}})
    for label in rows:
        if label in res["rows"]:
            continue
        model, n = TABLE_3_3_MODELS[label]
        t0 = time.time()
        search = []
        for setting in postprocess_grid(model, (cfg.get("grid") or {}).get(label)):
            layer = postprocess_layer(model, n, setting)
            with torch.no_grad():
                tr = [layer.trajectory(y, ks=ks) for y, *_ in val_out]
            per_k = {k: score_val([d[k] for d in tr]) for k in ks}
            search.append({"setting": setting, "val": per_k})
            if progress:
                print(label, setting, {k: round(v["MAE"], 4) for k, v in per_k.items()},
                      flush=True)
        best = {k: min(search, key=lambda r: r["val"][k]["MAE"]) for k in ks}
        row = {"model": model, "n": n, "K": {}, "grid": [
            {"setting": r["setting"], "val_MAE": {str(k): v["MAE"] for k, v in r["val"].items()}}
            for r in search]}
        groups: dict = {}
        for k in ks:
            groups.setdefault(json.dumps(best[k]["setting"], sort_keys=True), []).append(k)
        for key, kk in groups.items():
            setting = json.loads(key)
            layer = postprocess_layer(model, n, setting)
            with torch.no_grad():
                tr = [layer.trajectory(y, ks=kk) for y, *_ in test_out]
            for k in kk:
                row["K"][str(k)] = {"setting": setting, "val": best[k]["val"][k],
                                    "test": score_test([d[k] for d in tr])}
        row["K"] = {str(k): row["K"][str(k)] for k in ks}
        row["seconds"] = round(time.time() - t0, 1)
        res["rows"][label] = row
        write_json(out_json, res)
        if progress:
            print(label, "test MAE", {k: round(v["test"]["mean"]["MAE"], 4)
                                      for k, v in row["K"].items()}, f"{row['seconds']} s",
                  flush=True)
    write_json(out_json, res)
    return res


# ------------------------------------------------------------------------------------------
# Table 3.5: training PD-Net (Net only / Var only / Both), starting from the shipped Net
# ------------------------------------------------------------------------------------------
#: Keys of a PD-Net training config (defaults; data and degradations come from ``base``).
TRAIN_DEFAULTS: dict = {
    "base": "thesislib/depth/configs/net-x4.yaml",  # training config of the Net: data, loss
    "init": "net-x4",                 # shipped weights (PRETRAINED name) or a checkpoint path
    "strategy": "both",
    "n_iter": 10,
    "variational": {"lam": 200.0, "eps": 0.01, "ratio": 100.0, "theta": 1.0},
    "sigma_c": 1.0,
    "head_bias": 0.0,                 # > 0 lets the weight head train (see PDNet)
    "lr_net": 1e-4,
    "lr_head": 1e-3,
    "lr_var": 1e-2,
    "lr_schedule": None,              # e.g. {"name": "cosine", "epochs": 12, "min_factor": 0.1}
    "batch_size": 8,
    "epochs": 10,
    "patches_per_map": 4,
    "patch_size": 128,
    "val_size": 256,
    "seed": 0,
    "threads": 1,
    "out_dir": None,
}


def load_train_config(path_or_dict) -> dict:
    r"""Read a PD-Net training config and fill in :data:`TRAIN_DEFAULTS` and its ``base``.

    .. math:: \text{cfg} = \text{TRAIN\_DEFAULTS} \oplus \text{file}, \qquad
              (\text{train}, \text{val}, \text{loss}, \text{degradations}) \leftarrow \text{base}

    Parameters
    ----------
    path_or_dict : path-like or dict

    Returns
    -------
    dict
        The config, with ``train_cfg`` the Net's full training config (data lists,
        degradations, loss, scaling) with ``patch_size``/``val_size``/``seed`` replaced.

    Raises
    ------
    ValueError
        For an unknown key or strategy, a missing ``out_dir``, ``n_iter < 1`` or a
        non-positive learning rate.

    Thesis: §3.4.4 (Experimental set-up)
    """
    import copy
    from pathlib import Path

    import yaml

    from .train import load_config, lr_factor
    user = copy.deepcopy(path_or_dict) if isinstance(path_or_dict, dict) else \
        yaml.safe_load(Path(path_or_dict).read_text())
    if not isinstance(user, dict):
        raise ValueError(f"load_train_config: the config must be a mapping, got "
                         f"{type(user).__name__}")
    unknown = set(user) - set(TRAIN_DEFAULTS)
    if unknown:
        raise ValueError(f"load_train_config: unknown key(s) {sorted(unknown)}; known: "
                         f"{sorted(TRAIN_DEFAULTS)}")
    cfg = copy.deepcopy(TRAIN_DEFAULTS)
    cfg.update(user)
    if cfg["strategy"] not in STRATEGIES:
        raise ValueError(f"load_train_config: strategy must be one of {STRATEGIES}, got "
                         f"{cfg['strategy']!r}")
    if not cfg["out_dir"]:
        raise ValueError("load_train_config: 'out_dir' is required")
    n_iter = cfg["n_iter"]
    if isinstance(n_iter, bool) or not isinstance(n_iter, int) or n_iter < 1:
        raise ValueError(f"load_train_config: n_iter (K) must be an int >= 1, got {n_iter!r}")
    for key in ("lr_net", "lr_head", "lr_var"):
        if not (isinstance(cfg[key], (int, float)) and cfg[key] > 0):
            raise ValueError(f"load_train_config: {key} must be > 0, got {cfg[key]!r}")
    lr_factor(cfg["lr_schedule"], 0)  # validates the schedule
    base = cfg["base"]
    if not isinstance(base, dict):
        bp = Path(base)
        if not bp.is_file() and not bp.is_absolute():  # relative to the repository root
            bp = Path(__file__).resolve().parents[2] / bp
        if not bp.is_file():
            raise ValueError(f"load_train_config: base config {base!r} does not exist")
        base = yaml.safe_load(bp.read_text())
    base = dict(base)
    base.update({k: cfg[k] for k in ("patch_size", "val_size", "seed", "batch_size",
                                     "patches_per_map", "threads")})
    base["out_dir"] = cfg["out_dir"]
    cfg["train_cfg"] = load_config(base)
    return cfg


def build_pdnet(cfg: dict) -> "PDNet":
    r"""The PD-Net of a training config: the ``init`` Net + NLHuber\ :sub:`7` with W = 1.

    .. math:: \sigma\tau L^2 = 0.99, \quad \sigma/\tau = r, \quad \text{weight head} = 0

    When ``init`` is itself a trained PD-Net (a shipped name such as ``"pdnet-x4-ft3"`` or a
    PD-Net checkpoint), training continues from it as it is: its Net, weight head and learned
    :math:`\lambda, \sigma, \tau, \theta` (``variational`` and ``head_bias`` are not used).

    Parameters
    ----------
    cfg : dict
        From :func:`load_train_config`.

    Returns
    -------
    PDNet
        With the Net's ``scaling`` and ``factor``.

    Raises
    ------
    ValueError
        If a PD-Net ``init`` has another K (``n_iter``) or ``sigma_c`` than the config.

    Thesis: §3.4.4 (the pre-trained MSRCNN(5,d,r) combined with NLHuber_7-L2)
    """
    net = _init_model(cfg["init"])
    if isinstance(net, PDNet):
        return _continue_pdnet(net, cfg)
    v = dict(cfg["variational"])
    layer = postprocess_layer("nlhuber", 7, v, cfg["n_iter"])
    p = layer.params()
    p = SimpleNamespace(**{k: v.detach() for k, v in vars(p).items()})
    model = PDNet(net, n_iter=cfg["n_iter"], lam=float(p.lam), eps=layer.eps,
                  sigma=float(p.sigma), tau=float(p.tau), theta=float(v.get("theta", 1.0)),
                  n=7, sigma_c=float(cfg["sigma_c"]), head_bias=cfg["head_bias"])
    model.scaling = net.scaling
    return model


def starts_from_pdnet(init: str) -> bool:
    r"""Whether a training config's ``init`` (a shipped name or a checkpoint) is a trained PD-Net.

    .. math:: \text{init} \mapsto [\text{spec}(\text{init}) = \text{PDNet}]

    Parameters
    ----------
    init : str
        A :data:`~thesislib.depth.inference.PRETRAINED` name or a checkpoint path.

    Returns
    -------
    bool
        True when training continues from that PD-Net (:func:`build_pdnet`).

    Thesis: §3.4.4
    """
    return isinstance(_init_model(init), PDNet)


def _init_model(init: str):
    """The model an ``init`` names: a shipped name or a checkpoint path (eval mode)."""
    from pathlib import Path

    from .inference import PRETRAINED, load_model, pretrained
    return pretrained(init) if init in PRETRAINED else load_model(Path(init))


def _continue_pdnet(model: "PDNet", cfg: dict) -> "PDNet":
    """A trained PD-Net as the start of another training run (its K and sigma_c must match)."""
    spec = model.spec
    for key, want in (("n_iter", cfg["n_iter"]), ("sigma_c", float(cfg["sigma_c"]))):
        if type(want)(spec[key]) != want:
            raise ValueError(f"build_pdnet: init {cfg['init']!r} is a PD-Net with {key} = "
                             f"{spec[key]!r}, the config asks for {want!r}; set {key} to "
                             f"{spec[key]!r} or start from a Net")
    model.net.spec = dict(spec["net"])
    return model.train()


def _pdnet_spec(cfg: dict, net_spec: dict) -> dict:
    return {"name": "PDNet", "net": dict(net_spec), "n_iter": cfg["n_iter"], "n": 7,
            "sigma_c": float(cfg["sigma_c"]), "factor": net_spec["factor"],
            "strategy": cfg["strategy"]}


def validate_pdnet(model, valset, factor: int) -> dict:
    r"""Mean validation metrics of a model through :func:`~thesislib.depth.inference.super_resolve`.

    .. math:: \bar m = \frac1M \sum_j m\big(\hat t(s_j), t_j\big) \text{ over } V_j

    Parameters
    ----------
    model : torch.nn.Module
        A PD-Net (or a Net) with ``scaling``.
    valset : list of (s, t, valid)
        From :func:`thesislib.depth.train._validation_set`.
    factor : int

    Returns
    -------
    dict

    Thesis: §3.4.1 (model selection on the validation set)
    """
    from .inference import super_resolve
    from .metrics import evaluate, mean_metrics
    return mean_metrics([evaluate(super_resolve(model, s, factor), t, m) for s, t, m in valset])


def train_pdnet(config, *, resume: bool = True, progress: bool = True,
                stop_after_epoch: int | None = None) -> dict:
    r"""Fine-tune PD-Net with one strategy of Table 3.5; resumable, atomic checkpoints.

    .. math:: \Theta_\text{train}^{e+1} = \mathrm{Adam}\Big(\Theta_\text{train}^{e};\,
              \nabla \tfrac1B\textstyle\sum_b L_\epsilon\big(\mathcal P^{(K)}(f_d(s_b);
              W(f_r(s_b)), \lambda, \sigma, \tau, \theta), t_b\big)\Big)

    Patches, degradations, loss and validation maps are the Net's (``base``); the three
    parameter groups (network, weight head, variational) have their own learning rates
    (``lr_net``, ``lr_head``, ``lr_var``; the variational parameters are logarithms), each times
    the epoch's ``lr_schedule`` factor (:func:`thesislib.depth.train.lr_factor`).  After
    every epoch the validation MAE (through ``super_resolve``) selects ``best.pt``; epoch 0
    (the untrained PD-Net = Net + PD) is validated first.  Files as
    :mod:`thesislib.depth.train`: ``last.pt``, ``best.pt``, ``history.json`` (atomic).

    Parameters
    ----------
    config : path-like or dict
        See :func:`load_train_config`.
    resume : bool
        Continue from ``out_dir/last.pt``.
    progress : bool
        Print one line per epoch.
    stop_after_epoch : int, optional
        Stop after this (1-based) epoch, as if killed there; a later call with the same
        config resumes from it (``--stop-after-epoch``: one process per few epochs).

    Returns
    -------
    dict
        ``history``, ``best_epoch``, ``best``, ``out_dir``.

    Raises
    ------
    ValueError
        As :func:`load_train_config`; if ``last.pt`` was written by another config.

    Thesis: §3.4.4, Table 3.5
    """
    import json
    import os
    import time
    from pathlib import Path

    from .patches import DepthScaling, load_maps, make_patches
    from .train import _validation_set, loss_fn, resolve_files, set_epoch_lr
    cfg = load_train_config(config)
    tc = cfg["train_cfg"]
    torch.set_num_threads(int(cfg["threads"]))
    out = Path(os.path.expandvars(str(cfg["out_dir"])))
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(int(cfg["seed"]))
    model = build_pdnet(cfg)
    scaling: DepthScaling = model.scaling
    net_spec = dict(model.net.spec) if hasattr(model.net, "spec") else {"factor": model.factor}
    factor = model.factor
    set_training_strategy(model, cfg["strategy"])
    groups = []
    if cfg["strategy"] in ("net", "both"):
        groups += [{"params": list(model.net.parameters()), "lr": float(cfg["lr_net"])},
                   {"params": list(model.weight_head.parameters()), "lr": float(cfg["lr_head"])}]
    if cfg["strategy"] in ("var", "both"):
        groups += [{"params": list(model.variational.parameters()), "lr": float(cfg["lr_var"])}]
    opt = torch.optim.Adam(groups, betas=(0.9, 0.999))
    base_lrs = [g["lr"] for g in opt.param_groups]
    maps = load_maps(resolve_files(tc["train"]))
    valset = _validation_set(tc, load_maps(resolve_files(tc["val"])))
    fingerprint = json.dumps({k: v for k, v in cfg.items() if k not in ("out_dir", "threads",
                                                                          "epochs")
                              and not (k == "lr_schedule" and v is None)},
                             sort_keys=True, default=str)
    ck = out / "last.pt"
    history: list = []
    best = {"epoch": None, "metrics": None}
    start = 0
    spec = _pdnet_spec(cfg, net_spec)
    info = {"spec": spec, "scaling": scaling.to_dict(), "config": {k: v for k, v in cfg.items()
                                                                   if k != "train_cfg"}}

    def save_best(epoch, metrics):
        save_torch({"model": model.state_dict(), "epoch": epoch, "val": metrics, **info},
                   out / "best.pt")

    if resume and ck.is_file():
        state = torch.load(ck, map_location="cpu", weights_only=False)
        if state.get("fingerprint") != fingerprint:
            raise ValueError(f"train_pdnet: {ck} was written by another config; use another "
                             f"out_dir or resume=False")
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        history, best, start = state["history"], state["best"], int(state["epoch"])
    if start == 0 and not history:  # epoch 0: the untrained PD-Net (Net + PD)
        t0 = time.time()
        m0 = validate_pdnet(model, valset, factor)
        history.append({"epoch": 0, "train_loss": None, "steps": 0,
                        **{f"val_{k}": v for k, v in m0.items()},
                        "seconds": round(time.time() - t0, 2)})
        best = {"epoch": 0, "metrics": m0}
        save_best(0, m0)
        if progress:
            print(json.dumps(history[-1]), flush=True)
    b = int(cfg["batch_size"])
    n_patches = len(maps) * int(cfg["patches_per_map"])
    loss_name, eps = tc["loss"]["name"], float(tc["loss"].get("eps", 0.004))
    end = int(cfg["epochs"]) if stop_after_epoch is None else min(int(cfg["epochs"]),
                                                                  int(stop_after_epoch))
    for epoch in range(start, end):
        t0 = time.time()
        lr_e = set_epoch_lr(opt, base_lrs, cfg["lr_schedule"], epoch)
        g = torch.Generator().manual_seed(int(cfg["seed"]) * 1_000_003 + epoch)
        idx = torch.randperm(n_patches, generator=g).tolist()
        steps = len(idx) // b
        idx = idx[:steps * b]
        lr_np, hr_np, va_np = make_patches(
            maps, idx, epoch=epoch, seed=int(cfg["seed"]), factor=factor,
            per_map=int(cfg["patches_per_map"]), size=int(cfg["patch_size"]),
            degradations=tc["degradations"], quantize=bool(tc["quantize"]))
        x_all = torch.from_numpy(scaling.to_net(lr_np))
        t_all = torch.from_numpy(scaling.to_net(hr_np))
        v_all = torch.from_numpy(va_np)
        model.train()
        losses = []
        for s in range(steps):
            sl = slice(s * b, (s + 1) * b)
            opt.zero_grad(set_to_none=True)
            loss = loss_fn(loss_name, model(x_all[sl]), t_all[sl], v_all[sl], eps)
            loss.backward()
            opt.step()
            losses.append(loss.item())
        metrics = validate_pdnet(model, valset, factor)
        with torch.no_grad():
            p = model.variational.params()
        row = {"epoch": epoch + 1, "train_loss": float(np.mean(losses)), "steps": steps,
               "lr_factor": lr_e,
               **{f"val_{k}": v for k, v in metrics.items()},
               "lam": float(p.lam), "sigma": float(p.sigma), "tau": float(p.tau),
               "theta": float(p.theta), "step_condition": model.variational.step_condition(),
               "seconds": round(time.time() - t0, 2)}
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
    return {"history": history, "best_epoch": best["epoch"], "best": best["metrics"],
            "out_dir": str(out)}


def load_pdnet(path):
    r"""Load a PD-Net checkpoint or shipped PD-Net weights (eval mode).

    .. math:: \text{file} \mapsto \mathcal P^{(K)} \circ f_{\theta^\star}

    Parameters
    ----------
    path : path-like
        ``best.pt`` of :func:`train_pdnet` or ``data/weights/pdnet-x4.pt``.

    Returns
    -------
    PDNet
        With ``scaling`` and ``spec``.

    Raises
    ------
    ValueError
        If the file is not a PD-Net checkpoint.

    Thesis: §3.4.4
    """
    from .networks import build_network
    from .patches import DepthScaling
    state = torch.load(path, map_location="cpu", weights_only=False)
    spec = state.get("spec", {}) if isinstance(state, dict) else {}
    if spec.get("name") != "PDNet":
        raise ValueError(f"load_pdnet: {path} is not a PD-Net checkpoint (spec {spec!r})")
    ns = dict(spec["net"])
    name, factor = ns.pop("name"), ns.pop("factor")
    net = build_network(name, factor, **ns)
    model = PDNet(net, n_iter=int(spec["n_iter"]), n=int(spec["n"]),
                  sigma_c=float(spec["sigma_c"]), lam=1.0, sigma=0.1, tau=0.1)
    model.load_state_dict(state["model"])
    model.scaling = DepthScaling.from_dict(state["scaling"])
    model.net.scaling = model.scaling
    model.spec = dict(spec)
    return model.eval()


def _evaluate_model(model) -> dict:
    """Noisy (Table 3.7) and noise-free (Table 3.6) Middlebury at the model's factor."""
    from .experiments import NOISE_FREE_FACTORS, evaluate_noise_free, evaluate_noisy
    from .inference import super_resolve
    f = model.factor

    def est(lr, k):
        return super_resolve(model, lr, k)

    out = {"noisy": evaluate_noisy(est, (f,))[f]}
    if f in NOISE_FREE_FACTORS:  # Table 3.6 has x2 and x4 only
        out["noise_free"] = evaluate_noise_free(est, (f,))[f]
    return out


def run_table_3_5(configs, out_json, *, progress: bool = True) -> dict:
    r"""Table 3.5 (and the Net+PD / PD-Net rows of Tables 3.6–3.7) from finished runs.

    .. math:: \text{strategy} \mapsto \big(m_\text{val}(\Theta^\star), m_\text{test}(\Theta^\star)\big),
              \qquad \Theta^\star = \Theta_{e^\star}, \; e^\star = \arg\min_e \mathrm{MAE}_\text{val}

    For each config the selected checkpoint (``best.pt``) is evaluated on noisy Middlebury
    (Table 3.7's inputs) and on noise-free Middlebury (Table 3.6, nearest down-sampling);
    the untrained PD-Net of the first config (epoch 0: the Net + NLHuber\ :sub:`7`
    post-processing, ``Net+PD``) is evaluated the same way; when that config continues a
    trained PD-Net (:func:`starts_from_pdnet`), its epoch-0 row is that PD-Net, ``Start``.
    Rows are rewritten atomically; finished rows are skipped on restart.

    Parameters
    ----------
    configs : list of path-like
        Training configs (:func:`load_train_config`), one per strategy.
    out_json : path-like
    progress : bool

    Returns
    -------
    dict
        ``{"rows": {label: {"strategy", "val", "noisy", "noise_free", "best_epoch", "epochs",
        "steps", "seconds", "params"}}, "n_iter": K}``.

    Thesis: §3.4.4, Table 3.5; §3.4.5, Tables 3.6, 3.7
    """
    import json
    import os
    from pathlib import Path
    out_json = Path(out_json)
    res = json.loads(out_json.read_text()) if out_json.is_file() else {"rows": {}}
    labels = {"net": "Net only", "var": "Var only", "both": "Both"}
    for i, c in enumerate(configs):
        cfg = load_train_config(c)
        run = Path(os.path.expandvars(str(cfg["out_dir"])))
        hist = json.loads((run / "history.json").read_text())
        res["n_iter"] = cfg["n_iter"]
        todo = []
        start = "Start" if starts_from_pdnet(cfg["init"]) else "Net+PD"  # epoch 0's model
        if i == 0 and start not in res["rows"]:
            todo.append((start, build_pdnet(cfg).eval(), hist["history"][0], 0))
        label = labels[cfg["strategy"]]
        if label not in res["rows"]:
            best = hist["best"]
            todo.append((label, load_pdnet(run / "best.pt"), best["metrics"], best["epoch"]))
        for lab, model, val, epoch in todo:
            ev = _evaluate_model(model)
            with torch.no_grad():
                p = model.variational.params()
            h = hist["history"]
            h = h[:1] if lab == start else h  # the untrained PD-Net / the init: epoch 0 only
            res["rows"][lab] = {
                "strategy": None if lab == start else cfg["strategy"],
                "val": {k.removeprefix("val_"): v for k, v in val.items()
                        if k.startswith("val_")} or val,
                **ev, "best_epoch": epoch, "epochs": len(h) - 1,
                "steps": sum(r["steps"] for r in h), "seconds": round(sum(r["seconds"] for r in h), 1),
                "run": str(c), "params": {"lam": float(p.lam), "sigma": float(p.sigma),
                                          "tau": float(p.tau), "theta": float(p.theta),
                                          "step_condition": model.variational.step_condition()}}
            write_json(out_json, res)
            if progress:
                nf = ev.get("noise_free")  # x2, x4 only (Table 3.6)
                print(lab, "val MAE", round(res["rows"][lab]["val"]["MAE"], 4), "noisy MAE",
                      round(ev["noisy"]["mean"]["MAE"], 4), "noise-free MAE",
                      round(nf["mean"]["MAE"], 4) if nf else "-", flush=True)
    return res


def export_pdnet(run_dir, name: str = "pdnet-x4", out_dir=None) -> dict:
    r"""Write the selected PD-Net of a run as shipped weights (``data/weights/<name>.pt``).

    .. math:: \Theta^\star = \Theta_{e^\star}, \quad e^\star = \arg\min_e \mathrm{MAE}_\text{val}

    Parameters
    ----------
    run_dir : path-like
        ``out_dir`` of :func:`train_pdnet`.
    name : str
    out_dir : path-like, optional
        Default ``data/weights``.

    Returns
    -------
    dict
        ``path``, ``size``, ``sha256``, ``epoch``, ``val``.

    Thesis: §3.4.4 (model selection on the validation set)
    """
    from .experiments import export_weights  # the same file layout as the Net's weights
    return export_weights(run_dir, name, out_dir)


def write_pdnet_card(weights, table_json, out_md, *, command: str, notes: str = "") -> str:
    r"""The card of shipped PD-Net weights: command, seed, data, epochs, wall time, metrics.

    .. math:: \text{card} = (\text{command}, \text{seed}, \text{data}, e^\star,
              \text{wall time}, m_\text{val}, m_\text{test})

    Parameters
    ----------
    weights : path-like
        File written by :func:`export_pdnet`.
    table_json : path-like
        Output of :func:`run_table_3_5` (the rows of the shipped strategy, Net+PD).
    out_md : path-like
        The card (Markdown), written atomically.
    command : str
        The commands that produced the weights.
    notes : str
        What was reduced from the thesis and why.

    Returns
    -------
    str

    Thesis: §3.4.4, Tables 3.5–3.7
    """
    import json
    import os
    from pathlib import Path
    w = torch.load(weights, map_location="cpu", weights_only=False)
    tab = json.loads(Path(table_json).read_text())
    from .experiments import _card_training_lines, _finish_card, _schedule_text
    from .experiments import _metric_cells as fmt
    cfg, hist = w["config"], w["history"]
    cont = "Start" in tab["rows"]  # continued from a trained PD-Net (run_table_3_5)
    labels = {"net": "Net only", "var": "Var only", "both": "Both"}
    lines = [f"# {Path(weights).stem}: PD-Net (MSRCNN(5, d, r) + NLHuber_7-L2, K = "
             f"{w['spec']['n_iter']}) x{w['spec']['factor']}", "",
             f"- file: `data/weights/{Path(weights).name}` (sha256 in `data/MANIFEST.md`)",
             f"- command: `{command}`",
             f"- strategy: {labels[cfg['strategy']]} (Table 3.5), from `{cfg['init']}`; seed "
             f"{cfg['seed']}; Adam, learning rates network {cfg['lr_net']}, weight head "
             f"{cfg['lr_head']}, variational {cfg['lr_var']}"
             f"{_schedule_text(cfg.get('lr_schedule'))}; batch {cfg['batch_size']} of "
             f"{cfg['patch_size']}^2 patches, {cfg['patches_per_map']} per map per epoch",
             (f"- initial variational setting and weight head: those learned by `{cfg['init']}` "
              f"(training continued from that PD-Net, K = {cfg['n_iter']})" if cont else
              f"- initial variational setting: {cfg['variational']} (Table 3.3, NLHuber_7-L2 at "
              f"K = {cfg['n_iter']}, W = 1)"),
             f"- data: the Net's training and validation maps and degradations "
             f"(`{cfg['base']}`); validation on {cfg['val_size']}^2 centre crops",
             *_card_training_lines(w, len(hist) - 1, "lowest validation MAE; epoch 0 = "
                                   + (f"`{cfg['init']}`" if cont else "the untrained Net + PD")),
             "",
             "## Metrics (RMSE, MAE in disparity px; OL>x in %)", "",
             "| model | set | RMSE | MAE | OL>1 | OL>5 | OL>10 |", "|---|---|---|---|---|---|---|"]
    f = w["spec"]["factor"]
    for lab, row in tab["rows"].items():
        lines.append(f"| {lab} | validation (renders, x{f}, benchmark noise) | {fmt(row['val'])} |")
        lines.append(f"| {lab} | noisy Middlebury x{f} (Table 3.7) | {fmt(row['noisy']['mean'])} |")
        if "noise_free" in row:  # x2, x4 only (Table 3.6)
            lines.append(f"| {lab} | noise-free Middlebury x{f} (Table 3.6) | "
                         f"{fmt(row['noise_free']['mean'])} |")
    lines += ["", f"Shipped: {labels[cfg['strategy']]}. Final variational parameters: "
              + ", ".join(f"{k} {v:.4g}" for k, v in tab["rows"][labels[cfg["strategy"]]]
                          ["params"].items())]
    return _finish_card(lines, notes, out_md)


def main(argv=None) -> int:
    """Command line: ``python -m thesislib.depth.pdnet {table-3-3,train,table-3-5,export} ...``.

    .. math:: \\text{config} \\mapsto \\text{results under data/}

    Parameters
    ----------
    argv : list of str, optional

    Returns
    -------
    int

    Thesis: §3.4.3–3.4.5 (Tables 3.3, 3.5–3.7)
    """
    import argparse
    import os
    ap = argparse.ArgumentParser(prog="python -m thesislib.depth.pdnet")
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("table-3-3")
    t.add_argument("--config", required=True)
    t.add_argument("--out", required=True)
    t.add_argument("--rows", nargs="*", default=None)
    tr = sub.add_parser("train")
    tr.add_argument("--config", required=True)
    tr.add_argument("--fresh", action="store_true")
    tr.add_argument("--stop-after-epoch", type=int, default=None,
                    help="stop after this (1-based) epoch; the same config resumes from it")
    t5 = sub.add_parser("table-3-5")
    t5.add_argument("--configs", nargs="+", required=True)
    t5.add_argument("--out", required=True)
    ex = sub.add_parser("export")
    ex.add_argument("--runs", nargs="+", required=True,
                    help="run dirs; the one with the lowest validation MAE is exported")
    ex.add_argument("--name", default="pdnet-x4")
    ex.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(int(os.environ.get("THESISLIB_THREADS", "1")))
    if args.cmd == "table-3-3":
        run_table_3_3(args.config, args.out, rows=args.rows)
    elif args.cmd == "train":
        train_pdnet(args.config, resume=not args.fresh, stop_after_epoch=args.stop_after_epoch)
    elif args.cmd == "table-3-5":
        run_table_3_5(args.configs, args.out)
    else:
        import json
        from pathlib import Path
        runs = [Path(os.path.expandvars(r)) for r in args.runs]
        mae = {r: json.loads((r / "history.json").read_text())["best"]["metrics"]["MAE"]
               for r in runs}
        best = min(runs, key=mae.get)
        print({str(r): round(v, 4) for r, v in mae.items()}, "->", best)
        print(json.dumps(export_pdnet(best, args.name, args.out), indent=1))
    return 0


if __name__ == "__main__":
    import sys

    # Run the CLI of the imported module, not of __main__: a PD-Net loaded from a file is a
    # thesislib.depth.pdnet.PDNet, and isinstance() against __main__.PDNet would fail.
    from thesislib.depth import pdnet as _module
    sys.exit(_module.main())
