"""Where a fusion network's error sits: splits, regions, levels and shapes (§4.4.4.4, Eq. 4.22).

``python -m thesislib.fusion.diagnose --weights data/fusion/octnetfusion-64.pt --out OUT.json`` runs a
trained OctNetFusion (test-time structures) on the training, validation and test shapes of the fusion
dataset and splits its mean absolute error (Eq. 4.22, the metric of the tables, over all N voxels)

.. math:: \\mathrm{MAE} = \\frac1N \\sum_i |f_i - t_i| = \\sum_{A} \\frac{|A|}{N}\\,\\mathrm{MAE}_A

over disjoint voxel sets :math:`A` of the ground truth: the band :math:`|t| < \\tau` (the
surface and its non-truncated neighbourhood), truncated free space :math:`t \\ge \\tau` and
truncated interior :math:`t \\le -\\tau`; and, across those, the voxels whose VolFus input is
:math:`-\\tau` (no view saw them in front of a surface: unobserved, or behind one). It also
reports the level-0 prediction alone (trilinearly upsampled to the finest grid), the VolFus
input's MAE on the same shapes, and the error share of gross voxels (:math:`|f - t| > \\tau/2`).
Comparing the training and test rows tells under- from over-fitting.

Thesis: §4.4.4.4, Eq. (4.22) (the metric; the breakdown is this library's analysis)
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from thesislib.atomic import write_json

__all__ = ["REGIONS", "error_breakdown", "diagnose_model", "main"]

#: The voxel sets of :func:`error_breakdown` (the first three partition the grid).
REGIONS = ("band", "free", "inside", "input_minus_tau")


def error_breakdown(f, t, x, tau: float) -> dict:
    """The MAE of a fused TSDF and the share of its absolute error in each region.

    .. math:: s_A = \\frac{\\sum_{i \\in A} |f_i - t_i|}{\\sum_i |f_i - t_i|}, \\qquad
              A \\in \\{|t| < \\tau,\\ t \\ge \\tau,\\ t \\le -\\tau,\\ x \\le -\\tau\\}

    Parameters
    ----------
    f, t, x : Tensor, same shape
        Estimate, ground truth and input (VolFus) TSDF, metres.
    tau : float
        Truncation in metres.

    Returns
    -------
    dict
        ``mae`` (mm), ``input_mae`` (mm, the input x as the estimate), ``fraction_<A>`` (|A|/N),
        ``share_<A>`` (s_A), ``share_gross`` (share of the voxels with :math:`|f - t| > \\tau/2`).
        The ``share_`` of band, free and inside sum to 1.

    Raises
    ------
    ValueError
        On a shape mismatch or a non-positive ``tau``.

    Thesis: §4.4.4.4, Eq. (4.22)
    """
    f, t, x = (torch.as_tensor(a, dtype=torch.float64) for a in (f, t, x))
    if not (f.shape == t.shape == x.shape):
        raise ValueError(f"f, t, x: need the same shape, got {tuple(f.shape)}, {tuple(t.shape)}, {tuple(x.shape)}")
    if not tau > 0:
        raise ValueError(f"tau: needs a positive truncation, got {tau}")
    e = (f - t).abs()
    tot = float(e.sum())
    eps = 1e-9 * tau
    sets = {"band": t.abs() < tau - eps, "free": t >= tau - eps, "inside": t <= -tau + eps,
            "input_minus_tau": x <= -tau + eps}
    out = {"mae": float(e.mean()) * 1000.0, "input_mae": float((x - t).abs().mean()) * 1000.0}
    for k, m in sets.items():
        out[f"fraction_{k}"] = float(m.double().mean())
        out[f"share_{k}"] = float(e[m].sum()) / tot if tot > 0 else 0.0
    out["share_gross"] = float(e[e > tau / 2].sum()) / tot if tot > 0 else 0.0
    return out


def diagnose_model(model, samples: Sequence[dict]) -> dict:
    """:func:`error_breakdown` of a network's finest level and of its level 0 alone, per shape and mean.

    .. math:: f = \\tau_R\\,\\mathrm{clip}(R_{L-1}, -1, 1), \\qquad
              f^{(0)} = \\mathrm{clip}\\bigl(\\mathrm{up}(\\tau_{r_0} \\mathrm{clip}(R_0, -1, 1)), -\\tau_R, \\tau_R\\bigr)

    (``up``: trilinear upsampling by :math:`R / r_0`).

    Parameters
    ----------
    model : OctNetFusion
        With a TSDF input (the input of the finest level is the VolFus TSDF / τ).
    samples : sequence of dict
        :func:`thesislib.fusion.train.dataset_samples` (TSDF encoding).

    Returns
    -------
    dict
        ``per_shape`` (name, cls, the breakdown, ``level0_mae``) and ``mean`` (means over shapes).

    Thesis: §4.4.4.4, Eq. (4.22); §4.4.4.1 (the coarse-to-fine levels)
    """
    from thesislib.fusion import grid as _grid

    if model.train_config.get("encoding", "tsdf") != "tsdf":
        raise ValueError("model: diagnose_model needs a network with TSDF input (the input is the VolFus TSDF)")
    r, r0 = model.resolutions[-1], model.resolutions[0]
    tau, tau0 = _grid.truncation(r), _grid.truncation(r0)
    rows = []
    for s in samples:
        out = model.predict([x[None] for x in s["inputs"]])
        f = model.reconstruction(out.final.dense[0, 0]).double() * tau
        f0 = F.interpolate(model.reconstruction(out.levels[0].dense).double() * tau0, scale_factor=r // r0,
                           mode="trilinear", align_corners=False)[0, 0].clamp(-tau, tau)
        t, x = s["tsdf_m"], s["inputs"][-1][0].double() * tau
        row = dict(name=s["name"], cls=s.get("cls", ""), **error_breakdown(f, t, x, tau))
        row["level0_mae"] = float((f0 - t).abs().mean()) * 1000.0
        rows.append(row)
    keys = [k for k in rows[0] if k not in ("name", "cls")]
    mean = {k: float(np.mean([row[k] for row in rows])) for k in keys}
    maes = sorted((row["mae"] for row in rows), reverse=True)
    mean["share_of_sum_worst_quarter"] = float(sum(maes[:max(1, len(maes) // 4)]) / sum(maes))
    mean["median_mae"] = float(np.median(maes))
    return dict(per_shape=rows, mean=mean, n_shapes=len(rows))


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: the breakdown of one or more weight files on the train / validation / test shapes.

    .. math:: \\{\\mathrm{MAE}, s_A\\}_{\\text{weights} \\times \\text{split}}

    Parameters
    ----------
    argv : sequence of str, optional

    Returns
    -------
    int
        Exit status.

    Thesis: §4.4.4.4
    """
    from thesislib.fusion import dataset as _ds
    from thesislib.fusion import train as _tr

    ap = argparse.ArgumentParser(prog="python -m thesislib.fusion.diagnose", description=__doc__.split("\n")[0])
    ap.add_argument("--weights", nargs="+", required=True)
    ap.add_argument("--classes", nargs="*", default=["chair", "desk"])
    ap.add_argument("--per-class", type=int, default=50, help="training-split shapes per class (validation included)")
    ap.add_argument("--n-val", type=int, default=10, help="the last N of them per class: validation")
    ap.add_argument("--out", required=True)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    models = {Path(w).stem: _tr.load_weights(w) for w in a.weights}
    levels = {tuple(m.resolutions) for m in models.values()}
    if len(levels) != 1:
        raise ValueError(f"--weights: need networks with the same levels, got {sorted(levels)}")
    levels = list(levels.pop())
    tr_files, val_files = _tr.holdout_split(_ds.list_samples(None, "train", a.classes), a.n_val, a.per_class)
    splits = {"train": tr_files, "val": val_files, "test": _ds.list_samples(None, "test", a.classes)}
    res = dict(weights={k: str(w) for k, w in zip(models, a.weights)}, levels=levels,
               splits={k: [Path(f).stem for f in v] for k, v in splits.items()}, results={})
    for split, files in splits.items():
        samples = _tr.dataset_samples(split if split != "val" else "train", levels, "tsdf", files=files)
        for name, m in models.items():
            d = diagnose_model(m, samples)
            res["results"].setdefault(name, {})[split] = d
            print(name, split, {k: round(v, 3) for k, v in d["mean"].items()}, flush=True)
        write_json(a.out, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
