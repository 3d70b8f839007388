"""Stage-wise training of OctNetFusion, coarse to fine (§4.4.4.4): data, loop, checkpoints, CLI.

``python -m thesislib.fusion.train --levels 16 32 --encoding tsdf --epochs 10 6 --out data/fusion/octnetfusion-32.pt``
trains :class:`thesislib.fusion.octnetfusion.OctNetFusion` stage by stage: stage k (k = 1..L)
runs levels 0..k-1 and minimises the sum of their losses (ℓ1 on the TSDF, Eq. §4.4.4.3) with
Adam and weight decay 10⁻⁴; before stage k >= 2 level k-1 is initialised with the weights of
level k-2 (§4.4.4.4), level 0 with He's scheme. Structures come from the ground truth during
training (teacher forcing) and from the prediction at test time.

* **Data.** The fusion dataset of :mod:`thesislib.fusion.dataset` (targets and encodings at
  32³/64³, TSDF in metres) or, with ``--data analytic``, random spheres and boxes with their
  exact TSDF and a noisy, partially observed TSDF as input. The network sees TSDFs divided by
  the truncation of their level (values in [-1, 1], :func:`normalize_encoding`); a level below
  the dataset's coarsest resolution gets 2³ average pools of the next finer one.
* **Checkpoints** (model, optimiser, stage, epoch, position in the epoch, history, elapsed
  time) are written atomically every ``--ckpt-every`` steps and at every epoch end to
  ``--ckpt-dir`` (default ``$THESISLIB_CACHE/fusion-runs``); rerunning the same command resumes
  (the batch order of (stage, epoch) is a permutation seeded by (seed, stage, epoch)).
* The final weights (state dict, config, history, wall time) go to ``--out``.

Thesis: §4.4.4.4 (Experimental Set-Up: batch 4, Adam 10⁻⁴, ℓ1 + weight decay 10⁻⁴, 50/25/25 epochs
stage-wise, He initialisation of the first stage, later stages from the previous one)
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from thesislib.fusion import octnetfusion as onf
from thesislib.octree import fast
from thesislib.octree import train as _octree_train
from thesislib.atomic import save_torch, write_json
from thesislib.learning.optim import cosine_anneal
from thesislib.octree.train import batch_order

from thesislib.fusion.encodings import CHANNELS, ENCODINGS


# ----------------------------------------------------------------------------- data
def normalize_encoding(x: torch.Tensor, encoding: str, truncation: float) -> torch.Tensor:
    """An input encoding in network units: distances divided by the truncation τ.

    .. math:: \\mathrm{tsdf} / \\tau \\in [-1, 1], \\quad (\\mathrm{tdf}/\\tau, o), \\quad o, \\quad
              h / \\max(1, \\textstyle\\sum_b h_b)

    (the histogram's votes are divided by the number of votes of the voxel, so it is a
    distribution over the 10 bins where observed).

    Parameters
    ----------
    x : Tensor, shape (C, R, R, R)
        The encoding in the dataset's units (metres).
    encoding : {"occ", "tdf_occ", "tsdf", "hist"}
    truncation : float
        τ in metres (:func:`thesislib.fusion.grid.truncation`).

    Returns
    -------
    Tensor float32, shape (C, R, R, R)

    Raises
    ------
    ValueError
        On an unknown encoding or a channel count that does not match it.

    Thesis: §4.4.4.2, Eq. (4.19)-(4.20); original code: inputs and targets multiplied by 1/τ
    """
    if encoding not in ENCODINGS:
        raise ValueError(f"normalize_encoding: encoding must be one of {ENCODINGS}, got {encoding!r}")
    x = torch.as_tensor(x, dtype=torch.float32)
    if x.dim() != 4 or x.shape[0] != CHANNELS[encoding]:
        raise ValueError(f"normalize_encoding: x needs shape ({CHANNELS[encoding]}, R, R, R) for {encoding!r}, "
                         f"got {tuple(x.shape)}")
    if encoding == "tsdf":
        return (x / truncation).clamp(-1, 1)
    if encoding == "tdf_occ":
        return torch.cat([(x[:1] / truncation).clamp(0, 1), x[1:]])
    if encoding == "hist":
        return x / x.sum(0, keepdim=True).clamp(min=1.0)
    return x


def _pyramid(finest: dict[int, torch.Tensor], resolutions: Sequence[int]) -> list[torch.Tensor]:
    """Tensors (C, r, r, r) at every resolution: stored ones, or 2³ average pools of the next finer."""
    out = {}
    for r in sorted(resolutions, reverse=True):
        if r in finest:
            out[r] = finest[r]
        elif 2 * r in out:
            out[r] = F.avg_pool3d(out[2 * r][None], 2)[0]
        elif 2 * r in finest:
            out[r] = F.avg_pool3d(finest[2 * r][None], 2)[0]
        else:
            raise ValueError(f"resolution {r}: neither it nor {2 * r} is in the sample (has {sorted(finest)})")
    return [out[r] for r in resolutions]


def dataset_samples(split: str, resolutions: Sequence[int], encoding: str = "tsdf",
                    classes: Sequence[str] | None = None, root=None, limit: int | None = None,
                    files: Sequence | None = None) -> list[dict]:
    """The fusion dataset's samples as per-level dense network inputs and targets.

    Level r's target is :math:`T_r / \\tau_r` (the ground-truth TSDF in units of its truncation;
    a level coarser than the stored ones is the 2³ average pool of the next finer level). The
    inputs are those of the test-time pass (:func:`thesislib.fusion.octnetfusion.fuse`): the
    normalised encoding (:func:`normalize_encoding`) at the finest level :math:`R = r_{L-1}` only,
    and its 2³ average pools for every coarser level, even where the sample stores that level.
    (A stored coarser encoding is in units of its own, twice as large, truncation and integrates
    the views on its own grid; feeding it in training or evaluation but the pools at test time
    gave the 64³ evaluation of the 32³ weights an input unlike the one of ``fuse``.)

    .. math:: (X_l, T_l)_{l = 0..L-1}, \\qquad X_{L-1} = \\mathrm{enc}_R / \\tau_R, \\quad
              X_l = \\mathrm{avgpool}_{2^3}(X_{l+1}), \\qquad T_l = \\mathrm{tsdf}_{r_l} / \\tau_{r_l}

    Parameters
    ----------
    split : str
        ``"train"`` or ``"test"``.
    resolutions : sequence of int
        The network's levels.
    encoding : {"occ", "tdf_occ", "tsdf", "hist"}
    classes : sequence of str, optional
    root : path-like, optional
        Dataset root (default: the dataset module's).
    limit : int, optional
        At most this many samples.
    files : sequence of path-like, optional
        These dataset files instead of the split's (e.g. one part of :func:`holdout_split`).

    Returns
    -------
    list of dict
        ``{"name", "inputs": [Tensor (C, r, r, r)], "targets": [Tensor (1, r, r, r)], "tsdf_m": Tensor (R, R, R)}``
        (``tsdf_m``: the finest ground truth in metres).

    Raises
    ------
    ValueError
        If no file exists for the split.

    Thesis: §4.4.4.4 (ModelNet training and test shapes), Table 4.2 (encodings)
    """
    from thesislib.fusion import dataset as _ds
    from thesislib.fusion import grid as _grid

    files = _ds.list_samples(root, split, classes) if files is None else [Path(f) for f in files]
    if not files:
        raise ValueError(f"dataset_samples: no dataset files for split {split!r} (classes {classes})")
    out = []
    for p in files[:limit]:
        s = _ds.load_sample(p)
        tg = {int(r): fast.to_dense(o)[0] / _grid.truncation(int(r)) for r, o in s["target"].items()}
        rmax = max(resolutions)
        src = next((r for r in (rmax, 2 * rmax) if r in s["inputs"]), None)
        if src is None:
            raise ValueError(f"dataset_samples: {p} stores the inputs at {sorted(s['inputs'])}, neither at the "
                             f"finest level {rmax} of resolutions {list(resolutions)} nor at {2 * rmax}")
        xs = {src: normalize_encoding(fast.to_dense(s["inputs"][src][encoding])[0], encoding, _grid.truncation(src))}
        out.append(dict(name=Path(p).stem, cls=Path(p).parent.name, inputs=_pyramid(xs, resolutions),
                        targets=[t.clamp(-1, 1) for t in _pyramid(tg, resolutions)],
                        tsdf_m=fast.to_dense(s["target"][rmax])[0, 0].double()))
    return out


def analytic_samples(n: int, resolutions: Sequence[int], seed: int = 0, sigma: float = 0.3) -> list[dict]:
    """Random spheres and boxes: exact TSDF targets, noisy partially observed TSDF inputs.

    A shape (a sphere or an axis-aligned box, random centre and size in the unit cube) has the
    exact signed distance :math:`\\phi`; the target is :math:`\\mathrm{clip}(\\phi / \\tau, -1, 1)`
    with τ = 4 voxels of the level. The input imitates the fusion of few noisy views: Gaussian
    noise of standard deviation σ (in units of τ), and a random half-space behind the shape
    (seen from a random direction) unobserved, i.e. set to -1 (occupied) as VolFus does.

    .. math:: X = \\mathrm{clip}\\bigl(T + \\sigma \\varepsilon, -1, 1\\bigr) \\text{ observed}, \\quad X = -1 \\text{ else}

    Parameters
    ----------
    n : int
        Number of samples.
    resolutions : sequence of int
    seed : int
    sigma : float
        Noise in units of the truncation.

    Returns
    -------
    list of dict
        As :func:`dataset_samples` (1 input channel, a TSDF; ``tsdf_m`` in units of τ).

    Thesis: §4.4.4.4 (noisy partial inputs, complete ground truth), on analytic shapes
    """
    g = torch.Generator().manual_seed(int(seed))
    out = []
    for i in range(int(n)):
        kind = "sphere" if i % 2 == 0 else "box"
        c = 0.35 + 0.3 * torch.rand(3, generator=g, dtype=torch.float64)
        size = 0.12 + 0.15 * torch.rand(3, generator=g, dtype=torch.float64)
        u = torch.randn(3, generator=g, dtype=torch.float64)
        u = u / u.norm()
        noise_seed = int(torch.randint(0, 2 ** 31 - 1, (1,), generator=g))
        xs, ts = [], []
        for r in resolutions:
            gr = (torch.arange(r, dtype=torch.float64) + 0.5) / r
            z, y, x = torch.meshgrid(gr, gr, gr, indexing="ij")
            p = torch.stack([x, y, z]) - c[:, None, None, None]
            if kind == "sphere":
                phi = p.norm(dim=0) - size[0]
            else:
                q = p.abs() - size[:, None, None, None]
                phi = q.clamp(min=0).norm(dim=0) + q.max(0).values.clamp(max=0)
            t = (phi / (4.0 / r)).clamp(-1, 1)
            behind = (p * u[:, None, None, None]).sum(0) > 0.5 * size.min()
            gn = torch.Generator().manual_seed(noise_seed + r)
            xin = (t + sigma * torch.randn(t.shape, generator=gn, dtype=torch.float64)).clamp(-1, 1)
            xin = torch.where(behind & (t < 1), torch.full_like(xin, -1.0), xin)
            xs.append(xin[None].float())
            ts.append(t[None].float())
        out.append(dict(name=f"{kind}_{i:03d}", cls=kind, inputs=xs, targets=ts, tsdf_m=ts[-1][0].double()))
    return out


def collate(samples: Sequence[dict]) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Stack samples level by level into a batch.

    .. math:: X_l = [X_l^{(1)}; \\dots; X_l^{(B)}] \\in \\mathbb{R}^{B \\times C \\times r_l^3}

    Parameters
    ----------
    samples : sequence of dict
        From :func:`dataset_samples` or :func:`analytic_samples`.

    Returns
    -------
    (inputs, targets) : lists of Tensor (B, C, r, r, r)

    Thesis: §4.4.4.4 (mini-batches of 4 samples)
    """
    n_lev = len(samples[0]["inputs"])
    return ([torch.stack([s["inputs"][l] for s in samples]) for l in range(n_lev)],
            [torch.stack([s["targets"][l] for s in samples]) for l in range(n_lev)])


# ----------------------------------------------------------------------------- config and loop
@dataclass
class FusionTrainConfig:
    """One stage-wise OctNetFusion run (every field is a CLI option).

    .. math:: \\theta \\leftarrow \\mathrm{Adam}\\Bigl(\\theta, \\nabla_\\theta \\sum_{l < k}
              \\tfrac{1}{B r_l^3} \\textstyle\\sum |R_l - T_l| + \\lambda \\theta,\\ \\eta\\Bigr), \\quad k = 1..L

    Attributes
    ----------
    levels : list of int
        Resolutions of the pyramid (e.g. [16, 32]).
    encoding : str
    width, depth : int
        Encoder–decoder width w and poolings.
    epochs : list of int
        Epochs per stage (the thesis: 50, 25, 25).
    batch : int
        B (the thesis: 4).
    lr, weight_decay : float
        η (the thesis: 10⁻⁴) and λ (10⁻⁴).
    seed : int
    data : str
        ``"dataset"`` or ``"analytic"``.
    classes : list of str or None
        Training classes of the dataset.
    n_train : int or None
        At most this many training samples.
    ckpt_every : int
    max_steps : int or None
        Stop (with a checkpoint) after this many steps in total (an interruption, for tests).
    lr_schedule : {"constant", "cosine"}
        η as a function of the step within a stage (:func:`lr_at`; the thesis: constant).
    lr_min : float
        The cosine schedule's last value.
    lr_warmup : int
        Steps of linear warm-up at the start of every stage (a fresh Adam state's first steps
        move every weight by about η; fine-tuning needs them small).
    init_from : str or None
        A weights file (:func:`save_weights`) to start from (fine-tuning); its levels are
        trained, so no stage copies level k-2 into level k-1.
    n_val : int
        Shapes per class held out of the training split for model selection (the last ones of
        each class; the weights of the last stage's epoch with the lowest validation MAE are kept).
    per_class : int or None
        Use the first ``per_class`` training-split shapes of each class (validation included).

    Thesis: §4.4.4.4 (Experimental Set-Up)
    """

    levels: list = field(default_factory=lambda: [16, 32])
    encoding: str = "tsdf"
    width: int = 8
    depth: int = 2
    epochs: list = field(default_factory=lambda: [10, 5])
    batch: int = 4
    lr: float = 1e-4
    weight_decay: float = 1e-4
    seed: int = 0
    data: str = "dataset"
    classes: list | None = None
    n_train: int | None = None
    ckpt_every: int = 20
    max_steps: int | None = None
    lr_schedule: str = "constant"
    lr_min: float = 0.0
    lr_warmup: int = 0
    init_from: str | None = None
    n_val: int = 0
    per_class: int | None = None

    def __post_init__(self):
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule: must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if isinstance(self.lr_warmup, bool) or not isinstance(self.lr_warmup, int) or self.lr_warmup < 0:
            raise ValueError(f"lr_warmup: needs an integer >= 0, got {self.lr_warmup!r}")
        if not 0 <= self.lr_min <= self.lr:
            raise ValueError(f"lr_min: needs 0 <= lr_min <= lr = {self.lr}, got {self.lr_min}")
        if isinstance(self.n_val, bool) or not isinstance(self.n_val, int) or self.n_val < 0:
            raise ValueError(f"n_val: needs an integer >= 0, got {self.n_val!r}")
        if self.encoding not in ENCODINGS:
            raise ValueError(f"encoding: must be one of {ENCODINGS}, got {self.encoding!r}")
        if self.data not in ("dataset", "analytic"):
            raise ValueError(f"data: must be 'dataset' or 'analytic', got {self.data!r}")
        if len(self.epochs) != len(self.levels):
            raise ValueError(f"epochs: needs one number per level ({len(self.levels)}), got {self.epochs}")
        if any(int(e) < 0 for e in self.epochs) or self.batch < 1:
            raise ValueError(f"epochs/batch: need epochs >= 0 and batch >= 1, got {self.epochs}, {self.batch}")
        if not (self.lr > 0 and self.weight_decay >= 0):
            raise ValueError(f"lr, weight_decay: need lr > 0, weight_decay >= 0, got {self.lr}, {self.weight_decay}")

    @property
    def name(self) -> str:
        """Run name, e.g. ``octnetfusion-tsdf-r16-32-w8-s0``."""
        return f"octnetfusion-{self.encoding}-r{'-'.join(map(str, self.levels))}-w{self.width}-s{self.seed}-{self.data}"

    def resume_key(self) -> dict:
        """The fields a checkpoint must share to be resumed (all but epochs, max_steps, ckpt_every)."""
        d = dataclasses.asdict(self)
        for k in ("epochs", "max_steps", "ckpt_every"):
            d.pop(k)
        return d


#: Learning-rate schedules of :func:`lr_at`.
LR_SCHEDULES = ("constant", "cosine")


def lr_at(cfg: FusionTrainConfig, step: int, total: int) -> float:
    """The learning rate of step ``step`` (0-based) of a stage of ``total`` steps.

    A pure function of the position in the stage, so a resumed run uses the same rates. After
    W = ``lr_warmup`` steps of linear warm-up, constant or cosine annealing (Loshchilov and
    Hutter) from η to η_min over the rest of the stage:

    .. math:: \\eta_s = \\eta \\tfrac{s + 1}{W} \\ (s < W), \\qquad \\eta_s = \\eta, \\qquad
              \\eta_s = \\eta_{\\min} + \\tfrac12 (\\eta - \\eta_{\\min})
              \\bigl(1 + \\cos(\\pi \\tfrac{s - W}{S - W})\\bigr) \\quad (W \\le s < S)

    Parameters
    ----------
    cfg : FusionTrainConfig
        ``lr``, ``lr_min``, ``lr_warmup`` and ``lr_schedule``.
    step : int
        s, the step within the stage.
    total : int
        S, the stage's steps (epochs x batches per epoch).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If ``step`` is not in [0, total).

    Thesis: §4.4.4.4 (the thesis uses a constant 10⁻⁴; the schedule is this library's choice for short runs)
    """
    if not 0 <= step < total:
        raise ValueError(f"lr_at: step must be in [0, total = {total}), got {step}")
    w = min(int(cfg.lr_warmup), total)
    if step < w:
        return float(cfg.lr * (step + 1) / w)
    if cfg.lr_schedule == "constant":
        return float(cfg.lr)
    return cosine_anneal(step - w, total - w, cfg.lr, cfg.lr_min)


def holdout_split(files: Sequence, n_val: int, per_class: int | None = None) -> tuple[list, list]:
    """Training and validation files: the last ``n_val`` of each class (folder) are held out.

    With ``per_class`` only the first ``per_class`` files of each class are used (so the split
    does not depend on how many more shapes the cache holds).

    .. math:: V = \\bigcup_c \\{\\text{last } n_{\\text{val}} \\text{ files of class } c\\}, \\qquad T = F \\setminus V

    Parameters
    ----------
    files : sequence of path-like
        Sorted dataset files (:func:`thesislib.fusion.dataset.list_samples`), class = parent folder.
    n_val : int
    per_class : int, optional

    Returns
    -------
    (train, val) : lists of Path, each in the input order

    Raises
    ------
    ValueError
        If a class has no more than ``n_val`` files (nothing would be left to train on).

    Thesis: §4.4.4.4 (training / validation / test shapes per category)
    """
    files = [Path(f) for f in files]
    by_cls: dict[str, list[Path]] = {}
    for f in files:
        by_cls.setdefault(f.parent.name, []).append(f)
    if per_class is not None:
        by_cls = {c: fs[:per_class] for c, fs in by_cls.items()}
        files = [f for f in files if f in set(by_cls[f.parent.name])]
    val = set()
    for c, fs in by_cls.items():
        if n_val and len(fs) <= n_val:
            raise ValueError(f"holdout_split: class {c!r} has {len(fs)} files, n_val = {n_val} would leave none")
        val.update(fs[len(fs) - n_val:] if n_val else [])
    return [f for f in files if f not in val], [f for f in files if f in val]


def build_model(cfg: FusionTrainConfig) -> onf.OctNetFusion:
    """The network of a run, initialised with the run's seed.

    .. math:: \\theta_0 \\sim \\text{He}(\\text{seed})

    Parameters
    ----------
    cfg : FusionTrainConfig

    Returns
    -------
    OctNetFusion

    With ``cfg.init_from`` the weights of that file instead (same architecture).

    Thesis: §4.4.4.4 (He initialisation of the first stage)
    """
    torch.manual_seed(cfg.seed)
    model = onf.OctNetFusion(cfg.levels, CHANNELS[cfg.encoding], cfg.width, cfg.depth, "tsdf")
    if cfg.init_from:
        start = load_weights(cfg.init_from)
        if start.config() != model.config():
            raise ValueError(f"init_from: {cfg.init_from} holds a network {start.config()}, the run needs "
                             f"{model.config()}")
        model.load_state_dict(start.state_dict())
    return model


def default_ckpt_dir() -> Path:
    """Checkpoint folder outside git: ``$THESISLIB_CACHE/fusion-runs`` (or ``~/.cache/thesislib/fusion-runs``).

    .. math:: \\text{dir} = \\texttt{\\$THESISLIB\\_CACHE/fusion-runs}

    Returns
    -------
    pathlib.Path

    Thesis: §4.4.4.4 (training runs; infrastructure, no equation)
    """
    return _octree_train.default_ckpt_dir().with_name("fusion-runs")


def train(cfg: FusionTrainConfig, samples: Sequence[dict], ckpt_dir=None, progress: bool = True,
          log=None, val_samples: Sequence[dict] | None = None) -> tuple[onf.OctNetFusion, dict]:
    """Stage-wise training (coarse to fine) with atomic checkpoints and resume.

    Stage k = 1..L: ``n_levels = k``, loss summed over levels < k, teacher-forced structures;
    at the start of stage k >= 2 level k-1 takes level k-2's weights (not when the run starts
    from trained weights, ``cfg.init_from``). Step s of a stage uses the rate :func:`lr_at`.
    With ``val_samples`` every epoch of the last stage ends with the validation MAE
    (:func:`evaluate`, test-time structures); the weights of the best such epoch are kept (in
    the checkpoint, so a resumed run selects among all epochs) and returned.

    .. math:: \\min_\\theta \\sum_{l < k} \\frac{1}{B r_l^3} \\sum_{n,v} |R_{l,nv} - T_{l,nv}| + \\frac{\\lambda}{2} \\|\\theta\\|^2

    Parameters
    ----------
    cfg : FusionTrainConfig
    samples : sequence of dict
        Training samples (:func:`dataset_samples` / :func:`analytic_samples`).
    ckpt_dir : path-like, optional
        Default :func:`default_ckpt_dir`; ``None`` there too means no checkpoints if ``False``.
    progress : bool
        tqdm progress bar.
    log : callable, optional
        ``log(str)`` for one line per epoch.
    val_samples : sequence of dict, optional
        Validation samples (never the test split) for model selection.

    Returns
    -------
    (OctNetFusion, dict)
        The model (eval mode; the selected epoch's weights with ``val_samples``) and the state
        ``{"history": [...], "elapsed", "steps", "best": {"stage", "epoch", "val_mae"} or None, ...}``.

    Raises
    ------
    ValueError
        If ``samples`` is empty or its levels do not match ``cfg.levels``.

    Thesis: §4.4.4.4 (stage-wise training, Adam, ℓ1, weight decay)
    """
    from tqdm.auto import tqdm

    if not samples:
        raise ValueError("train: samples is empty")
    if [s.shape[-1] for s in samples[0]["inputs"]] != list(cfg.levels):
        raise ValueError(f"train: samples have levels {[s.shape[-1] for s in samples[0]['inputs']]}, "
                         f"cfg.levels {cfg.levels}")
    torch.set_num_threads(max(1, torch.get_num_threads()))
    model = build_model(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ck_path = None if ckpt_dir is False else Path(ckpt_dir or default_ckpt_dir()) / f"{cfg.name}.pt"
    state = dict(stage=1, epoch=0, pos=0, steps=0, history=[], elapsed=0.0, stage_started=False, best=None)
    best_weights = None
    if ck_path is not None and ck_path.exists():
        ck = torch.load(ck_path, map_location="cpu", weights_only=False)
        if ck["key"] == cfg.resume_key():
            model.load_state_dict(ck["model"])
            opt.load_state_dict(ck["opt"])
            state = ck["state"]
            best_weights = ck.get("best_weights")
            if log:
                log(f"resumed {ck_path} at stage {state['stage']} epoch {state['epoch']} step {state['pos']}")

    def save():
        if ck_path is not None:
            save_torch(dict(key=cfg.resume_key(), model=model.state_dict(), opt=opt.state_dict(),
                            state=state, best_weights=best_weights), ck_path)

    n = len(samples)
    t_start = time.perf_counter() - state["elapsed"]
    while state["stage"] <= len(cfg.levels):
        k = state["stage"]
        if k >= 2 and not state["stage_started"] and not cfg.init_from:
            model.init_level_from_previous(k - 1)
        state["stage_started"] = True
        per_epoch = len(batch_order(n, min(cfg.batch, n), cfg.seed, 1000 * k))
        while state["epoch"] < int(cfg.epochs[k - 1]):
            e = state["epoch"]
            batches = batch_order(n, min(cfg.batch, n), cfg.seed, 1000 * k + e)
            model.train()
            bar = tqdm(total=len(batches), initial=state["pos"], desc=f"stage {k} epoch {e + 1}",
                       disable=not progress, mininterval=5, file=sys.stdout)
            losses = state.setdefault("epoch_losses", [])
            while state["pos"] < len(batches):
                xs, ts = collate([samples[i] for i in batches[state["pos"]]])
                lr = lr_at(cfg, e * per_epoch + state["pos"], int(cfg.epochs[k - 1]) * per_epoch)
                for g in opt.param_groups:
                    g["lr"] = lr
                opt.zero_grad(set_to_none=True)
                out = model(xs, ts, teacher_forcing=True, n_levels=k)
                loss = model.loss(out, ts)
                loss.backward()
                opt.step()
                losses.append(float(loss.detach()))
                state["pos"] += 1
                state["steps"] += 1
                state["elapsed"] = time.perf_counter() - t_start
                bar.update(1)
                bar.set_postfix(loss=f"{losses[-1]:.4f}")
                if state["steps"] % cfg.ckpt_every == 0:
                    save()
                if cfg.max_steps is not None and state["steps"] >= cfg.max_steps:
                    save()
                    bar.close()
                    return model.eval(), state
            bar.close()
            rec = dict(stage=k, epoch=e + 1, loss=float(np.mean(losses)),
                       lr_last=lr_at(cfg, (e + 1) * per_epoch - 1, int(cfg.epochs[k - 1]) * per_epoch))
            if val_samples and k == len(cfg.levels):
                rec["val_mae"] = evaluate(model, val_samples)["mae"]
                if state.get("best") is None or rec["val_mae"] < state["best"]["val_mae"]:
                    state["best"] = dict(stage=k, epoch=e + 1, val_mae=rec["val_mae"])
                    best_weights = {kk: v.detach().clone() for kk, v in model.state_dict().items()}
                state["elapsed"] = time.perf_counter() - t_start
            rec["seconds"] = round(state["elapsed"], 1)
            state["history"].append(rec)
            if log:
                log(json.dumps(rec))
            state.update(epoch=e + 1, pos=0, epoch_losses=[])
            save()
        state.update(stage=k + 1, epoch=0, pos=0, stage_started=False)
        save()
    if best_weights is not None:
        model.load_state_dict(best_weights)
    return model.eval(), state


# ----------------------------------------------------------------------------- evaluation
def evaluate(model: onf.OctNetFusion, samples: Sequence[dict], truncation_m: float | None = None) -> dict:
    """MAE, RMSE (mm) and Jaccard of the finest level against the ground truth, per shape and mean.

    The prediction :math:`R_{L-1}` (units of τ) is clipped to [-1, 1] and turned into metres,
    :math:`f = \\tau\\,\\mathrm{clip}(R, -1, 1)` (:meth:`~thesislib.fusion.octnetfusion.OctNetFusion.reconstruction`), and
    compared with the ground truth in metres (:func:`thesislib.fusion.metrics.fusion_metrics`,
    Eq. 4.22-4.24); the octree of the finest level gives the leaf ratio.

    .. math:: \\mathrm{MAE} = \\frac{1}{N} \\sum_i |f_i - t_i|, \\quad
              \\mathrm{RMSE} = \\sqrt{\\tfrac1N \\textstyle\\sum_i (f_i - t_i)^2}, \\quad
              J = \\frac{|f \\le 0 \\wedge t \\le 0|}{|f \\le 0 \\vee t \\le 0|}

    Parameters
    ----------
    model : OctNetFusion
    samples : sequence of dict
        Test samples.
    truncation_m : float, optional
        τ of the finest level in metres (default :func:`thesislib.fusion.grid.truncation`).

    Returns
    -------
    dict
        ``mae``, ``rmse``, ``iou`` (means), ``leaf_ratio`` (mean leaves / dense voxels of the
        finest level), ``per_shape`` (list), ``seconds_per_shape``.

    Thesis: §4.4.4.4, Eq. (4.22)-(4.24), Table 4.2
    """
    from thesislib.fusion import grid as _grid
    from thesislib.fusion import metrics as _m

    r = model.resolutions[-1]
    tau = _grid.truncation(r) if truncation_m is None else float(truncation_m)
    rows, secs = [], []
    for s in samples:
        t0 = time.perf_counter()
        out = model.predict([x[None] for x in s["inputs"]])
        secs.append(time.perf_counter() - t0)
        f = model.reconstruction(out.final.dense[0, 0]).double() * tau
        met = _m.fusion_metrics(f, s["tsdf_m"])
        met.update(name=s["name"], cls=s.get("cls", ""), leaf_ratio=onf.structure_stats(out.final.octree)["ratio"])
        rows.append(met)
    mean = {k: float(np.mean([row[k] for row in rows])) for k in ("mae", "rmse", "iou", "leaf_ratio")}
    mean.update(per_shape=rows, seconds_per_shape=float(np.median(secs)), n_shapes=len(rows))
    return mean


def baseline_metrics(split: str = "test", resolution: int = 32, classes: Sequence[str] | None = None,
                     lam: float = 1.0, n_iter: int = 700, root=None, limit: int | None = None,
                     with_tvl1: bool = True) -> dict:
    """VolFus and TV-L1 on the dataset's shapes, scored like :func:`evaluate` (same inputs, same ground truth).

    VolFus is the dataset's TSDF encoding (Eq. 4.20 of the N noisy views, metres); TV-L1 minimises
    the histogram energy from it (:func:`thesislib.fusion.tvl1.tvl1_histogram`, Zach et al.):

    .. math:: u^\\star = \\arg\\min_u \\sum_v \\|(\\nabla u)_v\\|_2 + \\lambda \\sum_{v,k} h_{vk} |u_v - c_k|

    Parameters
    ----------
    split : str
    resolution : int
        R (a resolution stored in the dataset).
    classes : sequence of str, optional
    lam : float
        λ of TV-L1 (the dataset helper's grid search: about 1 at 32³).
    n_iter : int
        Primal-dual iterations (the thesis: 700).
    root : path-like, optional
    limit : int, optional
    with_tvl1 : bool
        Also run TV-L1 (False: VolFus only).

    Returns
    -------
    dict
        ``{"volfus": {...}, "tvl1": {...}}`` with mean ``mae``, ``rmse``, ``iou`` and ``per_shape``.

    Thesis: §4.4.4.4, Eq. (4.20), (4.22)-(4.24); Table 4.2 (VolFus and TV-L1 columns)
    """
    from thesislib.fusion import dataset as _ds
    from thesislib.fusion import encodings as _enc
    from thesislib.fusion import metrics as _m
    from thesislib.fusion import tvl1 as _tv

    rows = {"volfus": [], "tvl1": []} if with_tvl1 else {"volfus": []}
    for p in _ds.list_samples(root, split, classes)[:limit]:
        s = _ds.load_sample(p)
        t = fast.to_dense(s["target"][resolution])[0, 0].double()
        vf = fast.to_dense(s["inputs"][resolution]["tsdf"])[0, 0].double()
        fused = [("volfus", vf)]
        if with_tvl1:
            hist = fast.to_dense(s["inputs"][resolution]["hist"])[0].double()
            tv = _tv.tvl1_histogram(hist, _enc.histogram_centers(resolution), lam, n_iter, u0=vf)
            fused.append(("tvl1", torch.as_tensor(tv).double()))
        for k, f in fused:
            met = _m.fusion_metrics(f, t)
            met.update(name=Path(p).stem, cls=Path(p).parent.name)
            rows[k].append(met)
    return {k: dict({m: float(np.mean([r[m] for r in v])) for m in ("mae", "rmse", "iou")}, per_shape=v,
                    n_shapes=len(v), **({"lam": lam, "n_iter": n_iter} if k == "tvl1" else {}))
            for k, v in rows.items()}


def save_weights(model: onf.OctNetFusion, cfg: FusionTrainConfig, state: dict, path) -> str:
    """Write the trained weights with their config and history atomically; returns the sha256.

    .. math:: \\text{file} = (\\theta, \\text{config}, \\text{history})

    Parameters
    ----------
    model : OctNetFusion
    cfg : FusionTrainConfig
    state : dict
        The training state returned by :func:`train`.
    path : path-like

    Returns
    -------
    str
        sha256 of the file.

    Thesis: §4.4.4.4 (the trained network)
    """
    import hashlib

    save_torch(dict(state_dict={k: v.float() for k, v in model.state_dict().items()},
                    model=model.config(), train=dataclasses.asdict(cfg),
                    history=state["history"], train_seconds=state["elapsed"], steps=state["steps"],
                    best=state.get("best")), path)
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def load_weights(path) -> onf.OctNetFusion:
    """An OctNetFusion from a file written by :func:`save_weights` (eval mode).

    .. math:: \\theta \\leftarrow \\text{file}

    Parameters
    ----------
    path : path-like

    Returns
    -------
    OctNetFusion
        With ``.train_config`` (the run's config dict).

    Thesis: §4.4.4.4 (the trained network)
    """
    ck = torch.load(Path(path), map_location="cpu", weights_only=True)
    m = onf.OctNetFusion(**ck["model"])
    m.load_state_dict(ck["state_dict"])
    m.train_config = ck["train"]
    return m.eval()


#: Table 4.2 of the thesis (64³, 4 views, σ = 0.02, all ModelNet classes): MAE / RMSE (mm), Jaccard.
THESIS_TABLE_4_2_64 = {
    "volfus": dict(mae=4.136, rmse=17.408, iou=0.683), "tvl1": dict(mae=3.899, rmse=16.888, iou=0.674),
    "occ": dict(mae=2.095, rmse=8.518, iou=0.787), "tdf_occ": dict(mae=1.987, rmse=7.939, iou=0.797),
    "tsdf": dict(mae=1.710, rmse=7.466, iou=0.824), "hist": dict(mae=1.715, rmse=7.243, iou=0.818)}


def assemble_results(runs: dict, baselines: dict, shipped: str | None = None) -> dict:
    """One results record: OctNetFusion per input encoding beside VolFus and TV-L1 on the same shapes.

    .. math:: \\{\\mathrm{MAE}, \\mathrm{RMSE}, J\\}_{\\text{method}} \\text{ on the same test shapes}

    Parameters
    ----------
    runs : dict
        encoding -> the JSON record written by the CLI's ``--eval-json``.
    baselines : dict
        :func:`baseline_metrics`'s record.
    shipped : str, optional
        Which encoding's weights are shipped.

    Returns
    -------
    dict
        ``table`` (method -> mean mae, rmse, iou), ``per_shape``, ``runs`` (config, history,
        train seconds), ``thesis_table_4_2_64``.

    Raises
    ------
    ValueError
        If the runs were tested on different shapes than the baselines.

    Thesis: §4.4.4.4, Table 4.2
    """
    names = [r["name"] for r in baselines["volfus"]["per_shape"]]
    table, per_shape, meta = {}, {}, {}
    for k in ("volfus", "tvl1"):
        if k in baselines:
            table[k] = {m: baselines[k][m] for m in ("mae", "rmse", "iou")}
            per_shape[k] = baselines[k]["per_shape"]
    for enc, rec in runs.items():
        got = [r["name"] for r in rec["per_shape"]]
        if got != names:
            raise ValueError(f"assemble_results: run {enc!r} was tested on {got}, the baselines on {names}")
        table[f"octnetfusion_{enc}"] = {m: rec[m] for m in ("mae", "rmse", "iou", "leaf_ratio")}
        per_shape[f"octnetfusion_{enc}"] = rec["per_shape"]
        meta[enc] = {k: rec[k] for k in ("config", "train_seconds", "steps", "history", "seconds_per_shape")}
    return dict(table=table, test_shapes=names, per_shape=per_shape, runs=meta, shipped=shipped,
                thesis_table_4_2_64=THESIS_TABLE_4_2_64,
                tvl1_settings={k: baselines["tvl1"][k] for k in ("lam", "n_iter")} if "tvl1" in baselines else None)


# ----------------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    """CLI: train (stage-wise, resumable) and write the weights; optionally evaluate on the test split.

    .. math:: \\theta^\\star = \\mathrm{train}(\\text{cfg}), \\qquad \\text{metrics}(\\theta^\\star)

    Parameters
    ----------
    argv : sequence of str, optional

    Returns
    -------
    int
        Exit status.

    Thesis: §4.4.4.4
    """
    ap = argparse.ArgumentParser(prog="python -m thesislib.fusion.train", description=__doc__.split("\n")[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[16, 32])
    ap.add_argument("--encoding", default="tsdf", choices=ENCODINGS)
    ap.add_argument("--width", type=int, default=8)
    ap.add_argument("--depth", type=int, default=2)
    ap.add_argument("--epochs", type=int, nargs="+", default=None, help="epochs per stage")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--lr-schedule", default="constant", choices=LR_SCHEDULES)
    ap.add_argument("--lr-min", type=float, default=0.0)
    ap.add_argument("--lr-warmup", type=int, default=0, help="steps of linear warm-up per stage")
    ap.add_argument("--init-from", default=None, help="start from these weights (fine-tuning)")
    ap.add_argument("--n-val", type=int, default=0,
                    help="hold out the last N training shapes of each class for model selection")
    ap.add_argument("--per-class", type=int, default=None,
                    help="use the first N training-split shapes of each class (validation included)")
    ap.add_argument("--weight-decay", type=float, default=1e-4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", default="dataset", choices=("dataset", "analytic"))
    ap.add_argument("--classes", nargs="*", default=None)
    ap.add_argument("--test-classes", nargs="*", default=None)
    ap.add_argument("--n-train", type=int, default=None)
    ap.add_argument("--n-test", type=int, default=None)
    ap.add_argument("--ckpt-dir", default=None)
    ap.add_argument("--ckpt-every", type=int, default=20)
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--out", default=None, help="weights file")
    ap.add_argument("--eval-json", default=None, help="write test metrics here")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--baselines-json", default=None, help="only compute VolFus / TV-L1 on the test split, write here")
    ap.add_argument("--tvl1-lambda", type=float, default=1.0)
    ap.add_argument("--no-tvl1", action="store_true")
    ap.add_argument("--assemble", nargs="+", default=None, metavar="ENC=RUN.json",
                    help="only assemble --results from run records and --baselines-json")
    ap.add_argument("--results", default=None)
    ap.add_argument("--evaluate-weights", default=None,
                    help="only evaluate this weights file on the test split at --levels (may differ from training)")
    ap.add_argument("--shipped", default=None)
    ap.add_argument("--gen64", nargs=2, default=None, metavar=("EVAL_64.json", "BASELINES_64.json"),
                    help="with --assemble: attach the 64^3 evaluation of the shipped weights and VolFus at 64^3")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    if a.assemble:
        runs = {kv.split("=", 1)[0]: json.loads(Path(kv.split("=", 1)[1]).read_text()) for kv in a.assemble}
        res = assemble_results(runs, json.loads(Path(a.baselines_json).read_text()), a.shipped)
        if a.gen64:
            ev, bl = (json.loads(Path(x).read_text()) for x in a.gen64)
            if [r["name"] for r in ev["per_shape"]] != [r["name"] for r in bl["volfus"]["per_shape"]]:
                raise ValueError("--gen64: the two records were computed on different shapes")
            res["generalization_64"] = dict(
                note="the 32^3-trained weights on the pyramid 32^3 -> 64^3 (fully convolutional, TSDF in units of the "
                     "truncation); not trained at 64^3",
                octnetfusion={k: ev[k] for k in ("mae", "rmse", "iou", "leaf_ratio")},
                volfus={k: bl["volfus"][k] for k in ("mae", "rmse", "iou")},
                per_shape=dict(octnetfusion=ev["per_shape"], volfus=bl["volfus"]["per_shape"]))
        write_json(a.results, res)
        print(json.dumps(res["table"], indent=1))
        return 0
    if a.evaluate_weights:
        model = load_weights(a.evaluate_weights)
        if list(model.resolutions) != list(a.levels):
            model = onf._shifted(model, a.levels)
        enc = model.train_config["encoding"]
        test_set = dataset_samples("test", a.levels, enc, a.test_classes, limit=a.n_test)
        res = evaluate(model, test_set)
        ck = torch.load(a.evaluate_weights, map_location="cpu", weights_only=True)
        res.update(weights=str(a.evaluate_weights), levels=list(a.levels), encoding=enc,
                   test_names=[s["name"] for s in test_set], config=ck["train"], history=ck["history"],
                   train_seconds=ck["train_seconds"], steps=ck["steps"])
        write_json(a.eval_json, res)
        print({k: round(res[k], 3) for k in ("mae", "rmse", "iou", "leaf_ratio")})
        return 0
    if a.baselines_json:
        res = baseline_metrics("test", max(a.levels), a.test_classes, a.tvl1_lambda, 700, limit=a.n_test,
                               with_tvl1=not a.no_tvl1)
        write_json(a.baselines_json, res)
        print({k: {m: round(v[m], 3) for m in ("mae", "rmse", "iou")} for k, v in res.items()})
        return 0
    epochs = a.epochs or [10] + [5] * (len(a.levels) - 1)
    cfg = FusionTrainConfig(levels=a.levels, encoding=a.encoding, width=a.width, depth=a.depth, epochs=epochs,
                            batch=a.batch, lr=a.lr, weight_decay=a.weight_decay, seed=a.seed, data=a.data,
                            classes=a.classes, n_train=a.n_train, ckpt_every=a.ckpt_every, max_steps=a.max_steps,
                            lr_schedule=a.lr_schedule, lr_min=a.lr_min, lr_warmup=a.lr_warmup, init_from=a.init_from, n_val=a.n_val,
                            per_class=a.per_class)

    def log(msg):
        print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)

    if cfg.data == "analytic":
        train_set = analytic_samples(a.n_train or 32, cfg.levels, cfg.seed)
        test_set = analytic_samples(a.n_test or 8, cfg.levels, cfg.seed + 10_000)
        val_set = analytic_samples(cfg.n_val, cfg.levels, cfg.seed + 20_000) if cfg.n_val else None
    else:
        from thesislib.fusion import dataset as _ds

        tr_files, val_files = holdout_split(_ds.list_samples(None, "train", cfg.classes), cfg.n_val,
                                           cfg.per_class)
        train_set = dataset_samples("train", cfg.levels, cfg.encoding, files=tr_files, limit=a.n_train)
        val_set = dataset_samples("train", cfg.levels, cfg.encoding, files=val_files) if val_files else None
        test_set = dataset_samples("test", cfg.levels, cfg.encoding, a.test_classes, limit=a.n_test)
    log(f"{cfg.name}: {len(train_set)} train / {len(val_set or [])} validation / {len(test_set)} test samples, "
        f"levels {cfg.levels}")
    model, state = train(cfg, train_set, a.ckpt_dir, progress=not a.no_progress, log=log, val_samples=val_set)
    if cfg.max_steps is not None and state["steps"] >= cfg.max_steps and state["stage"] <= len(cfg.levels):
        log(f"stopped after {state['steps']} steps (max_steps)")
        return 0
    if a.out:
        sha = save_weights(model, cfg, state, a.out)
        log(f"weights -> {a.out} (sha256 {sha})")
    if a.eval_json:
        res = evaluate(model, test_set, None if cfg.data == "dataset" else 1.0)
        res.update(config=dataclasses.asdict(cfg), train_seconds=state["elapsed"], steps=state["steps"],
                   history=state["history"], test_names=[s["name"] for s in test_set], selected=state.get("best"),
                   train_names=[s["name"] for s in train_set], val_names=[s["name"] for s in val_set or []])
        write_json(a.eval_json, res)
        log(f"test: MAE {res['mae']:.3f} mm, RMSE {res['rmse']:.3f} mm, IoU {res['iou']:.3f} -> {a.eval_json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
