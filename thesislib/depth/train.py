"""Training CLI for the SR networks (§3.4.1–3.4.2): patches, Adam, model selection, DDP.

``python -m thesislib.depth.train --config cfg.yaml`` (or ``.json``) trains a network of
:mod:`thesislib.depth.networks` as the thesis does: per epoch 4 random :math:`128^2` patches
per training map (:func:`thesislib.depth.patches.make_patches`), disparities scaled to
[0, 1], Adam with a constant learning rate :math:`10^{-3}`, the MSE, MAE or Huber loss
(Eq. 3.40–3.42), and the validation error after every epoch selects the model.

The same command runs under ``torchrun --standalone --nproc_per_node=N`` with
:class:`torch.nn.parallel.DistributedDataParallel` (gloo) and a
:class:`torch.utils.data.DistributedSampler`; ``batch_size`` is the *global* batch, split
evenly over the processes, so N processes take the same steps as one.

Files in ``out_dir`` (written atomically, temporary file + ``os.replace``):

* ``last.pt`` — everything to resume after the last finished epoch (weights, Adam state,
  epoch, history, best so far); a restarted run continues from it and ends with the same
  weights as an uninterrupted one (all randomness is a function of seed, epoch and index);
* ``best.pt`` — the selected model (weights, network spec, scaling, epoch, validation metrics),
  readable by :func:`thesislib.depth.inference.load_model`;
* ``history.json`` — per epoch: training loss, validation metrics, seconds.

Config keys (defaults in :data:`DEFAULTS`): ``model`` (``name`` and constructor arguments),
``factor``, ``train`` and ``val`` (lists of ``.npz`` files, or ``{"dir": ..., "split": ...,
"count": n}``), ``loss`` (``mse``, ``mae`` or ``huber`` with ``eps``), ``lr``,
``batch_size``, ``epochs``, ``patches_per_map``, ``patch_size``, ``seed``, ``degradations``
(kernel, noise model and weight of each input degradation), ``val_degradation``,
``quantize``, ``val_size``, ``val_metric``, ``threads``,
``max_steps_per_epoch``, ``scaling``, ``out_dir``, ``init`` (optional: a checkpoint or shipped
weights file whose weights start the run instead of the orthogonal initialization; fine-tuning;
a stepwise Net of a smaller factor is grown by :func:`~thesislib.depth.networks.grow_factor`),
``lr_schedule`` (optional: ``{"name": "cosine", "epochs": E, "min_factor": m}``, see
:func:`lr_factor`).

Thesis: §3.4.1 (Experimental set-up), §3.4.2, Eq. (3.40)–(3.42)
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F

from thesislib.atomic import save_torch, write_json
from thesislib.learning.optim import cosine_anneal

from .metrics import evaluate
from .thesis_tables import COLUMNS
from .networks import build_network
from .patches import DepthScaling, load_maps, make_patches
from .degradation import degrade

__all__ = ["DEFAULTS", "load_config", "resolve_files", "loss_fn", "lr_factor", "set_epoch_lr", "train", "main"]

#: Defaults of every config key (the thesis's set-up where it states one).
DEFAULTS: dict = {
    "model": {"name": "MSRCNN", "n": 5, "up": "d", "residual": True},
    "factor": 4,
    "train": None,
    "val": None,
    "loss": {"name": "huber", "eps": 0.004},
    "lr": 1e-3,
    "batch_size": 32,
    "epochs": 10,
    "patches_per_map": 4,
    "patch_size": 128,
    "seed": 0,
    "degradations": [{"method": "bicubic", "noise": "benchmark", "weight": 1.0}],
    "val_degradation": {"method": "bicubic", "noise": "benchmark"},
    "quantize": True,
    "val_size": 256,
    "val_metric": "MAE",
    "threads": 1,
    "max_steps_per_epoch": None,
    "scaling": {"offset": 0.0, "scale": 255.0, "train_range": [70.0, 220.0]},
    "out_dir": None,
    "init": None,
    "lr_schedule": None,
}

_LOSSES = ("mse", "mae", "huber")


def load_config(path_or_dict) -> dict:
    """Read a YAML/JSON config (or take a dict) and fill in :data:`DEFAULTS`.

    .. math:: \\text{cfg} = \\text{DEFAULTS} \\oplus \\text{file}

    Parameters
    ----------
    path_or_dict : path-like or dict
        ``.yaml``/``.yml``/``.json`` file, or a dict of the keys above.

    Returns
    -------
    dict
        The full config; relative paths stay relative to the working directory.

    Raises
    ------
    ValueError
        For an unknown key, a missing ``train``/``val``/``out_dir``, an unknown loss, or
        a non-positive ``lr``/``batch_size``/``epochs``.

    Thesis: §3.4.1 (the unified training set-up)
    """
    if isinstance(path_or_dict, dict):
        user = copy.deepcopy(path_or_dict)
    else:
        p = Path(path_or_dict)
        if not p.is_file():
            raise ValueError(f"load_config: config file {p} does not exist")
        text = p.read_text()
        if p.suffix in (".yaml", ".yml"):
            import yaml
            user = yaml.safe_load(text)
        elif p.suffix == ".json":
            user = json.loads(text)
        else:
            raise ValueError(f"load_config: config must be .yaml, .yml or .json, got {p.name}")
    if not isinstance(user, dict):
        raise ValueError(f"load_config: the config must be a mapping, got {type(user).__name__}")
    unknown = set(user) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"load_config: unknown key(s) {sorted(unknown)}; known: "
                         f"{sorted(DEFAULTS)}")
    cfg = copy.deepcopy(DEFAULTS)
    cfg.update(user)
    for key in ("train", "val", "out_dir"):
        if not cfg[key]:
            raise ValueError(f"load_config: {key!r} is required")
    loss = cfg["loss"]
    if not isinstance(loss, dict) or loss.get("name") not in _LOSSES:
        raise ValueError(f"load_config: loss must be {{'name': one of {_LOSSES}, ...}}, "
                         f"got {loss!r}")
    for key, typ in (("lr", float), ("batch_size", int), ("epochs", int),
                     ("patches_per_map", int), ("patch_size", int), ("threads", int)):
        v = cfg[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 \
                or (typ is int and int(v) != v):
            raise ValueError(f"load_config: {key} must be a positive {typ.__name__}, got {v!r}")
    lr_factor(cfg["lr_schedule"], 0)  # validates the schedule
    if cfg["val_metric"] not in COLUMNS:
        raise ValueError(f"load_config: val_metric must be one of {COLUMNS}, "
                         f"got {cfg['val_metric']!r}")
    return cfg


def lr_factor(schedule: dict | None, epoch: int) -> float:
    r"""The factor of the base learning rate in epoch ``epoch`` (0-based) of a schedule.

    ``None`` is a constant rate; ``{"name": "cosine", "epochs": E, "min_factor": m}`` is the
    cosine decay (Loshchilov & Hutter) from the base rate down to ``m`` times it over ``E``
    epochs, after which it stays at ``m``:

    .. math:: \eta_e = \eta_0 \Big(m + (1 - m)\,\tfrac12\big(1 + \cos\tfrac{\pi \min(e, E)}{E}\big)\Big)

    A pure function of the epoch, so a resumed run uses exactly the rates of an uninterrupted
    one; ``E`` belongs to the schedule (not to ``epochs``, which is an upper bound that may be
    raised).

    Parameters
    ----------
    schedule : dict or None
        The ``lr_schedule`` config entry.
    epoch : int
        0-based epoch.

    Returns
    -------
    float
        :math:`\eta_e / \eta_0` in :math:`[m, 1]`.

    Raises
    ------
    ValueError
        For an unknown schedule name or key, ``E`` not a positive int, or ``m`` outside [0, 1].

    Thesis: §2.5.5 (optimizers; the thesis trains with a constant Adam rate, §3.4.1 — the
    schedule is this project's addition for the short CPU runs)
    """
    if schedule is None:
        return 1.0
    if not isinstance(schedule, dict) or schedule.get("name") != "cosine":
        raise ValueError(f"lr_schedule must be None or {{'name': 'cosine', 'epochs': E, "
                         f"'min_factor': m}}, got {schedule!r}")
    unknown = set(schedule) - {"name", "epochs", "min_factor"}
    if unknown:
        raise ValueError(f"lr_schedule: unknown key(s) {sorted(unknown)}; known: name, epochs, "
                         f"min_factor")
    e_total, m = schedule.get("epochs"), schedule.get("min_factor", 0.0)
    if isinstance(e_total, bool) or not isinstance(e_total, int) or e_total < 1:
        raise ValueError(f"lr_schedule: epochs must be an int >= 1, got {e_total!r}")
    if isinstance(m, bool) or not isinstance(m, (int, float)) or not 0.0 <= m <= 1.0:
        raise ValueError(f"lr_schedule: min_factor must be in [0, 1], got {m!r}")
    return cosine_anneal(int(epoch), e_total, 1.0, float(m))


def set_epoch_lr(opt: torch.optim.Optimizer, base_lrs: list, schedule: dict | None,
                 epoch: int) -> float:
    r"""Set every parameter group's rate to its base rate times :func:`lr_factor`.

    .. math:: \eta_{g,e} = \eta_{g,0}\, \mathrm{lr\_factor}(e)

    Parameters
    ----------
    opt : torch.optim.Optimizer
    base_lrs : list of float
        The groups' base rates (from the config, not from a resumed optimizer state).
    schedule : dict or None
    epoch : int

    Returns
    -------
    float
        The factor applied.

    Thesis: §2.5.5
    """
    f = lr_factor(schedule, epoch)
    for g, base in zip(opt.param_groups, base_lrs):
        g["lr"] = base * f
    return f


def resolve_files(spec) -> list[str]:
    """The list of ``.npz`` files a ``train``/``val`` entry names, in a fixed order.

    .. math:: \\text{spec} \\mapsto (p_1, \\dots, p_M)

    Parameters
    ----------
    spec : list of str or dict
        Explicit files, or ``{"dir": out, "split": "train", "count": n}`` (the first ``n``
        files ``<dir>/<split>/*.npz`` in sorted order; all if ``count`` is missing).

    Returns
    -------
    list of str

    Raises
    ------
    ValueError
        If a file is missing or fewer than ``count`` files exist.

    Thesis: §3.3.3 (750 training and 25 validation maps)
    """
    if isinstance(spec, dict):
        folder = Path(os.path.expandvars(str(spec["dir"]))) / spec.get("split", "train")
        files = sorted(str(p) for p in folder.glob("*.npz"))
        count = spec.get("count")
        if count is not None:
            if len(files) < int(count):
                raise ValueError(f"resolve_files: {folder} has {len(files)} .npz files, "
                                 f"need count={count}")
            files = files[:int(count)]
    else:
        files = [os.path.expandvars(str(p)) for p in spec]
    missing = [p for p in files if not Path(p).is_file()]
    if missing:
        raise ValueError(f"resolve_files: missing file(s) {missing[:3]} ({len(missing)} in all)")
    if not files:
        raise ValueError(f"resolve_files: no files in {spec!r}")
    return files


def loss_fn(name: str, f: torch.Tensor, t: torch.Tensor, valid: torch.Tensor | None = None,
            eps: float = 0.004) -> torch.Tensor:
    """Training loss, per patch the mean over its valid pixels, then the mean over patches.

    .. math:: L_2 = \\tfrac1N \\sum_i (f_i - t_i)^2, \\quad
              L_1 = \\tfrac1N \\sum_i |f_i - t_i|, \\quad
              L_\\epsilon = \\tfrac1N \\sum_i \\begin{cases} \\frac{(f_i-t_i)^2}{2\\epsilon} &
              |f_i - t_i| \\le \\epsilon \\\\ |f_i - t_i| - \\frac\\epsilon2 & \\text{else}
              \\end{cases}

    (Eq. 3.42 as torch's ``smooth_l1_loss(beta=eps)``, continuous with a continuous
    derivative at :math:`\\epsilon`; the OCR'd equation drops the :math:`1/(2\\epsilon)`.)
    Averaging per patch first makes the mean over P processes of their batch losses the loss
    of the global batch.

    Parameters
    ----------
    name : {"mse", "mae", "huber"}
    f, t : Tensor, shape (B, 1, H, W)
        Estimate and target in network units.
    valid : Tensor of bool, shape (B, 1, H, W), optional
    eps : float
        Huber threshold :math:`\\epsilon` in network units (0.004, 0.008, 0.016).

    Returns
    -------
    Tensor, scalar

    Thesis: §3.4.1, Eq. (3.40); §3.4.2, Eq. (3.41)–(3.42)
    """
    if f.shape != t.shape:
        raise ValueError(f"loss_fn: f and t must have the same shape, got {tuple(f.shape)} "
                         f"and {tuple(t.shape)}")
    if name == "mse":
        e = (f - t) ** 2
    elif name == "mae":
        e = (f - t).abs()
    elif name == "huber":
        if not eps > 0:
            raise ValueError(f"loss_fn: eps must be > 0, got {eps!r}")
        e = F.smooth_l1_loss(f, t, reduction="none", beta=float(eps))
    else:
        raise ValueError(f"loss_fn: name must be one of {_LOSSES}, got {name!r}")
    if valid is None:
        return e.flatten(1).mean(1).mean()
    w = valid.to(e.dtype)
    per = (e * w).flatten(1).sum(1) / w.flatten(1).sum(1).clamp_min(1.0)
    return per.mean()


# ------------------------------------------------------------------------------ helpers
def _model_spec(cfg: dict) -> dict:
    spec = dict(cfg["model"])
    spec["factor"] = cfg["factor"]
    return spec


def _build(cfg: dict) -> torch.nn.Module:
    spec = _model_spec(cfg)
    name = spec.pop("name")
    factor = spec.pop("factor")
    return build_network(name, factor, **spec)


def _center_crop(d: np.ndarray, v: np.ndarray, size: int, factor: int):
    H, W = d.shape
    h = min(size, H) // factor * factor
    w = min(size, W) // factor * factor
    r, c = (H - h) // 2, (W - w) // 2
    return d[r:r + h, c:c + w], v[r:r + h, c:c + w]


def _validation_set(cfg: dict, maps):
    """Fixed degraded inputs for the validation maps (seeded once, centre crops)."""
    out = []
    for j, (d, v) in enumerate(maps):
        t, m = _center_crop(d, v, int(cfg["val_size"]), cfg["factor"])
        if not m.all():
            from .patches import _fill_invalid
            tf = _fill_invalid(t.astype(np.float64), m)
        else:
            tf = t.astype(np.float64)
        rng = np.random.default_rng([int(cfg["seed"]), 1_000_003, j])
        vd = cfg["val_degradation"]
        s = degrade(tf, cfg["factor"], vd.get("noise"), rng, method=vd.get("method", "bicubic"),
                    quantize=cfg["quantize"])
        out.append((s.astype(np.float32), t, m))
    return out


@torch.no_grad()
def _validate(model, valset, scaling: DepthScaling) -> dict:
    model.eval()
    rows = []
    for s, t, m in valset:
        x = torch.from_numpy(scaling.to_net(s)[None, None].astype(np.float32))
        f = scaling.from_net(model(x)[0, 0].numpy().astype(np.float64))
        rows.append(evaluate(f, t, m))
    model.train()
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


def _load_init(model: torch.nn.Module, cfg: dict) -> None:
    """Start from the weights of ``cfg["init"]``: the same network spec, or the same one at a
    smaller factor (MSNET/MSRCNN, grown by :func:`~thesislib.depth.networks.grow_factor`)."""
    from .networks import build_network, grow_factor
    path = Path(os.path.expandvars(str(cfg["init"])))
    if not path.is_file():
        raise ValueError(f"train: init file {path} does not exist")
    state = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(state, dict) or "model" not in state or "spec" not in state:
        raise ValueError(f"train: init file {path} is not a checkpoint with model and spec")
    have, want = dict(state["spec"]), _model_spec(cfg)
    if have == want:
        model.load_state_dict(state["model"])
        return
    same_but_factor = ({k: v for k, v in have.items() if k != "factor"}
                       == {k: v for k, v in want.items() if k != "factor"})
    if not (same_but_factor and int(have["factor"]) < int(want["factor"])):
        raise ValueError(f"train: init file {path} holds network {state['spec']}, the config "
                         f"builds {want} (a different factor is allowed only for a smaller one "
                         f"of MSNET/MSRCNN, see grow_factor)")
    kw = {k: v for k, v in have.items() if k not in ("name", "factor")}
    small = build_network(have["name"], int(have["factor"]), **kw)
    small.load_state_dict(state["model"])
    model.load_state_dict(grow_factor(small, int(want["factor"])).state_dict())


def _dist_info():
    ws = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    return ws, rank


# -------------------------------------------------------------------------------- train
def train(cfg, *, resume: bool = True, progress: bool = True, stop_after_epoch: int | None = None
          ) -> dict:
    """Train one network from a config; returns the history and the best epoch.

    .. math:: \\theta_{e+1} = \\mathrm{Adam}_{\\eta=10^{-3}}\\big(\\theta_e;\\,
              \\nabla_\\theta \\tfrac1B \\textstyle\\sum_{b} L(f_\\theta(s_b), t_b)\\big), \\qquad
              \\theta^\\star = \\theta_{e^\\star}, \\; e^\\star = \\arg\\min_e
              \\mathrm{err}_\\text{val}(\\theta_e)

    Parameters
    ----------
    cfg : dict or path-like
        A config (see :func:`load_config`).
    resume : bool
        Continue from ``out_dir/last.pt`` if it exists.
    progress : bool
        Show a tqdm bar (rank 0 only).
    stop_after_epoch : int, optional
        Stop (as if killed) after this many finished epochs (1-based); for the resume test.

    Returns
    -------
    dict
        ``history`` (list of per-epoch dicts), ``best_epoch``, ``best`` (validation metrics),
        ``out_dir``.

    Raises
    ------
    ValueError
        As :func:`load_config`; if ``batch_size`` is not a multiple of the number of
        processes; if a resumed checkpoint was written by another config.

    Thesis: §3.4.1 (Adam, lr 0.001, model selection on the validation set), §3.4.2
    """
    cfg = load_config(cfg)
    world, rank = _dist_info()
    distributed = world > 1
    if distributed and not dist.is_initialized():
        dist.init_process_group("gloo")
    if cfg["batch_size"] % world:
        raise ValueError(f"train: batch_size={cfg['batch_size']} must be a multiple of the "
                         f"number of processes ({world})")
    torch.set_num_threads(int(cfg["threads"]))
    out = Path(os.path.expandvars(str(cfg["out_dir"])))
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    scaling = DepthScaling.from_dict(cfg["scaling"])

    train_files = resolve_files(cfg["train"])
    val_files = resolve_files(cfg["val"])
    maps = load_maps(train_files)
    valset = _validation_set(cfg, load_maps(val_files))

    torch.manual_seed(int(cfg["seed"]))
    model = _build(cfg)
    if cfg["init"]:
        _load_init(model, cfg)
    opt = torch.optim.Adam(model.parameters(), lr=float(cfg["lr"]), betas=(0.9, 0.999))
    base_lrs = [g["lr"] for g in opt.param_groups]
    history: list[dict] = []
    best = {"epoch": 0, "metrics": None}
    start = 0
    ck = out / "last.pt"
    fingerprint = json.dumps({k: cfg[k] for k in cfg if k not in ("out_dir", "threads", "epochs")
                              and not (k in ("init", "lr_schedule") and cfg[k] is None)},
                             sort_keys=True, default=str)
    if resume and ck.is_file():
        state = torch.load(ck, map_location="cpu", weights_only=False)
        if state.get("fingerprint") != fingerprint:
            raise ValueError(f"train: {ck} was written by another config; use another out_dir "
                             f"or resume=False")
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        history, best, start = state["history"], state["best"], int(state["epoch"])
    net = torch.nn.parallel.DistributedDataParallel(model) if distributed else model

    n_patches = len(maps) * int(cfg["patches_per_map"])
    sampler = torch.utils.data.DistributedSampler(range(n_patches), num_replicas=world,
                                                  rank=rank, shuffle=True,
                                                  seed=int(cfg["seed"]), drop_last=True)
    b = cfg["batch_size"] // world
    loss_name, eps = cfg["loss"]["name"], float(cfg["loss"].get("eps", 0.004))
    bar = None
    if progress and rank == 0:
        from tqdm.auto import tqdm
        bar = tqdm(total=cfg["epochs"], initial=start, desc="epochs", unit="ep",
                   file=sys.stderr, mininterval=5.0)
    for epoch in range(start, int(cfg["epochs"])):
        t0 = time.time()
        lr_e = set_epoch_lr(opt, base_lrs, cfg["lr_schedule"], epoch)
        sampler.set_epoch(epoch)
        idx = list(sampler)
        steps = len(idx) // b
        if cfg["max_steps_per_epoch"]:
            steps = min(steps, int(cfg["max_steps_per_epoch"]))
        idx = idx[:steps * b]
        lr_np, hr_np, va_np = make_patches(
            maps, idx, epoch=epoch, seed=int(cfg["seed"]), factor=cfg["factor"],
            per_map=int(cfg["patches_per_map"]), size=int(cfg["patch_size"]),
            degradations=cfg["degradations"], quantize=bool(cfg["quantize"]))
        x_all = torch.from_numpy(scaling.to_net(lr_np))
        t_all = torch.from_numpy(scaling.to_net(hr_np))
        v_all = torch.from_numpy(va_np)
        losses = []
        for s in range(steps):
            sl = slice(s * b, (s + 1) * b)
            opt.zero_grad(set_to_none=True)
            loss = loss_fn(loss_name, net(x_all[sl]), t_all[sl], v_all[sl], eps)
            loss.backward()
            opt.step()
            losses.append(loss.item())
            if bar is not None:
                bar.set_postfix(step=f"{s + 1}/{steps}", loss=f"{np.mean(losses):.5f}",
                                refresh=False)
        train_loss = float(np.mean(losses)) if losses else float("nan")
        if distributed:
            tl = torch.tensor([train_loss], dtype=torch.float64)
            dist.all_reduce(tl)
            train_loss = float(tl) / world
        row = {"epoch": epoch + 1, "train_loss": train_loss, "steps": steps, "lr_factor": lr_e}
        if rank == 0:
            metrics = _validate(model, valset, scaling)
            row.update({f"val_{k}": v for k, v in metrics.items()})
            row["seconds"] = round(time.time() - t0, 2)
            history.append(row)
            key = cfg["val_metric"]
            if best["metrics"] is None or metrics[key] < best["metrics"][key]:
                best = {"epoch": epoch + 1, "metrics": metrics}
                save_torch({"model": model.state_dict(), "spec": _model_spec(cfg),
                            "scaling": scaling.to_dict(), "epoch": epoch + 1,
                            "val": metrics, "config": cfg}, out / "best.pt")
            save_torch({"model": model.state_dict(), "optimizer": opt.state_dict(),
                        "epoch": epoch + 1, "history": history, "best": best,
                        "fingerprint": fingerprint, "spec": _model_spec(cfg),
                        "scaling": scaling.to_dict()}, ck)
            write_json(out / "history.json", {"history": history, "best": best})
            if bar is not None:
                bar.update(1)
                bar.write(json.dumps(row))
        if distributed:
            dist.barrier()
        if stop_after_epoch is not None and epoch + 1 >= stop_after_epoch:
            break
    if bar is not None:
        bar.close()
    return {"history": history, "best_epoch": best["epoch"], "best": best["metrics"],
            "out_dir": str(out)}


def main(argv=None) -> int:
    """Command line: ``python -m thesislib.depth.train --config cfg.yaml [--fresh]``.

    .. math:: \\text{config} \\mapsto \\theta^\\star \\;(\\texttt{out\\_dir/best.pt})

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status.

    Thesis: §3.4.1
    """
    ap = argparse.ArgumentParser(prog="python -m thesislib.depth.train",
                                 description="Train a depth SR network (thesis §3.4.1).")
    ap.add_argument("--config", required=True, help="YAML or JSON config")
    ap.add_argument("--fresh", action="store_true", help="ignore out_dir/last.pt")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    res = train(args.config, resume=not args.fresh, progress=not args.no_progress)
    if int(os.environ.get("RANK", "0")) == 0:
        print(json.dumps({"best_epoch": res["best_epoch"], "best": res["best"],
                          "out_dir": res["out_dir"]}))
    if dist.is_initialized():
        dist.destroy_process_group()
    return 0


if __name__ == "__main__":
    sys.exit(main())
