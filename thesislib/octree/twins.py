r"""Trained weights run in the other representation: where the OctNet/dense gap comes from (§4.4.1).

An OctNet and its dense twin share one ``state_dict`` (:func:`thesislib.octree.models.dense_twin`),
so a network trained in one representation can be *evaluated* in the other. The two functions
differ only in the representation of the features: the OctNet keeps every feature map constant
on the leaves of the input's grid-octree, i.e. it replaces each convolution output by its
average over every cell (Eq. 4.7, 4.10),

.. math:: f^\text{oct}_\theta = \text{ten2oc} \circ f^{(L)}_\theta \circ \text{oc2ten} \circ \cdots
          \circ \text{ten2oc} \circ f^{(1)}_\theta \circ \text{oc2ten}, \qquad
          f^\text{dense}_\theta = f^{(L)}_\theta \circ \cdots \circ f^{(1)}_\theta ,

while the dense twin lets features vary inside the large (empty) cells. The 2 x 2 table of
test accuracies {trained as OctNet, trained dense} x {evaluated as OctNet, evaluated dense}
separates the two possible causes of a gap between the equal-budget runs: *training* (the
OctNet finds worse weights) shows as a gap in the "evaluated dense" column, *representation*
(the cell-averaged features lose information the classifier uses) as the OctNet-trained
weights scoring higher when evaluated dense than as an OctNet.

Command line (after the equal-budget runs, whose weights are in the checkpoint folder)::

    python -m thesislib.octree.twins --res 32 --seeds 0 1 2 --out data/results/octnet/equal-budget/twins-r32.json

Thesis: §4.4.1 (Fig. 4.17: "despite its pooled representation, OctNet performs on par with its
DenseNet counterpart"), §4.3.1.2 (Eq. 4.6-4.7: oc2ten, ten2oc with average pooling)
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from thesislib import atomic
from thesislib.octree import models
from thesislib.octree import train as T

ARCHS = ("octnet", "dense")


def load_weights(path: str | Path) -> models.ShapeResNet:
    r"""The network a training run wrote (``<run>.weights.pt``), in eval mode, as it was trained.

    .. math:: \theta \leftarrow \texttt{torch.load}(\text{path})

    Parameters
    ----------
    path : str or Path
        A weights file of :func:`thesislib.octree.train.run` (keys ``state_dict``, ``task``,
        ``resolution``, ``arch``).

    Returns
    -------
    ShapeResNet
        The OctNet (``arch == "octnet"``) or the dense twin, weights loaded, eval mode.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist (the run has not been trained on this machine).
    ValueError
        If the file lacks one of the keys above.

    Thesis: §4.4.1 (the trained classifiers of Fig. 4.17)
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"path: no weights file {path} (train the run first, e.g. "
                                f"tools/octnet_classification_runs.sh)")
    w = torch.load(path, map_location="cpu", weights_only=True)
    missing = [k for k in ("state_dict", "task", "resolution", "arch") if not isinstance(w, dict) or k not in w]
    if missing:
        raise ValueError(f"path: {path} is not a weights file of thesislib.octree.train (missing {missing})")
    if w["arch"] not in ARCHS:
        raise ValueError(f"path: {path} has arch {w['arch']!r}, expected one of {ARCHS}")
    return models.from_checkpoint(w)


def cross_accuracy(model: models.ShapeResNet, test_set) -> dict[str, float]:
    r"""Test accuracy of one trained classifier evaluated as an OctNet and as its dense twin.

    .. math:: \mathrm{acc}_r = \frac{1}{n}\sum_i \bigl[\arg\max f^{r}_\theta(x_i) = y_i\bigr],
              \qquad r \in \{\text{octnet}, \text{dense}\}

    Parameters
    ----------
    model : ShapeResNet
        A classifier in either representation (``model.task == "classification"``).
    test_set : ModelNetOctrees
        Items (GridOctree, label) at ``model.resolution``.

    Returns
    -------
    dict
        ``{"octnet": acc, "dense": acc}`` (the same weights in both).

    Raises
    ------
    ValueError
        If ``model`` is not a classifier.

    Thesis: §4.4.1 (OctNet vs DenseNet at equal parameters)
    """
    if getattr(model, "task", None) != "classification":
        raise ValueError(f"model: needs a classifier, got task {getattr(model, 'task', None)!r}")
    out = {}
    for arch in ARCHS:
        m = model if model.octree == (arch == "octnet") else models.dense_twin(model)
        cfg = T.TrainConfig("classification", model.resolution, arch)
        logits, y = T.predict(m, test_set, cfg)
        out[arch] = float((logits.argmax(1) == y).mean())
    return out


def twin_table(resolution: int, seeds: Sequence[int], ckpt_dir: str | Path, test_set=None) -> dict:
    r"""The 2 x 2 accuracy table (trained as x evaluated as) of the equal-budget runs, per seed.

    .. math:: A_{s}[t, e] = \mathrm{acc}\bigl(f^{e}_{\theta_{t,s}}\bigr), \qquad
              t, e \in \{\text{octnet}, \text{dense}\}

    Parameters
    ----------
    resolution : int
    seeds : sequence of int
    ckpt_dir : str or Path
        Folder of ``classification-{arch}-r{R}-s{seed}.weights.pt``.
    test_set : ModelNetOctrees, optional
        Defaults to the 250 test shapes at ``resolution``.

    Returns
    -------
    dict
        ``{"resolution", "seeds", "runs": {run: {"trained": arch, "seed": s, "evaluated": {arch: acc}}},
        "mean": {trained: {evaluated: acc}}}``.

    Thesis: §4.4.1 (Fig. 4.17)
    """
    if test_set is None:
        _, test_set = T.datasets("classification", resolution, progress=False)
    runs, acc = {}, {t: {e: [] for e in ARCHS} for t in ARCHS}
    for s in seeds:
        for t in ARCHS:
            name = f"classification-{t}-r{resolution}-s{s}"
            ev = cross_accuracy(load_weights(Path(ckpt_dir) / f"{name}.weights.pt"), test_set)
            runs[name] = dict(trained=t, seed=int(s), evaluated=ev)
            for e in ARCHS:
                acc[t][e].append(ev[e])
    return dict(resolution=int(resolution), seeds=[int(s) for s in seeds], n_test=len(test_set), runs=runs,
                mean={t: {e: float(np.mean(v)) for e, v in d.items()} for t, d in acc.items()})


def main(argv: Sequence[str] | None = None) -> int:
    r"""Command line: ``python -m thesislib.octree.twins --res R --seeds S ... --out FILE``.

    .. math:: \text{argv} \mapsto \texttt{twin\_table}(R, S)

    Parameters
    ----------
    argv : sequence of str, optional

    Returns
    -------
    int
        Exit status.

    Thesis: §4.4.1 (Fig. 4.17)
    """
    p = argparse.ArgumentParser(prog="python -m thesislib.octree.twins", description=__doc__.split("\n")[0])
    p.add_argument("--res", type=int, required=True)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--ckpt-dir", default=None, help="folder of the runs' weights (default: the equal-budget runs')")
    p.add_argument("--out", required=True, help="results JSON")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    ckpt = Path(a.ckpt_dir) if a.ckpt_dir else T.default_ckpt_dir() / "equal-budget"
    table = twin_table(a.res, a.seeds, ckpt)
    table["command"] = " ".join(["python -m thesislib.octree.twins"] + list(sys.argv[1:] if argv is None else argv))
    atomic.write_json(Path(a.out), table)
    for name, r in table["runs"].items():
        print(name, " ".join(f"as {e}: {v:.3f}" for e, v in r["evaluated"].items()))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
