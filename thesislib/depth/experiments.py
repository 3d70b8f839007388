"""Scripts behind the shipped SR weights and the chapter-3 network tables (§3.4.1–3.4.5).

``python -m thesislib.depth.experiments <command>``:

* ``export --run DIR --name net-x4`` — the selected model of a training run
  (``DIR/best.pt``) to ``data/weights/<name>.pt`` (weights, network spec, scaling, epoch,
  validation metrics, config, history), and prints its size and sha256 for the manifest;
* ``evaluate --weights FILE --out JSON`` — the network on the noisy Middlebury benchmark
  (Table 3.7: Art, Books, Moebius, the Park/Ferstl input files) and on the noise-free one
  (Table 3.6: Teddy, Cones, Tsukuba, Venus, nearest-neighbour down-sampling), beside the
  bilinear and bicubic baselines, per scene and as the mean;
* ``tables --config CFG --out JSON`` — Tables 3.1 (architectures) and 3.2 (losses) at a
  reduced scale: every row trained with the same small budget on the same data, then
  evaluated on the validation set and the noisy ×4 test set.

Nothing here trains on Art, Books or Moebius: they are only evaluated.

Thesis: §3.4.1 (Table 3.1), §3.4.2 (Table 3.2), §3.4.5 (Tables 3.6, 3.7)
"""
from __future__ import annotations

import argparse
import copy
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from thesislib.atomic import save_torch, write_json, write_text
from thesislib.depth.thesis_tables import COLUMNS as _COLS  # RMSE, MAE, OL>1, OL>5, OL>10

__all__ = ["TABLE_3_1", "TABLE_3_2", "TABLE_3_1_ROWS", "TABLE_3_2_ROWS", "export_weights", "evaluate_noisy",
           "evaluate_noise_free", "NOISE_FREE_FACTORS", "evaluate_weights", "run_tables", "write_card", "main"]

#: Table 3.1's rows: (label, network name, constructor arguments).
TABLE_3_1_ROWS = [
    ("SRCNN", "SRCNN", {}),
    ("MSNET", "MSNET", {}),
    *[(f"VDSRCNN({n})", "VDSRCNN", {"n": n}) for n in (5, 10, 15, 20)],
    *[(f"ESPCNN({n})", "ESPCNN", {"n": n}) for n in (4, 8, 16)],
    *[(f"ESPCNN({n},r)", "ESPCNN", {"n": n, "residual": True}) for n in (4, 8, 16)],
    ("RED(20)", "RED", {"n": 20}),
    ("RED(30)", "RED", {"n": 30}),
    *[(f"MSRCNN({n},{u}{',r' if r else ''})", "MSRCNN", {"n": n, "up": u, "residual": r})
      for u in ("p", "d") for r in (False, True) for n in ((3, 5) if not r else (3, 5, 7))],
]

#: Table 3.2's rows: (label, loss config), all on MSRCNN(5, d, r).
TABLE_3_2_ROWS = [
    ("MSE", {"name": "mse"}),
    ("MAE", {"name": "mae"}),
    ("Huber eps=0.004", {"name": "huber", "eps": 0.004}),
    ("Huber eps=0.008", {"name": "huber", "eps": 0.008}),
    ("Huber eps=0.016", {"name": "huber", "eps": 0.016}),
]


_T31 = """
SRCNN          4.228 2.882 1.956 1.784 53.148 57.247 6.770 5.302 1.902 0.966
MSNET          4.030 2.620 1.760 1.539 48.788 50.958 5.019 3.762 1.817 0.919
VDSRCNN(5)     3.949 2.771 1.805 1.684 51.771 55.358 5.336 4.357 1.524 0.910
VDSRCNN(10)    3.537 2.382 1.426 1.338 41.490 45.537 3.170 2.599 1.116 0.672
VDSRCNN(15)    3.366 2.296 1.313 1.247 38.424 42.518 2.689 2.250 0.999 0.611
VDSRCNN(20)    3.403 2.306 1.301 1.242 37.178 41.911 2.760 2.298 1.010 0.605
ESPCNN(4)      4.053 2.523 1.648 1.413 43.311 46.165 4.824 3.309 1.949 0.902
ESPCNN(8)      3.550 2.280 1.351 1.193 36.547 38.691 3.485 2.508 1.332 0.668
ESPCNN(16)     3.541 2.253 1.368 1.166 37.576 37.642 3.514 2.420 1.332 0.646
ESPCNN(4,r)    3.632 2.317 1.409 1.230 37.216 40.115 3.859 2.760 1.496 0.753
ESPCNN(8,r)    3.216 2.093 1.155 1.041 33.084 33.979 2.744 1.890 1.055 0.554
ESPCNN(16,r)   3.358 2.184 1.222 1.090 31.640 35.118 3.284 2.292 1.164 0.609
RED(20)        3.412 2.308 1.286 1.233 36.127 41.244 2.820 2.333 0.999 0.620
RED(30)        3.370 2.241 1.320 1.181 38.894 39.822 2.525 2.032 1.028 0.600
MSRCNN(3,p)    3.352 2.285 1.281 1.210 36.482 39.693 2.925 2.473 1.035 0.633
MSRCNN(5,p)    3.473 2.402 1.378 1.340 40.617 45.139 3.169 2.822 1.146 0.702
MSRCNN(3,p,r)  3.186 2.152 1.140 1.085 33.952 34.775 2.310 1.900 0.896 0.538
MSRCNN(5,p,r)  3.102 2.108 1.102 1.060 33.314 36.906 2.570 2.123 0.966 0.564
MSRCNN(7,p,r)  3.172 2.132 1.126 1.055 30.209 33.836 2.370 1.690 0.890 0.518
MSRCNN(3,d)    3.384 2.334 1.326 1.285 39.006 43.886 2.979 2.501 1.084 0.640
MSRCNN(5,d)    3.415 2.332 1.333 1.259 38.063 41.557 3.303 2.808 1.192 0.744
MSRCNN(3,d,r)  3.126 2.131 1.136 1.077 36.307 37.215 2.303 1.927 0.908 0.549
MSRCNN(5,d,r)  3.102 2.073 1.098 1.015 32.702 33.488 2.337 1.766 0.890 0.519
MSRCNN(7,d,r)  3.184 2.179 1.161 1.129 32.123 37.615 2.360 1.864 0.918 0.539
"""
_T32 = """
MSE              3.102 2.073 1.098 1.015 32.702 33.488 2.337 1.766 0.890 0.519
MAE              3.313 2.117 0.930 0.860 23.905 23.763 1.324 1.103 0.598 0.447
Huber_eps=0.004  3.280 2.093 0.910 0.867 21.712 24.394 1.433 1.108 0.609 0.437
Huber_eps=0.008  3.297 2.135 0.922 0.883 22.736 25.446 1.378 1.089 0.604 0.453
Huber_eps=0.016  3.266 2.114 0.960 0.911 25.349 27.587 1.329 1.087 0.582 0.441
"""
def _metric_cells(m: dict) -> str:
    """The five metric columns of a card's table row, ``"x | x | x | x | x"``."""
    return " | ".join(f"{m[c]:.3f}" for c in _COLS)


def _schedule_text(schedule) -> str:
    """A card's words for a config's ``lr_schedule`` ('' for a constant rate)."""
    if not schedule:
        return ""
    return (f" with a cosine decay to {schedule.get('min_factor', 0.0)}x over "
            f"{schedule['epochs']} epochs")


def _card_training_lines(w: dict, epochs: int, selection: str) -> list[str]:
    """A card's "epochs run" and "wall time" lines from a checkpoint's history."""
    hist = w["history"]
    secs = sum(r.get("seconds", 0.0) for r in hist)
    threads = int(w.get("config", {}).get("threads", 1))
    return [f"- epochs run: {epochs} ({sum(r['steps'] for r in hist)} steps); selected epoch "
            f"{w['epoch']} ({selection})",
            f"- wall time: {secs / 60:.1f} min of training + validation "
            f"({'one thread' if threads == 1 else f'{threads} threads'}, on a 2-core "
            f"machine shared with other jobs)"]


def _finish_card(lines: list[str], notes: str, out_md) -> str:
    """Append the "Reduced from the thesis" section and write the card atomically."""
    if notes:
        lines = lines + ["", "## Reduced from the thesis", "", notes.strip()]
    text = "\n".join(lines) + "\n"
    write_text(out_md, text)
    return text


def _parse_thesis(text: str) -> dict:
    out = {}
    for line in text.strip().splitlines():
        label, *vals = line.split()
        v = [float(x) for x in vals]
        out[label.replace("_", " ")] = {
            "val": dict(zip(_COLS, v[0::2])), "test": dict(zip(_COLS, v[1::2]))}
    return out


#: Table 3.1 of the thesis (×4, MSE loss): ``{row: {"val"|"test": {column: value}}}``.
#: OCR repairs: MSRCNN(5,d,r) val RMSE "13102" -> 3.102, MSRCNN(7,d,r) val OL>1 "32123" ->
#: 32.123 and test MAE "1129" -> 1.129, dropped decimal points ("2771", "2308", ...) restored.
TABLE_3_1 = _parse_thesis(_T31)
#: Table 3.2 of the thesis (MSRCNN(5,d,r), ×4, by training loss), same layout.
TABLE_3_2 = _parse_thesis(_T32)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def export_weights(run_dir, name: str, out_dir=None) -> dict:
    """Write the selected model of a training run as shipped weights.

    .. math:: \\theta^\\star = \\theta_{e^\\star}, \\quad
              e^\\star = \\arg\\min_e \\mathrm{MAE}_\\text{val}(\\theta_e)

    Parameters
    ----------
    run_dir : path-like
        ``out_dir`` of :func:`thesislib.depth.train.train` (holds ``best.pt``,
        ``history.json``).
    name : str
        File stem, e.g. ``"net-x4"``.
    out_dir : path-like, optional
        Target folder (default ``data/weights`` of the repository).

    Returns
    -------
    dict
        ``path``, ``size``, ``sha256``, ``epoch``, ``val``.

    Thesis: §3.4.1 (model selection on the validation set)
    """
    import torch

    from thesislib import data
    run = Path(run_dir)
    best = torch.load(run / "best.pt", map_location="cpu", weights_only=False)
    hist = json.loads((run / "history.json").read_text())
    out = Path(out_dir) if out_dir is not None else data.DATA_DIR / "weights"
    out.mkdir(parents=True, exist_ok=True)
    obj = {"model": {k: v.contiguous() for k, v in best["model"].items()},
           "spec": best["spec"], "scaling": best["scaling"], "epoch": best["epoch"],
           "val": best["val"], "config": best["config"], "history": hist["history"]}
    target = out / f"{name}.pt"
    save_torch(obj, target)
    return {"path": str(target), "size": target.stat().st_size, "sha256": _sha256(target),
            "epoch": best["epoch"], "val": best["val"]}


def _baseline(lr, f, method):
    from .baselines import upsample
    return upsample(lr, f, method)


#: The factors of Table 3.6 (noise-free Middlebury): the noise-free rows exist only there.
NOISE_FREE_FACTORS: tuple[int, ...] = (2, 4)


def evaluate_noisy(estimate, factors=(4,)) -> dict:
    """Noisy Middlebury (Art, Books, Moebius; the Park/Ferstl inputs): per scene and mean.

    .. math:: \\overline{m}_f = \\tfrac13 \\textstyle\\sum_{\\text{scene}} m\\big(\\hat t(s_f), t\\big),
              \\quad m \\in \\{\\mathrm{RMSE}, \\mathrm{MAE}, \\mathrm{OL}_{>1,5,10}\\}

    Parameters
    ----------
    estimate : callable
        ``estimate(lr, f) -> ndarray`` (full-size disparity pixels in and out).
    factors : sequence of int

    Returns
    -------
    dict
        ``{f: {"scenes": {scene: metrics}, "mean": metrics}}``.

    Thesis: §3.4.5.2, Table 3.7
    """
    from thesislib import data

    from .metrics import evaluate, mean_metrics
    samples = data.noisy_middlebury()
    out = {}
    for f in factors:
        scenes = {}
        for s in samples:
            est = estimate(s.inputs[f], f)
            scenes[s.name.split("/")[-1]] = evaluate(est, s.target, s.valid)
        out[int(f)] = {"scenes": scenes, "mean": mean_metrics(scenes.values())}
    return out


def evaluate_noise_free(estimate, factors=(4,)) -> dict:
    """Noise-free Middlebury (Teddy, Cones, Tsukuba, Venus): nearest down-sampling, per scene.

    The ground truth is cropped to a multiple of :math:`f`; the input is
    :math:`s = \\downarrow^{\\text{nearest}}_f t`; metrics over the valid pixels.

    .. math:: m\\big(\\hat t(\\downarrow_f t), t\\big) \\text{ over } V

    Parameters
    ----------
    estimate : callable
        ``estimate(lr, f) -> ndarray`` in the map's own disparity units.
    factors : sequence of int

    Returns
    -------
    dict
        ``{f: {"scenes": {scene: metrics}, "mean": metrics}}``.

    Thesis: §3.4.5.1, Table 3.6
    """
    from thesislib import data

    from .degradation import crop_to_multiple, downsample
    from .metrics import evaluate, mean_metrics
    out = {}
    for f in factors:
        scenes = {}
        for s in data.noise_free_middlebury():
            t = crop_to_multiple(s.disparity.astype(np.float64), f)
            v = crop_to_multiple(s.valid, f)
            est = estimate(downsample(t, f, "nearest"), f)
            scenes[s.name.split("/")[-1]] = evaluate(est, t, v)
        out[int(f)] = {"scenes": scenes, "mean": mean_metrics(scenes.values())}
    return out


def evaluate_weights(path) -> dict:
    """The network of a weights file on Tables 3.6 and 3.7 with the baselines beside it.

    .. math:: \\text{Net}, \\text{Bilinear}, \\text{Bicubic} \\times \\{\\text{3.6}, \\text{3.7}\\}

    Parameters
    ----------
    path : path-like
        Weights (:func:`export_weights`) or a ``best.pt``.

    Returns
    -------
    dict
        ``{"noisy": {method: ...}, "noise_free": {method: ...}, "factor": f}``;
        ``noise_free`` only at the factors of Table 3.6 (:data:`NOISE_FREE_FACTORS`: ×2, ×4;
        at ×16 the Tsukuba and Venus inputs, 18×24 pixels, are smaller than the network's
        receptive field).

    Thesis: §3.4.5, Tables 3.6, 3.7
    """
    from .inference import load_model, super_resolve
    model = load_model(path)
    f = model.factor

    def net(lr, k):
        return super_resolve(model, lr, k)

    methods = {"Net": net, "Bilinear": lambda lr, k: _baseline(lr, k, "bilinear"),
               "Bicubic": lambda lr, k: _baseline(lr, k, "bicubic")}
    res = {"factor": f, "noisy": {m: evaluate_noisy(fn, (f,)) for m, fn in methods.items()}}
    if f in NOISE_FREE_FACTORS:
        res["noise_free"] = {m: evaluate_noise_free(fn, (f,)) for m, fn in methods.items()}
    return res


def _row_cfg(base: dict, name: str, kwargs: dict, loss: dict, out: Path) -> dict:
    cfg = copy.deepcopy(base)
    model = {"name": name, **kwargs}
    width = cfg.pop("width", None)
    if width is not None and name != "SRCNN":
        model["width"] = width
    local_mean = cfg.pop("local_mean", 0)
    if local_mean:
        model["local_mean"] = local_mean
    cfg["model"] = model
    loss = dict(loss)
    if "eps" in loss:  # the thesis's eps is on the d/255 scale; convert to the network units
        scale = float(cfg.get("scaling", {}).get("scale", 255.0))
        loss["eps"] = loss["eps"] * 255.0 / scale
    cfg["loss"] = loss
    cfg["out_dir"] = str(out)
    return cfg


def run_tables(config, out_json, *, rows: str = "all") -> dict:
    """Tables 3.1 and 3.2 at a reduced scale: each row trained on the same budget.

    .. math:: \\forall \\text{row}: \\theta^\\star_\\text{row} = \\mathrm{train}(\\text{row},
              \\text{budget}), \\qquad (\\mathrm{val}, \\mathrm{test}) = m(\\theta^\\star_\\text{row})

    Parameters
    ----------
    config : path-like or dict
        A training config (see :mod:`thesislib.depth.train`) giving data, budget (``epochs``,
        ``batch_size``, ``patch_size``, ``max_steps_per_epoch``) and, optionally, ``width`` (the
        feature maps of every network, reduced from 64 to fit the CPU) and ``runs_dir``.
    out_json : path-like
        Results file, rewritten atomically after every row (a killed run keeps its rows and
        skips them when restarted).
    rows : {"all", "3.1", "3.2"}

    Returns
    -------
    dict
        ``{"3.1": {label: {"val": metrics, "test": metrics, "params": n, "seconds": s}},
        "3.2": {...}, "budget": {...}}``.

    Thesis: §3.4.1, Table 3.1; §3.4.2, Table 3.2
    """
    import yaml

    from .inference import load_model, super_resolve
    from .networks import count_parameters
    from .train import train
    if isinstance(config, dict):
        base = copy.deepcopy(config)
    else:
        text = Path(config).read_text()
        base = yaml.safe_load(text) if str(config).endswith((".yaml", ".yml")) \
            else json.loads(text)
    runs = Path(os.path.expandvars(str(base.pop("runs_dir", Path(out_json).with_suffix("")))))
    out_json = Path(out_json)
    res = json.loads(out_json.read_text()) if out_json.is_file() else {"3.1": {}, "3.2": {}}
    res["budget"] = {k: base.get(k) for k in ("epochs", "batch_size", "patch_size",
                                              "max_steps_per_epoch", "width", "factor",
                                              "patches_per_map", "val_size", "lr", "seed")}
    b = res["budget"]
    res["scale"] = (f"REDUCED from the thesis: every row {b['epochs']} epochs x "
                    f"{b['max_steps_per_epoch'] or 'all'} steps of {b['batch_size']} patches of "
                    f"{b['patch_size']}^2, {b['width'] or 'default'} feature maps, validation on "
                    f"{b['val_size']}^2 crops (thesis: 64 feature maps, epochs of 93 steps of 32 "
                    f"patches of 128^2 from 750 maps); test: noisy Middlebury x{b['factor']}, "
                    f"full size")
    out_json.parent.mkdir(parents=True, exist_ok=True)
    write_json(out_json, res)
    todo = []
    if rows in ("all", "3.1"):
        todo += [("3.1", lab, n, kw, {"name": "mse"}) for lab, n, kw in TABLE_3_1_ROWS]
    if rows in ("all", "3.2"):
        todo += [("3.2", lab, "MSRCNN", {"n": 5, "up": "d", "residual": True}, loss)
                 for lab, loss in TABLE_3_2_ROWS]
    done_by_cfg: dict = {}  # identical row configs (3.2's MSE row is 3.1's MSRCNN(5,d,r)) train once
    for table, label, name, kw, loss in todo:
        slug = "".join(c if c.isalnum() else "_" for c in f"{table}_{label}")
        cfg = _row_cfg(base, name, kw, loss, runs / slug)
        key = json.dumps({k: v for k, v in cfg.items() if k != "out_dir"}, sort_keys=True,
                         default=str)
        if label in res[table]:
            done_by_cfg.setdefault(key, (table, label))
            continue
        if key in done_by_cfg:
            src = done_by_cfg[key]
            res[table][label] = {**res[src[0]][src[1]], "same_as": f"Table {src[0]} {src[1]}"}
            write_json(out_json, res)
            continue
        done_by_cfg[key] = (table, label)
        t0 = time.time()
        r = train(cfg, progress=False)
        model = load_model(runs / slug / "best.pt")
        test = evaluate_noisy(lambda lr, f: super_resolve(model, lr, f), (cfg["factor"],))
        res[table][label] = {"val": r["best"], "test": test[cfg["factor"]]["mean"],
                             "params": count_parameters(model), "best_epoch": r["best_epoch"],
                             "seconds": round(time.time() - t0, 1)}
        write_json(out_json, res)
        print(f"{table} {label}: val MAE {r['best']['MAE']:.3f}, test MAE "
              f"{res[table][label]['test']['MAE']:.3f}", flush=True)
    return res


def _degradation_label(vd) -> str:
    if not vd:
        return "benchmark noise"
    noise = vd.get("noise")
    return f"{vd.get('method', 'bicubic')} + {noise} noise" if noise else \
        f"{vd.get('method', 'bicubic')}, noise-free"


def _map_count(spec) -> str:
    """How many maps a ``train``/``val`` entry of a config names (see :func:`thesislib.depth.train.resolve_files`).

    .. math:: |\\{p_1, \\dots, p_M\\}| = M

    Parameters
    ----------
    spec : list of str or dict
        Explicit files, or ``{"dir": ..., "split": ..., "count": n}``.

    Returns
    -------
    str
        ``"M"``, or for a folder entry ``"n (<split>/, the first n)"`` / ``"all of <split>/"``.

    Thesis: §3.4 (750 training and 25 validation maps)
    """
    if isinstance(spec, dict):
        split = spec.get("split", "train")
        count = spec.get("count")
        return f"{int(count)} ({split}/, the first {int(count)})" if count is not None else f"all of {split}/"
    return str(len(spec))


def write_card(weights, eval_json, out_md, *, command: str, notes: str = "") -> str:
    r"""The model card of shipped weights: command, seed, data, epochs, wall time, metrics.

    .. math:: \text{card} = (\text{command}, \text{seed}, \text{data}, e^\star,
              \text{wall time}, m_\text{val}, m_\text{test})

    Parameters
    ----------
    weights : path-like
        File written by :func:`export_weights`.
    eval_json : path-like
        Output of ``evaluate`` (:func:`evaluate_weights`).
    out_md : path-like
        The card (Markdown), written atomically.
    command : str
        The exact command that produced the weights.
    notes : str
        What was reduced from the thesis and why.

    Returns
    -------
    str
        The card's text.

    Thesis: §3.4.1, §3.4.2, Tables 3.6, 3.7
    """
    import torch
    w = torch.load(weights, map_location="cpu", weights_only=False)
    ev = json.loads(Path(eval_json).read_text())
    cfg, hist = w["config"], w["history"]
    f = str(ev["factor"])
    fmt = _metric_cells
    lines = [f"# {Path(weights).stem}: {w['spec']['name']}({w['spec'].get('n')}, "
             f"{w['spec'].get('up')}{', r' if w['spec'].get('residual') else ''}) x{f}", "",
             f"- file: `data/weights/{Path(weights).name}` (sha256 in `data/MANIFEST.md`)",
             f"- command: `{command}`",
             f"- seed: {cfg['seed']}; loss: {cfg['loss']}; Adam lr {cfg['lr']}"
             f"{_schedule_text(cfg.get('lr_schedule'))}, batch "
             f"{cfg['batch_size']}, {cfg['patches_per_map']} random {cfg['patch_size']}^2 patches "
             f"per map per epoch; degradations: {cfg.get('degradations')}",
             f"- network: {w['spec']}, scaling {w['scaling']}",
             f"- data: {_map_count(cfg['train'])} training maps, {_map_count(cfg['val'])} validation maps "
             f"(Mitsuba renders, `thesislib.depth.render`), listed in the config",
             *_card_training_lines(w, len(hist), f"lowest validation {cfg['val_metric']}"), "",
             "## Metrics (RMSE, MAE in disparity px; OL>x in %)", "",
             "| set | RMSE | MAE | OL>1 | OL>5 | OL>10 |", "|---|---|---|---|---|---|",
             f"| validation (renders, x{f}, {_degradation_label(cfg.get('val_degradation'))}) | "
             f"{fmt(w['val'])} |"]
    labels = {"noisy": "noisy Middlebury (Table 3.7)",
              "noise_free": "noise-free Middlebury (Table 3.6, nearest input)"}
    tables = [t for t in labels if t in ev]  # noise-free: x2, x4 only
    for table in tables:
        for m, r in ev[table].items():
            lines.append(f"| {labels[table]}, {m} | {fmt(r[f]['mean'])} |")
    lines += ["", "Per scene (MAE):", ""]
    for table in tables:
        for m, r in ev[table].items():
            lines.append(f"- {table} {m}: " + ", ".join(
                f"{sc} {v['MAE']:.3f}" for sc, v in r[f]["scenes"].items()))
    return _finish_card(lines, notes, out_md)


def main(argv=None) -> int:
    """Command line (see the module docstring).

    .. math:: \\text{command} \\mapsto \\text{files under data/}

    Parameters
    ----------
    argv : list of str, optional

    Returns
    -------
    int

    Thesis: §3.4.1–3.4.5
    """
    ap = argparse.ArgumentParser(prog="python -m thesislib.depth.experiments")
    sub = ap.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("export")
    e.add_argument("--run", required=True)
    e.add_argument("--name", required=True)
    e.add_argument("--out", default=None)
    v = sub.add_parser("evaluate")
    v.add_argument("--weights", required=True)
    v.add_argument("--out", required=True)
    t = sub.add_parser("tables")
    t.add_argument("--config", required=True)
    t.add_argument("--out", required=True)
    t.add_argument("--rows", default="all", choices=["all", "3.1", "3.2"])
    args = ap.parse_args(argv)
    import torch
    torch.set_num_threads(int(os.environ.get("THESISLIB_THREADS", "1")))
    if args.cmd == "export":
        print(json.dumps(export_weights(args.run, args.name, args.out), indent=1))
    elif args.cmd == "evaluate":
        res = evaluate_weights(args.weights)
        write_json(args.out, res)
        for table in ("noisy", "noise_free"):
            for m, r in res.get(table, {}).items():
                print(table, m, json.dumps({k: round(x, 3) for k, x in
                                            r[res["factor"]]["mean"].items()}))
    else:
        run_tables(args.config, args.out, rows=args.rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
