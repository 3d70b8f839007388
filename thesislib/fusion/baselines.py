"""VolFus and TV-L1 on the ModelNet10 test subset: Tables 4.4 (views) and 4.6 (noise) beside the thesis.

Reads the dataset files of :mod:`thesislib.fusion.dataset` (ground-truth TSDFs and the noise-free
renders of the six input views of each shape), draws the inputs of every setting from them with
the shape's seed (nested views, Eq. 4.21 noise), fuses with VolFus and TV-L1 and averages MAE,
RMSE (mm) and the Jaccard index over the shapes. TV-L1's :math:`\\lambda` is chosen per resolution
by grid search on validation shapes (the first train shapes of each class; the thesis: "tuned on
the validation set using grid search"), by MAE at the default setting (4 views, :math:`\\sigma` = 0.02).

Writes ``data/results/fusion/baselines.json`` (atomically, after every shape: an interrupted run
resumes from it) and, for the notebook's Fig. 4.30, the 64^3 TSDFs of one test shape
(``fig4_30.npz``, float16).

Reduced from the thesis (2 cores): ModelNet10 chair + desk instead of 10 ModelNet40 categories,
10 test shapes per class instead of 20, 32^3 and 64^3 instead of 64^3-256^3, TV-L1 with
:data:`N_ITER` = 150 iterations from the VolFus start instead of 700 (the MAE changes by < 1% from
150 to 300 iterations on validation shapes; the JSON records the check).

CLI::

    python -m thesislib.fusion.baselines [--root CACHE] [--out data/results/fusion] [--tvl1-shapes 5]

Thesis: §4.4.4.4, Tables 4.4 and 4.6
"""
from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from thesislib.atomic import write_json
from thesislib.fusion import dataset as _ds
from thesislib.fusion import encodings as _enc
from thesislib.fusion import evaluate as _ev
from thesislib.fusion import metrics as _metrics
from thesislib.fusion import tvl1 as _tvl1
from thesislib.fusion import views as _views

__all__ = ["VIEW_COUNTS", "NOISE_LEVELS", "RESOLUTIONS", "LAMBDAS", "N_ITER", "THESIS",
           "settings", "sample_inputs", "fuse_sample", "tune_lambda", "run", "main"]

#: Table 4.4 columns and Table 4.6 columns.
VIEW_COUNTS = (1, 2, 4, 6)
NOISE_LEVELS = (0.0, 0.01, 0.02, 0.03)

RESOLUTIONS = (32, 64)

#: Grid of the TV-L1 data weight.
LAMBDAS = (0.5, 1.0, 2.0, 4.0)

#: TV-L1 iterations (thesis: 700).
N_ITER = 150

#: The thesis's numbers (MAE mm, RMSE mm, Jaccard) at 64^3 (Tables 4.2/4.4; Table 4.6 is missing
#: from the OCR text, whose prose gives OctNetFusion's MAE 0.274 -> 0.374 mm for sigma 0 -> 0.03).
THESIS = {
    "table_4_4": {"64": {
        "volfus": {"1": [59.295, 103.708, 0.135], "2": [15.626, 47.227, 0.355], "4": [4.136, 17.408, 0.683],
                   "6": [3.171, 13.649, 0.720]},
        "tvl1": {"1": [48.345, 80.406, 0.119], "2": [13.267, 38.081, 0.048], "4": [3.899, 16.888, 0.674],
                 "6": [2.905, 13.021, 0.710]}}},
    "table_4_6_text": "Table 4.6 numbers are not in the OCR text; prose: VolFus MAE grows by > 0.5 mm and TV-L1 "
                      "by > 0.2 mm from sigma 0 to 0.03 (at 256^3), Jaccard drops by > 24% / > 22%.",
}


def settings() -> list[tuple[int, float]]:
    """The (views, noise) settings of Tables 4.4 and 4.6 (the default (4, 0.02) once).

    .. math:: \\{(N, 0.02) : N \\in \\{1,2,4,6\\}\\} \\cup \\{(4, \\sigma) : \\sigma \\in \\{0, .01, .02, .03\\}\\}

    Returns
    -------
    list of (int, float)

    Thesis: Tables 4.4 and 4.6
    """
    out = [(n, 0.02) for n in VIEW_COUNTS]
    out += [(4, s) for s in NOISE_LEVELS if s != 0.02]
    return out


def sample_inputs(sample: dict, n_views: int, sigma: float):
    """Noisy input depth maps and cameras of one dataset sample for a setting.

    .. math:: d_n^{(i)} = d^{(i)}(1 + \\mathcal{N}(0, \\sigma^2)), \\quad i \\in \\text{input\\_view\\_indices}(N, s)

    Parameters
    ----------
    sample : dict
        From :func:`thesislib.fusion.dataset.load_sample`.
    n_views : int
        :math:`N \\le 6`.
    sigma : float
        :math:`\\sigma`.

    Returns
    -------
    (depths (N, H, W) float32, list of Camera)

    Raises
    ------
    ValueError
        If ``n_views`` exceeds the stored views.

    Thesis: §4.4.4.4, Eq. (4.21)
    """
    meta = sample["meta"]
    idx = np.asarray(meta["views"])
    want = _views.input_view_indices(n_views, meta["sample_seed"])
    if not np.isin(want, idx).all():
        raise ValueError(f"n_views: the sample stores {len(idx)} views, got {n_views}")
    sub = np.isin(idx, want)
    cams = _sphere()
    depths = _ev.noisy_inputs(sample["depths"].numpy()[sub], sigma, meta["sample_seed"])
    return depths, [cams[k] for k in idx[sub]]


@functools.lru_cache(maxsize=1)
def _sphere() -> tuple:
    return tuple(_views.sphere_cameras(_views.N_GT_VIEWS))


def fuse_sample(depths, cams, resolution: int, lam: float | None, n_iter: int = N_ITER) -> dict:
    """VolFus and (if ``lam``) TV-L1 of one input set.

    .. math:: f_{\\text{VolFus}} = \\mathrm{tsdf}(d), \\qquad f_{\\text{TV-L1}} = \\arg\\min_u \\mathrm{TV}(u)
              + \\lambda \\sum_k h_k |u - c_k|

    Parameters
    ----------
    depths, cams
        From :func:`sample_inputs`.
    resolution : int
        :math:`R`.
    lam : float or None
        TV-L1 weight; None skips TV-L1.
    n_iter : int
        TV-L1 iterations.

    Returns
    -------
    dict
        ``{"volfus": Tensor, "tvl1": Tensor}`` (TSDFs in metres).

    Thesis: §4.4.4.4 (the two baselines)
    """
    vf, _ = _enc.tsdf(depths, cams, resolution)
    out = {"volfus": vf}
    if lam is not None:
        hist = _enc.tsdf_histogram(depths, cams, resolution).to(torch.float64)
        out["tvl1"] = _tvl1.tvl1_histogram(hist, _enc.histogram_centers(resolution), lam, n_iter, u0=vf)
    return out


def _dense(o) -> torch.Tensor:
    from thesislib.octree import fast

    return fast.to_dense(o)[0, 0].to(torch.float64)


def tune_lambda(files, resolution: int, lambdas=LAMBDAS, n_iter: int = N_ITER, log=print) -> dict:
    """Grid search of TV-L1's :math:`\\lambda` by mean MAE on validation shapes (4 views, sigma 0.02).

    .. math:: \\lambda^\\star = \\arg\\min_{\\lambda \\in \\Lambda} \\frac{1}{|V|} \\sum_{s \\in V}
              \\mathrm{MAE}(f_\\lambda(s), t(s))

    Parameters
    ----------
    files : sequence of path
        Validation dataset files.
    resolution : int
    lambdas : sequence of float
    n_iter : int
    log : callable

    Returns
    -------
    dict
        ``{"lambda": best, "mae": {lam: mean MAE}, "mae_300": MAE of the best at 2 n_iter}``.

    Thesis: §4.4.4.4 ("tuned on the validation set using grid search")
    """
    maes = {float(l): [] for l in lambdas}
    long = []
    cache = []
    for f in files:
        s = _ds.load_sample(f)
        d, cams = sample_inputs(s, 4, 0.02)
        t = _dense(s["target"][resolution])
        vf, _ = _enc.tsdf(d, cams, resolution)
        hist = _enc.tsdf_histogram(d, cams, resolution).to(torch.float64)
        cache.append((t, vf, hist))
        for lam in lambdas:
            u = _tvl1.tvl1_histogram(hist, _enc.histogram_centers(resolution), float(lam), n_iter, u0=vf)
            maes[float(lam)].append(_metrics.mae_mm(u, t))
        log(f"tune R={resolution} {Path(f).stem}: " + ", ".join(f"{l}:{maes[l][-1]:.2f}" for l in maes))
    mean = {l: float(np.mean(v)) for l, v in maes.items()}
    best = min(mean, key=mean.get)
    for t, vf, hist in cache:
        u = _tvl1.tvl1_histogram(hist, _enc.histogram_centers(resolution), best, 2 * n_iter, u0=vf)
        long.append(_metrics.mae_mm(u, t))
    return {"lambda": best, "mae": {str(k): v for k, v in mean.items()},
            "mae_best": mean[best], f"mae_best_{2 * n_iter}_iterations": float(np.mean(long)),
            "shapes": [Path(f).stem for f in files]}


def _summary(per_shape: dict) -> dict:
    """Means over shapes: {R: {method: {"N,sigma": [mae, rmse, iou, n_shapes]}}}."""
    acc: dict = {}
    for rec in per_shape.values():
        for key, val in rec["metrics"].items():
            r, method, setting = key.split("|")
            acc.setdefault(r, {}).setdefault(method, {}).setdefault(setting, []).append(val)
    return {r: {m: {s: [float(np.mean([v[0] for v in vals])), float(np.mean([v[1] for v in vals])),
                        float(np.mean([v[2] for v in vals])), len(vals)] for s, vals in ms.items()}
                for m, ms in methods.items()} for r, methods in acc.items()}


def run(root=None, out="data/results/fusion", n_val: int = 2, tvl1_shapes: int = 5, log=print, *,
        n_test: int | None = None,
        resolutions=RESOLUTIONS, lambdas=LAMBDAS, n_iter: int = N_ITER) -> dict:
    """Tune, fuse every test shape in every setting, write the JSON (see the module docstring).

    .. math:: \\overline{\\mathrm{MAE}}_{R, m, (N, \\sigma)} = \\frac{1}{|T|} \\sum_{s \\in T} \\mathrm{MAE}(f_m(s), t(s))

    Parameters
    ----------
    root : path-like, optional
        Dataset root (default :func:`thesislib.fusion.dataset.default_root`).
    out : path-like
        Output folder.
    n_val : int
        Validation shapes per class (first train shapes).
    tvl1_shapes : int
        Test shapes per class that also get TV-L1 (VolFus runs on all).
    log : callable
    n_test : int, optional
        Test shapes per class (default all).
    resolutions, lambdas, n_iter
        Grid sizes, the :math:`\\lambda` grid and the TV-L1 iterations (defaults: the module constants).

    Returns
    -------
    dict
        The JSON content.

    Raises
    ------
    ValueError
        If no test files exist.

    Thesis: §4.4.4.4, Tables 4.4 and 4.6
    """
    out = Path(out)
    path = out / "baselines.json"
    state = json.loads(path.read_text()) if path.is_file() else {}
    test = _ds.list_samples(root, "test")
    if n_test is not None:
        test = [f for c in sorted({f.parent.name for f in test}) for f in _ds.list_samples(root, "test", [c])[:n_test]]
    if not test:
        raise ValueError(f"root: no test dataset files under {root or _ds.default_root()}")
    classes = sorted({f.parent.name for f in test})
    if "tuning" not in state:
        val = [f for c in classes for f in _ds.list_samples(root, "train", [c])[:n_val]]
        state["tuning"] = {str(r): tune_lambda(val, r, lambdas, n_iter, log=log) for r in resolutions}
        write_json(path, state, sort_keys=True)
    lam = {r: state["tuning"][str(r)]["lambda"] for r in resolutions}
    state.setdefault("per_shape", {})
    tv_names = {f.stem for c in classes for f in _ds.list_samples(root, "test", [c])[:tvl1_shapes]}
    for f in test:
        if f.stem in state["per_shape"]:
            continue
        t0 = time.perf_counter()
        s = _ds.load_sample(f)
        rec = {"cls": s["meta"]["cls"], "metrics": {}}
        for r in resolutions:
            t = _dense(s["target"][r])
            for n, sigma in settings():
                d, cams = sample_inputs(s, n, sigma)
                fused = fuse_sample(d, cams, r, lam[r] if f.stem in tv_names else None, n_iter)
                for m, u in fused.items():
                    mm = _metrics.fusion_metrics(u, t)
                    rec["metrics"][f"{r}|{m}|{n},{sigma}"] = [mm["mae"], mm["rmse"], mm["iou"]]
                if r == 64 and n == 4 and sigma == 0.02 and "fig4_30" not in state and s["meta"]["cls"] == "desk" \
                        and "tvl1" in fused:
                    np.savez_compressed(out / "fig4_30.npz", gt=t.numpy().astype(np.float16),
                                        volfus=fused["volfus"].numpy().astype(np.float16),
                                        tvl1=fused["tvl1"].numpy().astype(np.float16), resolution=np.int64(r))
                    state["fig4_30"] = {"shape": f.stem, "resolution": r, "n_views": 4, "sigma": 0.02}
        rec["seconds"] = time.perf_counter() - t0
        state["per_shape"][f.stem] = rec
        state["summary"] = _summary(state["per_shape"])
        state["settings"] = {"resolutions": list(resolutions), "views": list(VIEW_COUNTS),
                             "noise": list(NOISE_LEVELS), "n_iter": n_iter, "lambdas": list(lambdas),
                             "tvl1_shapes_per_class": tvl1_shapes, "test_shapes_per_class": n_test, "classes": classes,
                             "n_gt_views": _views.N_GT_VIEWS, "gt_image_scale": _ev.GT_IMAGE_SCALE,
                             "camera_radius_m": _views.RADIUS,
                             "command": "python -m thesislib.fusion.baselines", "dataset": _ds.CODE_VERSION}
        state["thesis"] = THESIS
        write_json(path, state, sort_keys=True)
        log(f"{f.stem} {rec['seconds']:.1f}s")
    return state


def main(argv=None) -> int:
    """CLI (see the module docstring).

    .. math:: \\text{dataset} \\to \\text{baselines.json}

    Parameters
    ----------
    argv : sequence of str, optional

    Returns
    -------
    int

    Thesis: Tables 4.4 and 4.6
    """
    ap = argparse.ArgumentParser(prog="python -m thesislib.fusion.baselines")
    ap.add_argument("--root", default=None)
    ap.add_argument("--out", default="data/results/fusion")
    ap.add_argument("--n-val", type=int, default=2)
    ap.add_argument("--tvl1-shapes", type=int, default=5)
    ap.add_argument("--n-test", type=int, default=None)
    ap.add_argument("--res", type=int, nargs="+", default=list(RESOLUTIONS))
    ap.add_argument("--lambdas", type=float, nargs="+", default=list(LAMBDAS))
    ap.add_argument("--n-iter", type=int, default=N_ITER)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    run(a.root, a.out, a.n_val, a.tvl1_shapes, log=lambda s: print(s, flush=True), n_test=a.n_test,
        resolutions=tuple(a.res), lambdas=tuple(a.lambdas), n_iter=a.n_iter)
    return 0


if __name__ == "__main__":
    sys.exit(main())
