r"""Tune the variational baseline on synthetic validation maps and evaluate it on Tables 3.6-3.7.

``python -m thesislib.depth.run_baselines`` writes ``data/results/depth_baselines.json`` (atomically,
after every table and factor; a rerun with the same settings resumes).  Validation data are
random piecewise-planar disparity maps (:func:`thesislib.depth.baselines.piecewise_planar_disparity`)
degraded as each benchmark's inputs, never the test scenes.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from thesislib.atomic import write_json
from thesislib.depth.baselines import huber_sr, piecewise_planar_disparity

__all__ = ["tune_huber_sr", "main", "RESULTS_FILE"]

#: Where :func:`main` writes the tuned weights and the benchmark results.
RESULTS_FILE = "results/depth_baselines.json"
_VAL = {"3.6": dict(d_range=(5.0, 55.0), method="nearest", noise=None, factors=(2, 4),
                    alphas=(0.004, 0.016, 0.0625, 0.25)),
        "3.7": dict(d_range=(70.0, 220.0), method="bicubic", noise="benchmark",
                    factors=(2, 4, 8, 16), alphas=(0.25, 1.0, 4.0, 16.0))}


def _validation_set(table: str, factor: int, n_maps: int, shape: tuple[int, int],
                    seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(low-res input, ground truth) pairs of synthetic maps degraded as the benchmark's."""
    from thesislib.depth.degradation import degrade
    cfg = _VAL[table]
    out = []
    for k in range(n_maps):
        gen = np.random.default_rng([seed, k, factor])
        t = piecewise_planar_disparity(shape, gen, d_range=cfg["d_range"])
        lr = degrade(t, factor, cfg["noise"], gen, method=cfg["method"],
                     quantize=cfg["noise"] is not None)
        out.append((lr, t))
    return out


def tune_huber_sr(pairs: list[tuple[np.ndarray, np.ndarray]], factor: int, *,
                  method: str = "bicubic", n_iter: int = 150,
                  alphas: tuple[float, ...] = (0.125, 0.5, 2.0, 8.0)) -> tuple[dict, list]:
    r"""Choose :math:`(\alpha, \varepsilon)` of :func:`huber_sr` by the validation MAE.

    .. math:: (\alpha^*, \varepsilon^*) = \arg\min_{\alpha,\varepsilon}\;
              \frac1S\sum_{s} \operatorname{MAE}\big(u_{\alpha,\varepsilon}(f_s), t_s\big)

    Coarse to fine: :math:`\alpha` on the grid ``alphas`` (:math:`\varepsilon = 1`), then
    :math:`\alpha^* \cdot \{1/2, 1/\sqrt2, \sqrt2, 2\}`, then :math:`\varepsilon \in \{1/4, 4\}`;
    :math:`\lambda = 1` throughout (only the ratio of the weights matters).

    Parameters
    ----------
    pairs : list of (f, t)
        Validation inputs and ground truths (never the test scenes).
    factor : {2, 4, 8, 16}
        Factor :math:`f`.
    method : str
        Down-sampling of the data term.
    n_iter : int
        Iterations per solve (use the same as on the test scenes).
    alphas : tuple of float
        First grid of :math:`\alpha`.

    Returns
    -------
    (best, scores)
        ``best = {"lam", "alpha", "eps", "MAE", "RMSE"}`` and every tried setting's scores.

    Raises
    ------
    ValueError
        If ``pairs`` is empty.

    Thesis: §3.4 (model selection on a validation set of synthetic maps)
    """
    from thesislib.depth.metrics import evaluate, mean_metrics
    if not pairs:
        raise ValueError("tune_huber_sr: pairs is empty")
    scores: list[dict] = []
    seen: dict[tuple[float, float], dict] = {}

    def score(alpha: float, eps: float) -> dict:
        key = (round(alpha, 10), round(eps, 10))
        if key not in seen:
            m = mean_metrics(evaluate(huber_sr(f, factor, 1.0, alpha, eps, method=method,
                                               n_iter=n_iter, tol=None), t) for f, t in pairs)
            seen[key] = {"lam": 1.0, "alpha": alpha, "eps": eps, **m}
            scores.append(seen[key])
        return seen[key]

    best = min((score(a, 1.0) for a in alphas), key=lambda r: r["MAE"])
    a0 = best["alpha"]
    best = min([best] + [score(a0 * m, 1.0) for m in (0.5, 2 ** -0.5, 2 ** 0.5, 2.0)],
               key=lambda r: r["MAE"])
    best = min([best] + [score(best["alpha"], e) for e in (0.25, 4.0)], key=lambda r: r["MAE"])
    return dict(best), scores


def _test_scenes(table: str, factor: int) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """(name, low-res input, ground truth, valid) of the benchmark scenes of a table."""
    from thesislib import data
    from thesislib.depth.degradation import crop_to_multiple, downsample
    if table == "3.7":
        return [(p.name.split("/")[-1], p.inputs[factor].astype(np.float64),
                 p.target.astype(np.float64), p.valid) for p in data.noisy_middlebury()]
    out = []
    for s in data.noise_free_middlebury():
        t = np.asarray(crop_to_multiple(s.disparity, factor), dtype=np.float64)
        out.append((s.name.split("/")[-1], downsample(t, factor, "nearest"), t,
                    np.asarray(crop_to_multiple(s.valid, factor))))
    return out


def main(argv: list[str] | None = None) -> dict:
    r"""CLI: tune :func:`huber_sr` on synthetic validation maps, evaluate on Tables 3.6–3.7.

    ``python -m thesislib.depth.run_baselines [--out data/results/depth_baselines.json]``.  For
    each table and factor: :math:`(\alpha, \varepsilon)` by :func:`tune_huber_sr` on
    ``--val-maps`` random :func:`piecewise_planar_disparity` maps (Table 3.7: 70–220 px,
    bicubic down-sampling, benchmark noise, 8-bit rounding; Table 3.6: 5–55 px, nearest
    down-sampling, no noise), then the metrics of Eq. (3.37)–(3.39) on the benchmark scenes.
    The JSON is rewritten atomically after every (table, factor) and a rerun skips what is
    done (same settings), so a killed run resumes.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    dict
        The results written.

    Thesis: §3.4.5.1, Table 3.6; §3.4.5.2, Table 3.7
    """
    import argparse
    import json
    import sys
    import time
    from pathlib import Path

    from thesislib.depth.metrics import evaluate, mean_metrics
    ap = argparse.ArgumentParser(prog="python -m thesislib.depth.run_baselines",
                                 description=main.__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="output JSON (default data/" + RESULTS_FILE + ")")
    ap.add_argument("--tables", nargs="+", default=["3.6", "3.7"], choices=["3.6", "3.7"])
    ap.add_argument("--factors", nargs="+", type=int, default=None)
    ap.add_argument("--n-iter", type=int, default=150)
    ap.add_argument("--val-maps", type=int, default=2)
    ap.add_argument("--val-shape", nargs=2, type=int, default=[256, 320])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-test", action="store_true", help="tune only (no benchmark scenes)")
    args = ap.parse_args(argv)
    from thesislib import data
    out = Path(args.out) if args.out else data.data_dir() / RESULTS_FILE
    settings = {"n_iter": args.n_iter, "val_maps": args.val_maps,
                "val_shape": list(args.val_shape), "seed": args.seed, "lam": 1.0,
                "model": "huber_sr"}
    res = json.loads(out.read_text()) if out.exists() else {}
    if res.get("settings") != settings:
        res = {"settings": settings, "tables": {}}
    res["command"] = "python -m thesislib.depth.run_baselines " + " ".join(
        sys.argv[1:] if argv is None else argv)
    for table in args.tables:
        cfg = _VAL[table]
        for factor in (args.factors or cfg["factors"]):
            if factor not in cfg["factors"]:
                continue
            key = str(factor)
            if key in res["tables"].get(table, {}) and \
                    ("test" in res["tables"][table][key] or args.no_test):
                print(f"Table {table} x{factor}: done, skipped", flush=True)
                continue
            t0 = time.time()
            pairs = _validation_set(table, factor, args.val_maps, tuple(args.val_shape),
                                    args.seed)
            best, scores = tune_huber_sr(pairs, factor, method=cfg["method"],
                                         n_iter=args.n_iter, alphas=cfg["alphas"])
            entry = {"params": {k: best[k] for k in ("lam", "alpha", "eps")},
                     "command": res["command"],
                     "validation": {"best": best, "scores": scores,
                                    "wall_s": round(time.time() - t0, 1)}}
            print(f"Table {table} x{factor}: alpha={best['alpha']:.4g} eps={best['eps']:.4g} "
                  f"val MAE {best['MAE']:.3f} ({time.time() - t0:.0f} s)", flush=True)
            if not args.no_test:
                t1 = time.time()
                per_scene = {}
                for name, lr, t, valid in _test_scenes(table, factor):
                    u = huber_sr(lr, factor, 1.0, best["alpha"], best["eps"],
                                 method=cfg["method"], n_iter=args.n_iter, tol=None)
                    per_scene[name] = evaluate(u, t, valid)
                    print(f"    {name}: MAE {per_scene[name]['MAE']:.3f}", flush=True)
                entry["test"] = {"per_scene": per_scene,
                                 "mean": mean_metrics(per_scene.values()),
                                 "wall_s": round(time.time() - t1, 1)}
            res = _merge_write(out, res, table, key, entry)
    return res


def _merge_write(out: Any, res: dict, table: str, key: str, entry: dict) -> dict:
    """Add one (table, factor) entry to the file as it is *now* and write it atomically.

    Re-reading right before the write lets several runs (e.g. one per factor, started in
    parallel) share one results file without dropping each other's entries.
    """
    import json
    if out.exists():
        disk = json.loads(out.read_text())
        if disk.get("settings") == res["settings"]:
            for t, rows in disk.get("tables", {}).items():
                for k, v in rows.items():
                    res["tables"].setdefault(t, {}).setdefault(k, v)
    res["tables"].setdefault(table, {})[key] = entry
    write_json(out, res, sort_keys=True)
    return res


if __name__ == "__main__":
    main()
