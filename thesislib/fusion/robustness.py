"""OctNetFusion rows of Tables 4.4 (views), 4.6 (noise) and 4.8 (seen vs unseen) beside the baselines.

**Views and noise** (``views-noise``): the shipped networks (:func:`thesislib.fusion.octnetfusion.fuse`
with :func:`~thesislib.fusion.octnetfusion.default_name`: ``octnetfusion-32`` at 32^3,
``octnetfusion-64`` at 64^3) on exactly the test shapes and inputs of
``data/results/fusion/baselines.json``: for every setting :math:`(N, \\sigma)` of
:func:`thesislib.fusion.baselines.settings` the inputs are drawn by
:func:`thesislib.fusion.baselines.sample_inputs` (the shape's stored noise-free renders, its nested
seeded view draw, the Eq. 4.21 noise of its seed), so every row is comparable shape for shape.
VolFus and TV-L1 (:math:`\\lambda` and iterations of ``baselines.json``) are fused again on the same
inputs and checked against the stored rows (``baseline_check``: the largest difference).

**The networks were trained at one setting only** (:math:`N = 4`, :math:`\\sigma = 0.02`, the weight
cards); the thesis trained a network per setting. These rows measure robustness to inputs unlike the
training inputs, not the thesis's protocol.

**Categories** (``categories``, Table 4.8): the shipped networks were trained on ModelNet10 chair +
desk (:data:`TRAINED_CLASSES`). "Seen" are the chair/desk test shapes of ``baselines.json``;
"unseen" are the first test shapes of other ModelNet10 classes (:data:`UNSEEN_TABLE_CLASSES`), built
by :func:`thesislib.fusion.dataset.build` into a cache beside the main one (:func:`unseen_root`, so
that the main dataset's test split keeps its two classes). All three methods at 4 views,
:math:`\\sigma` = 0.02, on every shape. (The thesis instead trained a second network on 8 of its 10
categories and tested on the other two; we have one network and test it on classes it never saw.)

Both result files are written atomically after every shape; an interrupted run resumes from them
(a file computed with other weights or baselines is refused).

CLI::

    python -m thesislib.fusion.robustness views-noise [--baselines data/results/fusion/baselines.json]
        [--out data/results/fusion/octnetfusion-views-noise.json]
    python -m thesislib.fusion.robustness categories [--classes bed monitor sofa table] [--n-test 5]
        [--out data/results/fusion/octnetfusion-categories.json]
    python -m thesislib.fusion.robustness derive --views 2 --dst <cache>/fusion-n2   # inputs of another setting
    python -m thesislib.fusion.robustness views-noise --weights W.pt --res 32 --trained-views 2 --out OUT.json
    python -m thesislib.fusion.robustness categories --weights W.pt --res 64 --out OUT.json

(``--weights`` evaluates a weights file of :func:`thesislib.fusion.train.save_weights` instead of the
shipped networks, at the resolutions of ``--res``; ``--trained-views`` / ``--trained-sigma`` record its
card's training setting.)

(``tools/octnetfusion_tables.sh`` runs the first two, ``tools/octnetfusion_n2.sh`` trains and evaluates
``octnetfusion-32-n2`` on 2 views with ``derive`` and ``views-noise --weights``,
``tools/octnetfusion_tables_v2.sh`` runs both tables for ``octnetfusion-64-v2``.)

Thesis: §4.4.4.4, Tables 4.4, 4.6 and 4.8
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from thesislib.atomic import write_json
from thesislib.fusion import baselines as _bl
from thesislib.fusion import dataset as _ds
from thesislib.fusion import metrics as _metrics
from thesislib.fusion import octnetfusion as _onf
from thesislib.fusion import views as _views

__all__ = ["METHODS", "TRAINED_CLASSES", "UNSEEN_TABLE_CLASSES", "THESIS", "unseen_root", "weights_info",
           "fuse_methods", "evaluate_sample", "run_views_noise", "run_categories", "derive_sample",
           "derive_dataset", "main"]

#: Fusion methods of the tables.
METHODS = ("volfus", "tvl1", "octnetfusion")

#: ModelNet10 classes the shipped networks were trained on (cards ``data/fusion/octnetfusion-*.md``).
TRAINED_CLASSES = _ds.SEEN_CLASSES

#: Default "unseen" classes of Table 4.8: none of them in :data:`TRAINED_CLASSES`.
UNSEEN_TABLE_CLASSES = _ds.UNSEEN_CLASSES

#: The thesis's numbers that the OCR text keeps (64^3; MAE / RMSE mm, Jaccard). Table 4.4's
#: OctNetFusion columns and Table 4.6 are missing from the OCR; Table 4.8 keeps three of its four
#: columns, read as VolFus, TV-L1 and OctNetFusion "Seen" (trained on all 10 categories).
THESIS = {
    "table_4_4_64": _bl.THESIS["table_4_4"]["64"],
    "table_4_6_text": "OctNetFusion's MAE grows from 0.274 mm (sigma 0) to 0.374 mm (sigma 0.03), its Jaccard drops by "
                      "< 9%; VolFus's MAE grows by > 0.5 mm and TV-L1's by > 0.2 mm, their Jaccard drops by > 24% / "
                      "> 22% (the table itself is missing from the OCR text)",
    "table_4_8_64": {"all": {"volfus": [4.136, 17.408, 0.683], "tvl1": [3.899, 16.888, 0.674],
                             "octnetfusion_seen": [1.715, 7.384, 0.816]},
                     "airplane": {"volfus": [0.668, 5.466, 0.677], "tvl1": [0.583, 4.999, 0.657],
                                  "octnetfusion_seen": [0.470, 2.732, 0.787]},
                     "desk": {"volfus": [5.122, 20.953, 0.643], "tvl1": [4.767, 20.239, 0.635],
                              "octnetfusion_seen": [2.000, 8.166, 0.810]}},
    "table_4_8_text": "trained on 8 of 10 categories, tested on the two held out (airplane, desk): 'a slight decrease "
                      "in performance on unseen categories, but no real drop' (the Unseen column is missing from "
                      "the OCR text)",
}

NOTE = ("The shipped OctNetFusion networks were trained at N = 4 views, sigma = 0.02 only (octnetfusion-32: 16^3 -> "
        "32^3, octnetfusion-64: 32^3 -> 64^3, ModelNet10 chair + desk); the thesis trained a network per setting. "
        "These rows are a robustness test of the 4-view, sigma-0.02 networks, not the thesis's protocol.")


def unseen_root() -> Path:
    """Cache root of the unseen-category test shapes: ``<cache>/fusion-unseen`` beside the dataset's.

    .. math:: \\text{root}_{\\text{unseen}} = \\text{dirname}(\\text{root}) / \\texttt{fusion-unseen}

    Returns
    -------
    pathlib.Path

    Thesis: Table 4.8 (test shapes of categories not used in training)
    """
    return _ds.default_root().parent / "fusion-unseen"


def weights_info(resolutions: Sequence[int], weights=None, trained_inputs: dict | None = None) -> dict:
    """The shipped network and its weight file's sha256 per resolution (what :func:`fuse` loads).

    .. math:: R \\mapsto (n(R), \\operatorname{sha256}(\\theta_{n(R)}))

    Parameters
    ----------
    resolutions : sequence of int
    weights : path-like, optional
        A weights file of :func:`thesislib.fusion.train.save_weights` used at every R instead of the
        shipped ones (its training views and noise are then read from its ``train`` record's
        ``inputs``, if there).
    trained_inputs : dict, optional
        The training views, noise and classes of ``weights`` (from its card; default: those of the
        shipped networks, ``{"n_views": 4, "sigma": 0.02, "classes": TRAINED_CLASSES}``).

    Returns
    -------
    dict
        ``{str(R): {"name", "sha256", "trained" (from the file), "trained_inputs_per_card"}}`` (the
        training views, noise and classes are not stored in the weights; the cards give them).

    Thesis: §4.4.4.4 (the trained networks)
    """
    from thesislib import data as _data

    card = trained_inputs or {"n_views": 4, "sigma": 0.02, "classes": list(TRAINED_CLASSES)}
    out = {}
    for r in resolutions:
        name = _onf.default_name(int(r)) if weights is None else Path(weights).stem
        p = _data.path(_onf.PRETRAINED[name]) if weights is None else Path(weights)
        ck = torch.load(p, map_location="cpu", weights_only=True)
        tc = ck["train"]
        out[str(int(r))] = {"name": name, "sha256": _data.sha256_file(p),
                            "trained": {k: tc.get(k) for k in ("levels", "encoding", "epochs", "seed")},
                            "trained_inputs_per_card": dict(card)}
    return out


def fuse_methods(depths, cams, resolution: int, lam: float | None, methods: Sequence[str] = METHODS,
                 n_iter: int = _bl.N_ITER, model=None) -> dict:
    """VolFus, TV-L1 and the shipped OctNetFusion on one input set.

    .. math:: f_{\\text{VolFus}} = \\mathrm{tsdf}(d), \\quad
              f_{\\text{TV-L1}} = \\arg\\min_u \\mathrm{TV}(u) + \\lambda \\sum_k h_k |u - c_k|, \\quad
              f_{\\text{ONF}} = \\tau_R\\, \\mathrm{clip}(R_{L-1}(X), -1, 1)

    Parameters
    ----------
    depths, cams
        Noisy depth maps (V, H, W) and their cameras (:func:`thesislib.fusion.baselines.sample_inputs`).
    resolution : int
        :math:`R`.
    lam : float or None
        TV-L1 weight; None skips TV-L1.
    methods : sequence of str
        A subset of :data:`METHODS`.
    n_iter : int
        TV-L1 iterations.
    model : OctNetFusion, optional
        Default: the shipped network of :func:`thesislib.fusion.octnetfusion.default_name`.

    Returns
    -------
    dict
        ``{method: Tensor (R, R, R)}`` TSDFs in metres.

    Raises
    ------
    ValueError
        For a method not in :data:`METHODS`.

    Thesis: §4.4.4.4 (the three methods on the same inputs)
    """
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise ValueError(f"methods: needs a subset of {METHODS}, got {bad}")
    out = _bl.fuse_sample(depths, cams, resolution, lam if "tvl1" in methods else None, n_iter)
    if "volfus" not in methods:
        out.pop("volfus")
    if "octnetfusion" in methods:
        out["octnetfusion"] = _onf.fuse(depths, cams, resolution, model)
    return out


def evaluate_sample(sample: dict, resolution: int, n_views: int, sigma: float, lam: float | None = None,
                    methods: Sequence[str] = METHODS, n_iter: int = _bl.N_ITER, model=None) -> dict:
    """MAE, RMSE (mm) and Jaccard of each method on one dataset sample for a setting.

    The inputs are those of ``baselines.json`` (:func:`thesislib.fusion.baselines.sample_inputs`), the
    ground truth the sample's stored TSDF; for a mesh this is what
    :func:`thesislib.fusion.evaluate.evaluate_mesh` returns with ``seed`` = the sample's seed.

    .. math:: \\mathrm{MAE} = \\frac{1}{|\\Omega|} \\sum_{v} |f(v) - t(v)|, \\quad
              \\mathrm{RMSE} = \\sqrt{\\tfrac{1}{|\\Omega|} \\textstyle\\sum_v (f(v) - t(v))^2}, \\quad
              J = \\frac{|f \\le 0 \\,\\cap\\, t \\le 0|}{|f \\le 0 \\,\\cup\\, t \\le 0|}

    Parameters
    ----------
    sample : dict
        From :func:`thesislib.fusion.dataset.load_sample`.
    resolution : int
        :math:`R` (stored in the sample).
    n_views : int
        :math:`N \\le 6`.
    sigma : float
        :math:`\\sigma` of Eq. (4.21).
    lam : float or None
        TV-L1 weight; None skips TV-L1.
    methods : sequence of str
        A subset of :data:`METHODS`.
    n_iter : int
        TV-L1 iterations.
    model : OctNetFusion, optional
        As :func:`fuse_methods`.

    Returns
    -------
    dict
        ``{method: [mae, rmse, iou]}``.

    Raises
    ------
    ValueError
        If the sample does not store ``resolution``; as :func:`fuse_methods`.

    Thesis: §4.4.4.4, Eq. (4.22)-(4.24)
    """
    if resolution not in sample["target"]:
        raise ValueError(f"resolution: the sample stores {sorted(sample['target'])}, got {resolution!r}")
    t = _bl._dense(sample["target"][resolution])
    d, cams = _bl.sample_inputs(sample, n_views, sigma)
    fused = fuse_methods(d, cams, resolution, lam, methods, n_iter, model)
    out = {}
    for m, u in fused.items():
        mm = _metrics.fusion_metrics(u, t)
        out[m] = [mm["mae"], mm["rmse"], mm["iou"]]
    return out


def _load_state(path: Path, want: dict) -> dict:
    """The result file to resume from, refused if it was computed with other weights or baselines."""
    if not path.is_file():
        return {}
    state = json.loads(path.read_text())
    have = state.get("settings", {})
    diff = [k for k, v in want.items() if have.get(k) != v]
    if diff:
        raise ValueError(f"out: {path} was computed with other {', '.join(diff)}; delete it to recompute")
    return state


def _mean_rows(per_shape: dict, group) -> dict:
    """{R: {method: {g: [mae, rmse, iou, n]}}} for the groups ``group(rec)`` of the shapes."""
    acc: dict = {}
    for rec in per_shape.values():
        for key, val in rec["metrics"].items():
            r, m = key.split("|")[:2]
            for g in group(rec):
                acc.setdefault(r, {}).setdefault(m, {}).setdefault(g, []).append(val)
    return {r: {m: {g: [*(float(np.mean([v[i] for v in vals])) for i in range(3)), len(vals)]
                    for g, vals in gs.items()} for m, gs in ms.items()} for r, ms in acc.items()}


def _baselines(path) -> tuple[dict, dict, int, list[int]]:
    bl = json.loads(Path(path).read_text())
    res = [int(r) for r in bl["settings"]["resolutions"]]
    lam = {r: float(bl["tuning"][str(r)]["lambda"]) for r in res}
    return bl, lam, int(bl["settings"]["n_iter"]), res


def _resolutions(res: list[int], resolutions) -> list[int]:
    """``resolutions`` (default ``res``), refused unless a subset of the baselines' ``res``."""
    if resolutions is None:
        return res
    bad = [r for r in resolutions if int(r) not in res]
    if bad:
        raise ValueError(f"resolutions: the baselines have {res}, got {list(resolutions)}")
    return [int(r) for r in resolutions]


def _model(weights):
    """The network of a weights file, or None for the shipped networks of ``default_name``."""
    if weights is None:
        return None
    from thesislib.fusion.train import load_weights

    return load_weights(weights)


def _note(weights, info: dict) -> str:
    """The result file's note on the networks' training setting (:data:`NOTE` for the shipped ones)."""
    if weights is None:
        return NOTE
    card = next(iter(info.values()))["trained_inputs_per_card"]
    return (f"Weights {Path(weights).name} trained at N = {card['n_views']} views, sigma = {card['sigma']} (its card) "
            f"on ModelNet10 {' + '.join(card['classes'])}, evaluated at every setting.")


def _command(cmd: str, weights, res: list[int]) -> str:
    """The CLI line of a result file."""
    extra = "" if weights is None else f" --weights {weights} --res {' '.join(map(str, res))}"
    return f"python -m thesislib.fusion.robustness {cmd}{extra}"


def run_views_noise(baselines="data/results/fusion/baselines.json",
                    out="data/results/fusion/octnetfusion-views-noise.json", root=None, log=print, *,
                    weights=None, resolutions: Sequence[int] | None = None,
                    trained_inputs: dict | None = None) -> dict:
    """OctNetFusion, VolFus and TV-L1 on the shapes and inputs of ``baselines.json``, every (N, sigma).

    .. math:: \\overline{\\mathrm{MAE}}_{R, m, (N, \\sigma)} = \\frac{1}{|T|} \\sum_{s \\in T}
              \\mathrm{MAE}(f_m(x_{N, \\sigma}(s)), t(s))

    Parameters
    ----------
    baselines : path-like
        The baselines' result file (its shapes, :math:`\\lambda`, iterations and rows).
    out : path-like
        Result file (resumed if present).
    root : path-like, optional
        Dataset root (default :func:`thesislib.fusion.dataset.default_root`).
    log : callable
    weights : path-like, optional
        Evaluate this weights file (:func:`thesislib.fusion.train.save_weights`) instead of the shipped
        networks.
    resolutions : sequence of int, optional
        A subset of the baselines' resolutions (default all).
    trained_inputs : dict, optional
        Training views / noise / classes of ``weights`` (:func:`weights_info`).

    Returns
    -------
    dict
        The JSON content: ``per_shape[name]["metrics"]["R|method|N,sigma"] = [mae, rmse, iou]``,
        ``summary`` (all shapes; TV-L1 on its subset), ``summary_tvl1_shapes`` (every method on the
        TV-L1 subset), ``baseline_check``, ``settings``, ``thesis``.

    Raises
    ------
    FileNotFoundError
        If a test shape's dataset file is missing.
    ValueError
        If ``out`` was computed with other weights or baselines.

    Thesis: §4.4.4.4, Tables 4.4 and 4.6
    """
    from thesislib import data as _data

    bl, lam, n_iter, res = _baselines(baselines)
    res = _resolutions(res, resolutions)
    model = _model(weights)
    names = list(bl["per_shape"])
    tv_names = sorted(n for n, rec in bl["per_shape"].items() if any("|tvl1|" in k for k in rec["metrics"]))
    out = Path(out)
    want = {"weights": weights_info(res, weights, trained_inputs), "baselines_sha256": _data.sha256_file(baselines)}
    note = _note(weights, want["weights"])
    state = _load_state(out, want)
    state.setdefault("per_shape", {})
    for name in names:
        if name in state["per_shape"]:
            continue
        cls = bl["per_shape"][name]["cls"]
        path = _ds.sample_path(root or _ds.default_root(), "test", cls, name)
        if not path.is_file():
            raise FileNotFoundError(f"root: dataset file {path} of baselines shape {name} is missing; build it with "
                                    "python -m thesislib.fusion.dataset --classes chair desk --n-test 10")
        t0 = time.perf_counter()
        s = _ds.load_sample(path)
        rec = {"cls": cls, "metrics": {}, "baseline_diff": 0.0}
        for r in res:
            for n, sigma in _bl.settings():
                for m, v in evaluate_sample(s, r, n, sigma, lam[r] if name in tv_names else None,
                                            METHODS, n_iter, model).items():
                    key = f"{r}|{m}|{n},{sigma}"
                    rec["metrics"][key] = v
                    if m != "octnetfusion":
                        rec["baseline_diff"] = max(rec["baseline_diff"], *(
                            abs(a - b) for a, b in zip(v, bl["per_shape"][name]["metrics"][key])))
        rec["seconds"] = time.perf_counter() - t0
        state["per_shape"][name] = rec
        state["summary"] = _bl._summary(state["per_shape"])
        state["summary_tvl1_shapes"] = _bl._summary({k: v for k, v in state["per_shape"].items() if k in tv_names})
        state["baseline_check"] = {
            "max_abs_diff": max(v["baseline_diff"] for v in state["per_shape"].values()),
            "what": "largest |difference| of VolFus / TV-L1 MAE, RMSE (mm) and Jaccard recomputed here against "
                    "baselines.json, over shapes, resolutions and settings"}
        state["settings"] = {**want, "note": note, "baselines": str(baselines), "shapes": names,
                             "tvl1_shapes": tv_names, "resolutions": res, "lambda": {str(r): lam[r] for r in res},
                             "n_iter": n_iter, "settings": [[n, s_] for n, s_ in _bl.settings()],
                             "classes": sorted({bl["per_shape"][n]["cls"] for n in names}),
                             "command": _command("views-noise", weights, res),
                             "dataset": _ds.CODE_VERSION}
        state["thesis"] = THESIS
        write_json(out, state, sort_keys=True)
        log(f"{name} {rec['seconds']:.1f}s, baseline diff {rec['baseline_diff']:.2e}")
    return state


def run_categories(baselines="data/results/fusion/baselines.json",
                   out="data/results/fusion/octnetfusion-categories.json",
                   classes: Sequence[str] = UNSEEN_TABLE_CLASSES, n_test: int = 5, root=None, unseen=None,
                   log=print, *, weights=None, resolutions: Sequence[int] | None = None,
                   trained_inputs: dict | None = None) -> dict:
    """Seen (chair, desk) against unseen ModelNet10 classes at 4 views, sigma 0.02: all three methods.

    .. math:: \\overline{\\mathrm{MAE}}_{R, m, g} = \\frac{1}{|T_g|} \\sum_{s \\in T_g} \\mathrm{MAE}(f_m(s), t(s)),
              \\quad g \\in \\{\\text{seen}, \\text{unseen}\\} \\cup \\text{classes}

    Parameters
    ----------
    baselines : path-like
        Its shapes are the "seen" ones; its :math:`\\lambda` and iterations are used.
    out : path-like
        Result file (resumed if present).
    classes : sequence of str
        Unseen ModelNet10 classes (none of :data:`TRAINED_CLASSES`).
    n_test : int
        Test shapes per unseen class (the first of the archive's test split).
    root : path-like, optional
        Dataset root of the seen shapes.
    unseen : path-like, optional
        Dataset root of the unseen shapes (default :func:`unseen_root`); missing files are built.
    log : callable
    weights, resolutions, trained_inputs
        As :func:`run_views_noise` (a weights file instead of the shipped networks, a subset of the
        baselines' resolutions, the card's training setting); ``trained_inputs["classes"]`` are the
        seen classes (default :data:`TRAINED_CLASSES`).

    Returns
    -------
    dict
        ``per_shape[name] = {"cls", "group", "metrics": {"R|method": [mae, rmse, iou]}}``,
        ``summary[R][method][group or class] = [mae, rmse, iou, n]``, ``settings``, ``thesis``.

    Raises
    ------
    ValueError
        If a class was used in training or is unknown, a resolution is not one of the baselines', or
        ``out`` was computed with other weights, baselines or unseen shapes.

    Thesis: §4.4.4.4, Table 4.8
    """
    from thesislib import data as _data

    trained_cls = tuple((trained_inputs or {}).get("classes", TRAINED_CLASSES))
    seen_cls = [c for c in classes if c in trained_cls]
    if seen_cls:
        raise ValueError(f"classes: {seen_cls} were used to train the networks {trained_cls}")
    bl, lam, n_iter, bl_res = _baselines(baselines)
    res = _resolutions(bl_res, resolutions)
    model = _model(weights)
    unseen = Path(unseen) if unseen is not None else unseen_root()
    # the unseen shapes store every resolution of the baselines (as the seen ones), whichever are evaluated
    _ds.build(list(classes), 0, n_test, bl_res, root=unseen, progress=False, log=log)
    files = [(p, "seen") for p in (_ds.sample_path(root or _ds.default_root(), "test", rec["cls"], n)
                                   for n, rec in bl["per_shape"].items())]
    files += [(p, "unseen") for c in classes for p in _ds.list_samples(unseen, "test", [c])[:n_test]]
    out = Path(out)
    want = {"weights": weights_info(res, weights, trained_inputs), "baselines_sha256": _data.sha256_file(baselines),
            "unseen_classes": list(classes), "n_test_unseen": int(n_test)}
    state = _load_state(out, want)
    state.setdefault("per_shape", {})
    for p, group in files:
        if p.stem in state["per_shape"]:
            continue
        t0 = time.perf_counter()
        s = _ds.load_sample(p)
        rec = {"cls": s["meta"]["cls"], "group": group, "metrics": {}}
        for r in res:
            for m, v in evaluate_sample(s, r, 4, 0.02, lam[r], METHODS, n_iter, model).items():
                rec["metrics"][f"{r}|{m}"] = v
        rec["seconds"] = time.perf_counter() - t0
        state["per_shape"][p.stem] = rec
        state["summary"] = _mean_rows(state["per_shape"], lambda rec: (rec["group"], rec["cls"]))
        state["settings"] = {**want, "note": _note(weights, want["weights"]), "baselines": str(baselines),
                             "seen_classes": list(trained_cls),
                             "n_views": 4, "sigma": 0.02, "resolutions": res,
                             "lambda": {str(r): lam[r] for r in res}, "n_iter": n_iter,
                             "shapes": {g: [q.stem for q, gg in files if gg == g] for g in ("seen", "unseen")},
                             "command": _command("categories", weights, res),
                             "dataset": _ds.CODE_VERSION, "unseen_cache": "<cache>/fusion-unseen"}
        state["thesis"] = THESIS
        write_json(out, state, sort_keys=True)
        log(f"{group} {p.stem} {rec['seconds']:.1f}s")
    return state


def derive_sample(raw: dict, n_views: int, sigma: float) -> dict:
    """One dataset file's content (as stored, octrees as dicts) with the inputs of another (N, sigma).

    .. math:: x_R^{e} \\leftarrow \\mathrm{encode}_e\\bigl(d^{(i)}(1 + \\mathcal{N}(0, \\sigma^2))\\bigr),
              \\quad i \\in \\text{input\\_view\\_indices}(N, s_{\\text{shape}})

    Parameters
    ----------
    raw : dict
        ``torch.load`` of a dataset file (:mod:`thesislib.fusion.dataset`).
    n_views : int
        :math:`N \\le 6`.
    sigma : float
        :math:`\\sigma`.

    Returns
    -------
    dict
        A new dict: ``meta`` with ``n_views``, ``sigma``, ``input_views`` of the setting, ``inputs``
        re-encoded at the stored resolutions, ``target`` and ``depths`` shared.

    Raises
    ------
    ValueError
        As :func:`thesislib.fusion.baselines.sample_inputs`.

    Thesis: §4.4.4.4, Eq. (4.19)-(4.21)
    """
    from thesislib.fusion import encodings as _enc

    depths, cams = _bl.sample_inputs(raw, n_views, sigma)
    views = np.asarray(raw["meta"]["views"])
    keep = np.isin(views, _views.input_view_indices(n_views, raw["meta"]["sample_seed"]))
    meta = {**raw["meta"], "n_views": int(n_views), "sigma": float(sigma), "input_views": [int(k) for k in views[keep]]}
    inputs = {r: {e: _ds.octree_to_dict(_enc.encode_octree(depths, cams, r, e)) for e in _enc.ENCODINGS}
              for r in raw["inputs"]}
    return {**raw, "meta": meta, "inputs": inputs}


def derive_dataset(n_views: int, sigma: float, dst, n_train: int = 20, n_test: int = 10,
                   classes: Sequence[str] = TRAINED_CLASSES, src=None, log=print) -> int:
    """A copy of the fusion dataset whose stored inputs are those of another setting (N, sigma).

    Ground truth and the six noise-free renders are copied; the inputs are re-encoded from the
    renders with the shape's seed exactly as :func:`thesislib.fusion.dataset.build_sample` encodes
    them (:func:`thesislib.fusion.baselines.sample_inputs`), so a network trained on the copy
    (``THESISLIB_CACHE=<dst> python -m thesislib.fusion.train ...``) sees the inputs of that setting.

    .. math:: x_R^{e} = \\mathrm{encode}_e\\bigl(d^{(i)}(1 + \\mathcal{N}(0, \\sigma^2))\\bigr),
              \\quad i \\in \\text{input\\_view\\_indices}(N, s_{\\text{shape}})

    Parameters
    ----------
    n_views : int
        :math:`N \\le 6`.
    sigma : float
        :math:`\\sigma`.
    dst : path-like
        Cache root of the copy (its files go to ``dst/fusion/<version>/...``).
    n_train, n_test : int
        Shapes per class and split (the first of the archive, as the dataset builder).
    classes : sequence of str
    src : path-like, optional
        Source dataset root (default :func:`thesislib.fusion.dataset.default_root`).
    log : callable

    Returns
    -------
    int
        Files written (existing ones are kept: resumable).

    Raises
    ------
    FileNotFoundError
        If a source file is missing.

    Thesis: §4.4.4.4 (a network per setting of Tables 4.4 / 4.6)
    """
    from thesislib.octree import modelnet

    src = Path(src) if src is not None else _ds.default_root()
    dst_root = Path(dst) / "fusion"
    written = 0
    for split, n in (("train", n_train), ("test", n_test)):
        for c in classes:
            for sh in modelnet.shapes(split, classes=[c])[:n]:
                p_out = _ds.sample_path(dst_root, split, c, sh.name)
                if p_out.is_file():
                    continue
                p_in = _ds.sample_path(src, split, c, sh.name)
                if not p_in.is_file():
                    raise FileNotFoundError(f"src: dataset file {p_in} is missing")
                _ds._save_atomic(derive_sample(torch.load(p_in, weights_only=True), n_views, sigma), p_out)
                written += 1
                log(f"{split}/{sh.name} N={n_views} sigma={sigma}")
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """CLI (see the module docstring).

    .. math:: \\text{dataset} + \\text{shipped weights} \\to \\text{result JSON}

    Parameters
    ----------
    argv : sequence of str, optional

    Returns
    -------
    int

    Thesis: Tables 4.4, 4.6 and 4.8
    """
    ap = argparse.ArgumentParser(prog="python -m thesislib.fusion.robustness", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    vn = sub.add_parser("views-noise", help="Tables 4.4 and 4.6 on the shapes and inputs of baselines.json")
    vn.add_argument("--out", default="data/results/fusion/octnetfusion-views-noise.json")
    ca = sub.add_parser("categories", help="Table 4.8: seen (chair, desk) vs unseen ModelNet10 classes")
    ca.add_argument("--out", default="data/results/fusion/octnetfusion-categories.json")
    ca.add_argument("--classes", nargs="+", default=list(UNSEEN_TABLE_CLASSES))
    ca.add_argument("--n-test", type=int, default=5)
    ca.add_argument("--unseen-root", default=None, help="cache of the unseen shapes (default <cache>/fusion-unseen)")
    de = sub.add_parser("derive", help="a dataset copy with the inputs of another (N, sigma), for training")
    de.add_argument("--views", type=int, required=True)
    de.add_argument("--sigma", type=float, default=0.02)
    de.add_argument("--dst", required=True, help="cache root of the copy (train with THESISLIB_CACHE=DST)")
    de.add_argument("--n-train", type=int, default=20)
    de.add_argument("--n-test", type=int, default=10)
    de.add_argument("--threads", type=int, default=1)
    for p in (vn, ca):
        p.add_argument("--baselines", default="data/results/fusion/baselines.json")
        p.add_argument("--root", default=None, help="dataset root (default $THESISLIB_CACHE/fusion)")
        p.add_argument("--threads", type=int, default=1)
        p.add_argument("--weights", default=None, help="a weights file instead of the shipped networks")
        p.add_argument("--res", type=int, nargs="+", default=None, help="a subset of the baselines' resolutions")
        p.add_argument("--trained-views", type=int, default=4, help="training views of --weights (its card)")
        p.add_argument("--trained-sigma", type=float, default=0.02, help="training noise of --weights (its card)")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)

    def log(msg):
        print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)

    if a.cmd == "derive":
        n = derive_dataset(a.views, a.sigma, a.dst, a.n_train, a.n_test, log=log)
        print(f"wrote {n} files under {Path(a.dst) / 'fusion'}", flush=True)
        return 0
    trained = None if a.weights is None else {"n_views": a.trained_views, "sigma": a.trained_sigma,
                                              "classes": list(TRAINED_CLASSES)}
    kw = dict(weights=a.weights, resolutions=a.res, trained_inputs=trained)
    if a.cmd == "views-noise":
        st = run_views_noise(a.baselines, a.out, a.root, log, **kw)
    else:
        st = run_categories(a.baselines, a.out, a.classes, a.n_test, a.root, a.unseen_root, log, **kw)
    print(json.dumps({r: {m: {k: round(v[0], 2) for k, v in s.items()} for m, s in ms.items()}
                      for r, ms in st["summary"].items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
