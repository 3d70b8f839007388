"""Training of the Fig. 4.13 OctNet and its dense twin on ModelNet10 (§4.4.1-§4.4.2): CLI and loop.

``python -m thesislib.octree.train --task classification|orientation --res R --arch octnet|dense
--epochs E --seed S --out DIR`` trains one network and writes ``DIR/<run>.json`` (accuracy and
confusion matrix, or angular errors; train time and peak memory per step; the per-epoch history)
and the final weights to the checkpoint folder. The thesis's protocol (§4.4.1): Adam with
learning rate 10⁻³, cross-entropy (classification) or mean squared error on unit quaternions
(orientation, Eq. 4.15), weight decay 10⁻⁴ (L2, as Adam's ``weight_decay``); batch size and
epochs are options (the thesis: 32 and 20 on a GPU; see the shipped results for what was run here).

* Checkpoints (model, optimiser, position in the epoch, history, elapsed time) are written
  atomically every ``--ckpt-every`` steps and at the end of every epoch to ``--ckpt-dir``
  (default ``$THESISLIB_CACHE/octnet-runs`` or ``~/.cache/thesislib/octnet-runs``, outside git);
  a rerun of the same command resumes and gives the same weights as an uninterrupted run
  (the batch order of epoch e is a permutation seeded by (seed, e)).
* Under ``torchrun --nproc_per_node=N`` (gloo, CPU) the global batch is split into N equal
  parts, the model is wrapped in ``DistributedDataParallel`` and batch normalisation uses the
  statistics of the global batch (:func:`thesislib.octree.models.convert_sync_batchnorm`), so
  N processes compute the same steps as one process on the same global batch.
* No model selection on the test set: the reported numbers are those of the last epoch.

Thesis: §4.4.1 (Experimental Set-Up: Adam, 10⁻³, cross-entropy, weight decay 10⁻⁴), §4.4.2.1 (Eq. 4.15)
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from thesislib.atomic import write_bytes as atomic_write_bytes  # the trainers' name for it
from thesislib.octree import fast
from thesislib.octree import models

ARCHS = ("octnet", "dense")


@dataclass
class TrainConfig:
    """One training run (Thesis §4.4.1 protocol; every field is a CLI option).

    .. math:: \\theta_{t+1} = \\mathrm{Adam}\\bigl(\\theta_t, \\nabla_\\theta \\tfrac{1}{B}\\textstyle\\sum_{i \\in \\mathcal{B}_t}
              L(f_\\theta(x_i), y_i) + \\lambda \\theta_t,\\ \\eta\\bigr)

    Attributes
    ----------
    task : {"classification", "orientation"}
    resolution : int
        R.
    arch : {"octnet", "dense"}
    epochs : int
    seed : int
        Weight initialisation and batch order.
    batch : int
        Global batch size B (split over DDP ranks).
    lr : float
        η (thesis: 10⁻³).
    weight_decay : float
        λ (thesis: 10⁻⁴).
    dtype : {"float32", "float64"}
    ckpt_every : int
        Checkpoint every this many steps (and at every epoch end).
    max_steps : int or None
        Stop (with a checkpoint) after this many steps in total — an interruption, for tests.
    lr_drop : tuple of int
        Step decay (annealing at the end of training, §2.3.3): epoch ``e`` (0-based) trains at
        :math:`\\eta\\,\\gamma^{|\\{m \\in \\text{lr\\_drop} : m \\le e\\}|}` (``()``: constant η, the thesis's protocol).
    lr_gamma : float
        γ of the step decay, in (0, 1].

    Thesis: §4.4.1 (Experimental Set-Up); §2.3.3 (learning rate annealed at the end of training)
    """

    task: str = "classification"
    resolution: int = 32
    arch: str = "octnet"
    epochs: int = 10
    seed: int = 0
    batch: int = 8
    lr: float = 1e-3
    weight_decay: float = 1e-4
    dtype: str = "float32"
    ckpt_every: int = 50
    max_steps: int | None = None
    lr_drop: tuple = ()
    lr_gamma: float = 0.1

    def __post_init__(self):
        if isinstance(self.lr_drop, (str, bytes)) or not hasattr(self.lr_drop, "__iter__"):
            raise TypeError(f"lr_drop: needs a sequence of epoch indices, got {self.lr_drop!r}")
        drops = tuple(self.lr_drop)
        if any(isinstance(m, bool) or not isinstance(m, int) or m < 1 for m in drops) \
                or list(drops) != sorted(set(drops)):
            raise ValueError(f"lr_drop: needs increasing positive int epochs, got {self.lr_drop!r}")
        self.lr_drop = drops
        if not 0 < self.lr_gamma <= 1:
            raise ValueError(f"lr_gamma: needs 0 < lr_gamma <= 1, got {self.lr_gamma!r}")
        if self.task not in models.TASKS:
            raise ValueError(f"task: must be one of {models.TASKS}, got {self.task!r}")
        if self.arch not in ARCHS:
            raise ValueError(f"arch: must be one of {ARCHS}, got {self.arch!r}")
        models.pool_schedule(self.resolution)
        for name in ("epochs", "batch", "ckpt_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: needs a positive int, got {v!r}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype: must be 'float32' or 'float64', got {self.dtype!r}")
        if not (self.lr > 0 and self.weight_decay >= 0):
            raise ValueError(f"lr, weight_decay: need lr > 0 and weight_decay >= 0, got {self.lr}, {self.weight_decay}")

    @property
    def name(self) -> str:
        """Run name, e.g. ``classification-octnet-r32-s0``."""
        return f"{self.task}-{self.arch}-r{self.resolution}-s{self.seed}"

    @property
    def octree(self) -> bool:
        return self.arch == "octnet"

    def resume_key(self) -> dict:
        """The fields a checkpoint must share to be resumed (all but epochs, max_steps, ckpt_every).

        A constant learning rate (``lr_drop == ()``) leaves ``lr_drop``/``lr_gamma`` out, so the
        key equals that of the runs made before the schedule existed.
        """
        d = dataclasses.asdict(self)
        for k in ("epochs", "max_steps", "ckpt_every"):
            d.pop(k)
        if not self.lr_drop:
            d.pop("lr_drop")
            d.pop("lr_gamma")
        else:
            d["lr_drop"] = list(d["lr_drop"])
        return d

    def lr_at(self, epoch: int) -> float:
        r"""Learning rate of epoch ``epoch`` (0-based) under the step decay.

        .. math:: \eta_e = \eta\, \gamma^{|\{m \in \text{lr\_drop} : m \le e\}|}

        Parameters
        ----------
        epoch : int

        Returns
        -------
        float

        Thesis: §2.3.3 (learning rate annealed at the end of training)
        """
        return self.lr * self.lr_gamma ** sum(m <= epoch for m in self.lr_drop)


# ----------------------------------------------------------------------------- helpers
def default_ckpt_dir() -> Path:
    """Checkpoint folder outside git: ``$THESISLIB_CACHE/octnet-runs`` or ``~/.cache/thesislib/octnet-runs``.

    .. math:: \\text{dir} = \\texttt{\\$THESISLIB\\_CACHE/octnet-runs}

    Returns
    -------
    pathlib.Path

    Thesis: §4.4.1 (training runs; infrastructure, no equation)
    """
    base = os.environ.get("THESISLIB_CACHE")
    return (Path(base) if base else Path.home() / ".cache" / "thesislib") / "octnet-runs"


def _torch_bytes(obj) -> bytes:
    import io

    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def _dist():
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _barrier() -> None:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
        dist.barrier()


def batch_order(n: int, batch: int, seed: int, epoch: int) -> list[list[int]]:
    """The global batches of an epoch: a permutation seeded by (seed, epoch), last partial batch dropped.

    .. math:: \\pi_e = \\mathrm{randperm}_{(s, e)}(n), \\qquad \\mathcal{B}_{e,t} = \\pi_e[tB : (t+1)B]

    Parameters
    ----------
    n : int
        Dataset size.
    batch : int
        B.
    seed, epoch : int

    Returns
    -------
    list of list of int
        ``n // batch`` batches of B indices.

    Thesis: §2.3.3 (mini-batch stochastic gradient descent); §4.4.1
    """
    g = torch.Generator().manual_seed(1_000_003 * seed + epoch)
    perm = torch.randperm(n, generator=g).tolist()
    return [perm[t * batch:(t + 1) * batch] for t in range(n // batch)]


# ----------------------------------------------------------------------------- step bookkeeping
# shared by this loop and thesislib.octree.train_segmentation: the resumable state of a run,
# its atomic checkpoints, and the steps of one epoch (timing, losses, interruption, checkpoints)
def new_state(**extra) -> dict:
    """The bookkeeping of a fresh run: position (epoch, step in it, steps in all), history, step times.

    .. math:: (e, t, T) = (0, 0, 0)

    Parameters
    ----------
    **extra
        Further entries (e.g. ``peak_step_mb=None``).

    Returns
    -------
    dict

    Thesis: §2.3.3 (mini-batch training; infrastructure, no equation)
    """
    return dict(epoch=0, step=0, global_step=0, history=[], train_time_s=0.0, step_times=[],
                epoch_losses=[], **extra)


def load_checkpoint(ckpt_file: Path, key: dict, model: torch.nn.Module,
                    opt: torch.optim.Optimizer) -> dict | None:
    """Restore model and optimiser from ``ckpt_file`` if it exists and return its state (else None).

    .. math:: (\\theta, \\text{Adam moments}, e, t) \\leftarrow \\text{checkpoint}

    Parameters
    ----------
    ckpt_file : pathlib.Path
    key : dict
        The run's ``resume_key()``; the checkpoint must carry the same.
    model : torch.nn.Module
    opt : torch.optim.Optimizer

    Returns
    -------
    dict or None
        The saved bookkeeping (:func:`new_state`), or None when there is no checkpoint.

    Raises
    ------
    ValueError
        If the checkpoint belongs to another configuration.

    Thesis: §4.4.1 (resumable training runs; infrastructure, no equation)
    """
    if not Path(ckpt_file).exists():
        return None
    ck = torch.load(ckpt_file, map_location="cpu", weights_only=False)
    if ck["key"] != key:
        raise ValueError(f"checkpoint {ckpt_file} belongs to {ck['key']}, not {key}; "
                         f"delete it or use another --ckpt-dir")
    model.load_state_dict(ck["model"])
    opt.load_state_dict(ck["optimizer"])
    ck["state"].setdefault("epoch_losses", [])
    return ck["state"]


def save_checkpoint(ckpt_file: Path, key: dict, model: torch.nn.Module, opt: torch.optim.Optimizer,
                    state: dict) -> None:
    """Write model, optimiser, key and bookkeeping to ``ckpt_file`` atomically (:func:`atomic_write_bytes`).

    .. math:: \\text{checkpoint} \\leftarrow (\\text{key}, \\theta, \\text{Adam moments}, e, t)

    Parameters
    ----------
    ckpt_file : pathlib.Path
    key : dict
    model : torch.nn.Module
    opt : torch.optim.Optimizer
    state : dict

    Thesis: §4.4.1 (resumable training runs; infrastructure, no equation)
    """
    atomic_write_bytes(ckpt_file, _torch_bytes(dict(key=key, model=model.state_dict(),
                                                    optimizer=opt.state_dict(), state=state)))


def epoch_steps(state: dict, n_batches: int, step, opt: torch.optim.Optimizer, *, max_steps: int | None,
                ckpt_every: int, save, progress: bool = False, desc: str = "") -> bool:
    """The remaining steps of the current epoch: forward, backward, Adam, and their bookkeeping.

    Step ``t`` of the epoch is ``loss = step(t)`` (the forward pass on batch t), then
    ``zero_grad``, ``loss.backward()``, ``opt.step()``. Its wall time goes to
    ``state["step_times"]`` and ``state["train_time_s"]``, its loss to ``state["epoch_losses"]``;
    ``save()`` (a checkpoint) runs every ``ckpt_every`` steps inside the epoch.

    .. math:: \\theta \\leftarrow \\mathrm{Adam}(\\theta, \\nabla_\\theta L_{\\mathcal{B}_t}), \\qquad
              t = t_0, \\ldots, \\lfloor n / B \\rfloor - 1

    Parameters
    ----------
    state : dict
        :func:`new_state`; ``step``, ``global_step`` advance.
    n_batches : int
        Steps per epoch.
    step : callable
        ``step(t) -> loss`` (scalar tensor with a graph).  If ``step`` has an attribute
        ``around`` (a callable returning a context manager), every step's forward, backward and
        update run inside ``step.around(t)`` (e.g. a peak-memory probe).
    opt : torch.optim.Optimizer
    max_steps : int or None
        Stop once ``state["global_step"]`` reaches it (an interruption).
    ckpt_every : int
    save : callable
        Writes a checkpoint (no argument).
    progress : bool
        A tqdm bar (stderr) over the epoch's steps.
    desc : str
        The bar's label.

    Returns
    -------
    bool
        True if ``max_steps`` interrupted the epoch (the caller checkpoints), else False.

    Thesis: §2.3.3 (mini-batch stochastic gradient descent), §4.4.1 (Adam)
    """
    import contextlib

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_batches, initial=state["step"], desc=desc, file=sys.stderr, mininterval=10.0,
                   dynamic_ncols=False)
    around = getattr(step, "around", None)
    interrupted = False
    try:
        while state["step"] < n_batches:
            t0 = time.perf_counter()
            with (around(state["step"]) if around is not None else contextlib.nullcontext()):
                loss = step(state["step"])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            dt = time.perf_counter() - t0
            state["train_time_s"] += dt
            state["step_times"].append(round(dt, 5))
            state["epoch_losses"].append(float(loss.detach()))
            state["step"] += 1
            state["global_step"] += 1
            if bar is not None:
                bar.update(1)
            if max_steps is not None and state["global_step"] >= max_steps:
                interrupted = True
                break
            if state["step"] % ckpt_every == 0 and state["step"] < n_batches:
                save()
    finally:
        if bar is not None:
            bar.close()
    return interrupted


def end_epoch(state: dict, ev) -> None:
    """Close an epoch in the bookkeeping: its evaluation becomes the final one, position to (e + 1, 0).

    .. math:: (e, t) \\leftarrow (e + 1, 0)

    Parameters
    ----------
    state : dict
    ev : dict or None
        The epoch's test metrics.

    Thesis: §2.3.3 (epochs of mini-batch training; infrastructure, no equation)
    """
    state["final_eval"] = ev
    state["epoch"] += 1
    state["step"] = 0
    state["epoch_losses"] = []


def _inputs(collated, cfg: TrainConfig):
    o, y = collated
    dt = getattr(torch, cfg.dtype)
    if o.data.dtype != dt:
        o = o.with_data(o.data.to(dt))
    if cfg.task == "orientation":
        y = y.to(dt)
    return models.model_input(o, cfg.octree), y


def loss_fn(task: str, out: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Cross-entropy (classification) or mean squared error on unit quaternions (orientation).

    .. math:: L_\\text{cls} = -\\frac{1}{B} \\sum_i \\log \\mathrm{softmax}(z_i)_{y_i}, \\qquad
              L_\\text{ori} = \\frac{1}{4B} \\sum_i \\lVert \\hat q_i - q_i \\rVert_2^2

    Parameters
    ----------
    task : {"classification", "orientation"}
    out : Tensor
        Logits (B, 10) or unit quaternions (B, 4).
    y : Tensor
        Labels (B,) int64 or quaternions (B, 4).

    Returns
    -------
    Tensor
        Scalar loss.

    Thesis: §4.4.1 (cross-entropy), §4.4.2.1 (mean squared error, Eq. 4.15)
    """
    return F.cross_entropy(out, y) if task == "classification" else F.mse_loss(out, y)


@torch.no_grad()
def predict(model, dataset, cfg: TrainConfig, batch: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Outputs and targets of ``model`` (eval mode) on every item of ``dataset``, in order.

    .. math:: \\{(f_\\theta(x_i), y_i)\\}_{i=1}^n

    Parameters
    ----------
    model : ShapeResNet
    dataset : torch Dataset of (GridOctree, target)
    cfg : TrainConfig
    batch : int

    Returns
    -------
    outputs : ndarray (n, 10) or (n, 4)
    targets : ndarray (n,) or (n, 4)

    Thesis: §4.4.1-§4.4.2 (evaluation on the test shapes)
    """
    from thesislib.octree import modelnet

    was = model.training
    model.eval()
    outs, ys = [], []
    for s in range(0, len(dataset), batch):
        x, y = _inputs(modelnet.collate([dataset[i] for i in range(s, min(s + batch, len(dataset)))]), cfg)
        outs.append(model(x).double().numpy())
        ys.append(y.numpy())
    model.train(was)
    return np.concatenate(outs), np.concatenate(ys)


def metrics(task: str, outputs: np.ndarray, targets: np.ndarray, n_classes: int = models.N_CLASSES) -> dict:
    """Accuracy and confusion matrix (rows: true class), or angular errors in degrees (Eq. 4.15).

    .. math:: \\mathrm{acc} = \\frac{1}{n} \\sum_i [\\arg\\max z_i = y_i], \\quad
              C_{ab} = |\\{i : y_i = a, \\hat y_i = b\\}|, \\quad
              \\phi_i = \\arccos(2 \\langle \\hat q_i, q_i \\rangle^2 - 1)

    Parameters
    ----------
    task : {"classification", "orientation"}
    outputs, targets : ndarray
        As :func:`predict`.
    n_classes : int

    Returns
    -------
    dict
        ``accuracy``, ``confusion``, ``per_class_accuracy``, ``loss`` or ``mean_angle_deg``,
        ``median_angle_deg``, ``angles_deg``, ``loss``.

    Thesis: §4.4.1 (Fig. 4.17-4.18), §4.4.2.1 (Eq. 4.15, Fig. 4.20)
    """
    from thesislib.octree import modelnet

    if task == "classification":
        pred = outputs.argmax(1)
        conf = np.zeros((n_classes, n_classes), dtype=np.int64)
        np.add.at(conf, (targets.astype(np.int64), pred), 1)
        z = outputs - outputs.max(1, keepdims=True)
        logp = z - np.log(np.exp(z).sum(1, keepdims=True))
        rows = conf.sum(1)
        return dict(accuracy=float((pred == targets).mean()), confusion=conf.tolist(),
                    per_class_accuracy=[float(conf[i, i] / rows[i]) if rows[i] else None for i in range(n_classes)],
                    loss=float(-logp[np.arange(len(targets)), targets.astype(np.int64)].mean()))
    ang = np.asarray(modelnet.angular_error(outputs, targets.astype(np.float64), degrees=True), dtype=np.float64)
    return dict(mean_angle_deg=float(ang.mean()), median_angle_deg=float(np.median(ang)),
                angles_deg=[round(float(a), 4) for a in ang], loss=float(((outputs - targets) ** 2).mean()))


# ----------------------------------------------------------------------------- the loop
def run(cfg: TrainConfig, train_set, test_set, out_dir: str | os.PathLike | None,
        ckpt_dir: str | os.PathLike | None = None, progress: bool = True, log=print) -> dict:
    """Train (resuming from a checkpoint if there is one), evaluate after every epoch, write results.

    .. math:: \\theta^\\star = \\mathrm{Adam}^{E \\lfloor n / B \\rfloor}(\\theta_0), \\qquad
              \\text{results} = \\text{metrics}(f_{\\theta^\\star}, \\text{test})

    Parameters
    ----------
    cfg : TrainConfig
    train_set, test_set : torch Datasets of (GridOctree, target)
        E.g. :class:`thesislib.octree.modelnet.ModelNetOctrees`.
    out_dir : path-like or None
        Where ``<run>.json`` goes (atomically; rank 0); None: nothing written.
    ckpt_dir : path-like, optional
        Checkpoint folder (default :func:`default_ckpt_dir`); the final weights go there too
        (``<run>.weights.pt``).
    progress : bool
        tqdm bar over the batches of each epoch (rank 0).
    log : callable
        Called with one line per epoch (rank 0).

    Returns
    -------
    dict
        The results (also written); ``"interrupted": True`` if ``cfg.max_steps`` stopped it.

    Raises
    ------
    ValueError
        If the batch does not split over the ranks, the data set is smaller than a batch, or
        an existing checkpoint belongs to another configuration.

    Thesis: §4.4.1 (Experimental Set-Up), §4.4.2.1
    """
    from thesislib.octree import bench, modelnet

    rank, world = _dist()
    if cfg.batch % world:
        raise ValueError(f"batch: {cfg.batch} does not split over {world} processes")
    if len(train_set) < cfg.batch:
        raise ValueError(f"train_set: {len(train_set)} items, fewer than one batch of {cfg.batch}")
    b_local = cfg.batch // world
    ckpt_dir = Path(ckpt_dir) if ckpt_dir is not None else default_ckpt_dir()
    ckpt_file = ckpt_dir / f"{cfg.name}.ckpt.pt"
    weights_file = ckpt_dir / f"{cfg.name}.weights.pt"

    torch.manual_seed(cfg.seed)
    model = models.build(cfg.task, cfg.resolution, cfg.octree).to(getattr(torch, cfg.dtype))
    if world > 1:
        # before the optimiser is built: the synchronised BN modules carry new Parameter objects
        # (same names, order and values), and an optimiser built first would never update them
        models.convert_sync_batchnorm(model)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    state = new_state(peak_step_mb=None)
    resumed = load_checkpoint(ckpt_file, cfg.resume_key(), model, opt)
    if resumed is not None:
        state = resumed
        if rank == 0:
            log(f"[{cfg.name}] resumed at epoch {state['epoch']} step {state['step']} ({ckpt_file})")
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, broadcast_buffers=False)  # BN buffers are synchronised by the sync BN

    def save_ckpt():
        if rank == 0:
            save_checkpoint(ckpt_file, cfg.resume_key(), model, opt, state)
        _barrier()

    n_batches = len(train_set) // cfg.batch
    interrupted = False
    t_wall = time.perf_counter()
    while state["epoch"] < cfg.epochs and not interrupted:
        epoch = state["epoch"]
        order = batch_order(len(train_set), cfg.batch, cfg.seed, epoch)
        for group in opt.param_groups:           # the step decay, recomputed on resume
            group["lr"] = cfg.lr_at(epoch)
        model.train()

        def step(t):
            x, y = _inputs(modelnet.collate([train_set[i] for i in order[t][rank * b_local:(rank + 1) * b_local]]), cfg)
            return loss_fn(cfg.task, net(x), y)

        def around(t):                         # peak memory of the third step (rank 0), once per run
            import contextlib

            if state["peak_step_mb"] is not None or state["global_step"] != 2 or rank != 0:
                return contextlib.nullcontext()

            @contextlib.contextmanager
            def probe():
                with bench.PeakRSS(interval=1e-3) as m:
                    yield
                state["peak_step_mb"] = m.peak / 1e6
            return probe()

        step.around = around
        interrupted = epoch_steps(state, n_batches, step, opt, max_steps=cfg.max_steps, ckpt_every=cfg.ckpt_every,
                                  save=save_ckpt, progress=progress and rank == 0,
                                  desc=f"{cfg.name} ep {epoch + 1}/{cfg.epochs}")
        if interrupted:
            save_ckpt()
            break
        # end of epoch: evaluate (rank 0; the other ranks wait), record, checkpoint
        ev = None
        if rank == 0:
            te = time.perf_counter()
            outs, ys = predict(model, test_set, cfg)
            ev = metrics(cfg.task, outs, ys)
            rec = dict(epoch=epoch + 1, lr=cfg.lr_at(epoch), train_loss=float(np.mean(state["epoch_losses"])),
                       test_loss=ev["loss"], eval_s=round(time.perf_counter() - te, 2),
                       train_time_s=round(state["train_time_s"], 2))
            rec.update({k: ev[k] for k in ("accuracy", "mean_angle_deg", "median_angle_deg") if k in ev})
            state["history"].append(rec)
            log(f"[{cfg.name}] " + " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                             for k, v in rec.items()))
        end_epoch(state, ev)
        save_ckpt()

    results = None
    if rank == 0:
        ev = state.get("final_eval") or {}
        times = np.asarray(state["step_times"][3:] or state["step_times"] or [float("nan")])
        results = dict(
            run=cfg.name, config=dataclasses.asdict(cfg), interrupted=interrupted,
            epochs_done=state["epoch"], steps=state["global_step"], world_size=world,
            threads=torch.get_num_threads(), n_train=len(train_set), n_test=len(test_set),
            parameters=models.parameter_count(model),
            train_time_s=round(state["train_time_s"], 2),
            step_time_s_median=float(np.median(times)), step_time_s_mean=float(times.mean()),
            peak_step_mb=state["peak_step_mb"], history=state["history"],
            classes=list(modelnet.CLASSES) if cfg.task == "classification" else None,
            weights=str(weights_file), command=" ".join(sys.argv) if sys.argv else "",
            torch=torch.__version__, cpu_count=os.cpu_count(),
            finished_utc=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            session_wall_s=round(time.perf_counter() - t_wall, 1),
        )
        results.update({k: v for k, v in ev.items() if k != "loss"})
        if not interrupted:
            atomic_write_bytes(weights_file, _torch_bytes(dict(
                state_dict=model.state_dict(), task=cfg.task, resolution=cfg.resolution, arch=cfg.arch,
                classes=list(modelnet.CLASSES), config=dataclasses.asdict(cfg))))
        if out_dir is not None:
            atomic_write_bytes(Path(out_dir) / f"{cfg.name}.json",
                               (json.dumps(results, indent=1) + "\n").encode())
    _barrier()
    return results


def datasets(task: str, resolution: int, seed: int = 0, progress: bool = True):
    """The train and test sets of a task from :class:`thesislib.octree.modelnet.ModelNetOctrees`.

    Classification: the 10 classes, canonical pose (the thesis uses no augmentation for the
    aligned ModelNet10). Orientation: the class chair, 10 random rotations within ±15° per axis
    and shape, seeded (the test set's rotations are fixed by seed 0 of the split "test").

    .. math:: \\mathcal{D} = \\{(O(\\mathcal{M}_s, R, \\text{rot}), y)\\}

    Parameters
    ----------
    task : {"classification", "orientation"}
    resolution : int
    seed : int
        Seed of the orientation rotations of the training set.
    progress : bool

    Returns
    -------
    train_set, test_set : ModelNetOctrees

    Thesis: §4.4.1 (ModelNet10 without augmentation), §4.4.2.1 (chair, ±15°)
    """
    from thesislib.octree import modelnet

    ori = task == "orientation"
    train = modelnet.ModelNetOctrees("train", resolution, orientation=ori, seed=0, in_memory=True, progress=progress)
    test = modelnet.ModelNetOctrees("test", resolution, orientation=ori, seed=0, in_memory=True, progress=progress)
    return train, test


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m thesislib.octree.train --task ... --res ... --arch ... --out DIR``.

    .. math:: \\text{argv} \\mapsto \\texttt{run}(\\text{TrainConfig}(\\ldots))

    Parameters
    ----------
    argv : sequence of str, optional

    Returns
    -------
    int
        Exit status.

    Thesis: §4.4.1 (Experimental Set-Up), §4.4.2.1
    """
    p = argparse.ArgumentParser(prog="python -m thesislib.octree.train", description=__doc__.split("\n")[0])
    p.add_argument("--task", choices=models.TASKS, required=True)
    p.add_argument("--res", type=int, required=True)
    p.add_argument("--arch", choices=ARCHS, default="octnet")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    p.add_argument("--ckpt-every", type=int, default=50)
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many steps (checkpointed)")
    p.add_argument("--lr-drop", type=int, nargs="*", default=[],
                   help="epochs (0-based) from which the learning rate is multiplied by --lr-gamma once more")
    p.add_argument("--lr-gamma", type=float, default=0.1)
    p.add_argument("--out", required=True, help="folder of the results JSON")
    p.add_argument("--ckpt-dir", default=None, help="checkpoint folder (default: outside git, in the cache)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1:
        import torch.distributed as dist

        dist.init_process_group("gloo")
    try:
        cfg = TrainConfig(a.task, a.res, a.arch, a.epochs, a.seed, a.batch, a.lr, a.weight_decay, a.dtype,
                          a.ckpt_every, a.max_steps, tuple(a.lr_drop), a.lr_gamma)
        train_set, test_set = datasets(cfg.task, cfg.resolution, progress=not a.no_progress and _dist()[0] == 0)
        run(cfg, train_set, test_set, a.out, a.ckpt_dir, progress=not a.no_progress,
            log=lambda s: print(s, flush=True))
    finally:
        if world > 1:
            import torch.distributed as dist

            dist.destroy_process_group()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
