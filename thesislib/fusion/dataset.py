"""Dataset builder of the fusion experiments: per ModelNet10 shape, inputs and ground truth.

Per shape (a ModelNet10 mesh normalised into the 3 m cube) the builder renders the 80 noise-free
ground-truth views (:func:`thesislib.fusion.evaluate.ground_truth`) and the input views (the
:data:`MAX_VIEWS` = 6 first of the seeded, nested view draw, 640 x 480), and writes

``<root>/<CODE_VERSION>/<split>/<cls>/<name>.pt`` (``torch.save``, load with :func:`load_sample`)::

    {"meta":   {name, cls, split, sha256, seed, sample_seed, n_views, sigma, views (all 6),
                resolutions, n_gt_views, gt_image_scale, code_version},
     "target": {R: octree},                           # ground-truth TSDF (metres), 1 channel
     "inputs": {R: {"occ"|"tdf_occ"|"tsdf"|"hist": octree}},   # N = n_views noisy views
     "depths": float32 (6, 480, 640)}                 # noise-free renders of the 6 input views

where an octree is ``{"trees": int32 (n, 4), "data": float32 (n_leaves, C), "grid": (1, R/8, R/8, R/8)}``
(:func:`thesislib.octree.fast.make_octree`); the inputs use the first ``n_views`` of the 6 views
with the noise of Eq. (4.21) drawn from ``sample_seed`` (:func:`sample_seed`). Other view counts and
noise levels are recomputed from ``depths`` with the same seeds
(:func:`thesislib.fusion.evaluate.noisy_inputs`).

Files are written atomically; a run skips the shapes whose file exists (resumable); everything
depends only on ``(seed, shape)`` (reproducible). The cache lives outside git:
``$THESISLIB_CACHE/fusion`` or ``~/.cache/thesislib/fusion``.

Categories (Table 4.8): the shipped networks are trained on :data:`SEEN_CLASSES` (chair, desk) only;
the "unseen" rows use test shapes of :data:`UNSEEN_CLASSES`, four other ModelNet10 classes
(:mod:`thesislib.fusion.robustness`). The thesis trains on all categories but two held out of its
ModelNet40 selection (airplane, desk); here the training set is the smaller one (CPU budget).

CLI::

    python -m thesislib.fusion.dataset --classes chair desk --n-train 20 --n-test 10 --res 32 64

Thesis: §4.4.4.4 (data generation, Fig. 4.29), Table 4.8 (seen vs unseen categories)
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from thesislib.fusion import encodings as _enc
from thesislib.fusion import evaluate as _ev
from thesislib.fusion import grid as _grid
from thesislib.fusion import views as _views

__all__ = ["CODE_VERSION", "MAX_VIEWS", "UNSEEN_CLASSES", "SEEN_CLASSES", "default_root",
           "sample_seed", "sample_path", "sample_inputs", "build_sample", "load_sample", "octree_to_dict",
           "octree_from_dict", "RESUME_KEYS", "build", "list_samples", "FusionSamples", "main"]

CODE_VERSION = "fusion-v1"

#: Input views rendered per shape (the largest N of Table 4.4).
MAX_VIEWS = 6

#: ModelNet10 classes the shipped OctNetFusion networks are trained on ("seen" in Table 4.8).
SEEN_CLASSES = ("chair", "desk")

#: ModelNet10 classes of the "unseen" rows of Table 4.8 (none of them in training).
UNSEEN_CLASSES = ("bed", "monitor", "sofa", "table")


def default_root() -> Path:
    """Cache folder: ``$THESISLIB_CACHE/fusion`` or ``~/.cache/thesislib/fusion``.

    .. math:: \\text{root} = \\texttt{\\$THESISLIB\\_CACHE/fusion}

    Returns
    -------
    pathlib.Path

    Thesis: §4.4.4.4 (pre-computed inputs and targets)
    """
    env = os.environ.get("THESISLIB_CACHE")
    return (Path(env) if env else Path.home() / ".cache" / "thesislib") / "fusion"


def sample_seed(seed: int, name: str) -> int:
    """Seed of one shape's view draw and noise: a function of the run seed and the shape name.

    .. math:: s_{\\text{shape}} = \\operatorname{sha256}(\\text{seed} \\,|\\, \\text{name}) \\bmod 2^{31}

    Parameters
    ----------
    seed : int
        Run seed (>= 0).
    name : str
        Shape name (file stem).

    Returns
    -------
    int

    Raises
    ------
    ValueError
        If ``seed`` is negative or not an integer.

    Thesis: §4.4.4.4 (reproducible inputs)
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: needs a non-negative integer, got {seed!r}")
    return int(hashlib.sha256(f"{int(seed)}|{name}".encode()).hexdigest()[:8], 16) % (2 ** 31)


def sample_path(root, split: str, cls: str, name: str) -> Path:
    """Location of one shape's file.

    .. math:: \\text{root}/\\text{version}/\\text{split}/\\text{cls}/\\text{name}.pt

    Parameters
    ----------
    root : path-like
    split, cls, name : str

    Returns
    -------
    pathlib.Path

    Thesis: §4.4.4.4 (pre-computed inputs and targets)
    """
    return Path(root) / CODE_VERSION / split / cls / f"{name}.pt"


def octree_to_dict(o) -> dict:
    """A grid-octree as plain tensors (for ``torch.save`` with ``weights_only``).

    .. math:: O \\mapsto (\\text{trees}, \\text{data}, \\text{grid})

    Parameters
    ----------
    o : thesislib.octree.fast.GridOctree

    Returns
    -------
    dict

    Thesis: §4.3.1.1, Fig. 4.4 (bit strings and data array)
    """
    return {"trees": o.trees.clone(), "data": o.data.to(torch.float32).clone(), "grid": tuple(int(g) for g in o.grid)}


def octree_from_dict(d: dict):
    """Inverse of :func:`octree_to_dict`.

    .. math:: (\\text{trees}, \\text{data}, \\text{grid}) \\mapsto O

    Parameters
    ----------
    d : dict

    Returns
    -------
    thesislib.octree.fast.GridOctree

    Raises
    ------
    ValueError
        If the fields are inconsistent (from :func:`thesislib.octree.fast.make_octree`).

    Thesis: §4.3.1.1, Fig. 4.4
    """
    from thesislib.octree import fast

    return fast.make_octree(d["trees"], d["data"], tuple(d["grid"]))


def sample_inputs(mesh, name: str, n_views: int = 4, sigma: float = 0.02, seed: int = 0):
    """The noisy input views of a shape exactly as the dataset (and the result files) use them.

    The views are the ``n_views`` of the shape's seeded, nested draw, in the order of its
    :data:`MAX_VIEWS` stored views, with the noise of Eq. (4.21) drawn from :func:`sample_seed`;
    only these views are rendered.

    .. math:: d_n^{(i)} = d^{(i)}\\bigl(1 + \\mathcal{N}(0, \\sigma^2)\\bigr), \\quad
              i \\in \\text{input\\_view\\_indices}(N, s_{\\text{shape}})

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Any pose and scale (normalised here).
    name : str
        Shape name (seeds the sample).
    n_views : int
        :math:`N \\le` :data:`MAX_VIEWS`.
    sigma : float
        Noise of Eq. (4.21).
    seed : int
        Run seed.

    Returns
    -------
    (depths, cameras, views)
        float32 (N, 480, 640) noisy z-depths, their cameras, their indices among the 80 views.

    Raises
    ------
    ValueError
        If ``n_views`` is not in [1, MAX_VIEWS]; as the functions it calls.

    Thesis: §4.4.4.4, Eq. (4.21), Fig. 4.29b
    """
    if isinstance(n_views, bool) or not isinstance(n_views, int) or not 1 <= n_views <= MAX_VIEWS:
        raise ValueError(f"n_views: needs an integer in [1, {MAX_VIEWS}], got {n_views!r}")
    s = sample_seed(seed, name)
    idx, cams = _ev.input_cameras(MAX_VIEWS, s)
    sub = np.isin(idx, _views.input_view_indices(n_views, s))
    cams = [c for c, keep in zip(cams, sub) if keep]
    clean = _views.render_depths(_grid.normalize_mesh(mesh), cams)
    return _ev.noisy_inputs(clean, sigma, s), cams, [int(k) for k in idx[sub]]


def build_sample(mesh, *, name: str, cls: str = "", split: str = "", sha256: str = "",
                 resolutions: Sequence[int] = (32, 64), n_views: int = 4, sigma: float = 0.02,
                 seed: int = 0) -> dict:
    """Inputs and ground truth of one shape (the content of a dataset file).

    .. math:: t_R = \\mathrm{tsdf}_R(\\text{80 clean views}), \\qquad
              x_R^{e} = \\mathrm{encode}_e\\bigl(d^{(1..N)}(1 + \\mathcal{N}(0, \\sigma^2))\\bigr)

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Any pose and scale (normalised here).
    name, cls, split, sha256 : str
        Recorded in ``meta``; ``name`` also seeds the sample.
    resolutions : sequence of int
        :math:`R` values.
    n_views : int
        :math:`N \\le` :data:`MAX_VIEWS` for the stored encodings.
    sigma : float
        Noise of Eq. (4.21).
    seed : int
        Run seed.

    Returns
    -------
    dict
        See the module docstring.

    Raises
    ------
    ValueError
        If ``n_views`` is not in [1, MAX_VIEWS]; as the functions it calls.

    Thesis: §4.4.4.4, Fig. 4.29
    """
    if isinstance(n_views, bool) or not isinstance(n_views, int) or not 1 <= n_views <= MAX_VIEWS:
        raise ValueError(f"n_views: needs an integer in [1, {MAX_VIEWS}], got {n_views!r}")
    res = sorted({_grid.check_resolution(r, "resolutions") for r in resolutions})
    s = sample_seed(seed, name)
    world = _grid.normalize_mesh(mesh)
    idx, cams = _ev.input_cameras(MAX_VIEWS, s)
    clean = _views.render_depths(world, cams)
    sub = np.isin(idx, _views.input_view_indices(n_views, s))
    noisy = _ev.noisy_inputs(clean[sub], sigma, s)
    sub_cams = [c for c, keep in zip(cams, sub) if keep]
    targets = _ev.ground_truth(world, res)
    out = {"meta": {"name": name, "cls": cls, "split": split, "sha256": sha256, "seed": int(seed),
                    "sample_seed": s, "n_views": int(n_views), "sigma": float(sigma),
                    "views": [int(k) for k in idx], "input_views": [int(k) for k in idx[sub]],
                    "resolutions": res, "n_gt_views": _views.N_GT_VIEWS,
                    "gt_image_scale": _ev.GT_IMAGE_SCALE, "code_version": CODE_VERSION},
           "target": {}, "inputs": {}, "depths": torch.from_numpy(clean)}
    from thesislib.octree import fast

    for r in res:
        out["target"][r] = octree_to_dict(fast.from_dense(targets[r].to(torch.float32)[None, None].contiguous()))
        out["inputs"][r] = {e: octree_to_dict(_enc.encode_octree(noisy, sub_cams, r, e)) for e in _enc.ENCODINGS}
    return out


def _save_atomic(obj, path: Path) -> None:
    """``torch.save`` into memory, then an atomic write: the bytes depend only on ``obj``.

    (``torch.save`` to a path names the zip archive's folder after the file, so saving to a
    random temporary name and renaming gave different bytes for the same sample.)
    """
    from thesislib.atomic import save_torch

    save_torch(obj, path)


#: Settings of ``meta`` that a resumed build must share with the files already there.
RESUME_KEYS = ("code_version", "seed", "n_views", "sigma", "resolutions", "n_gt_views", "gt_image_scale")


def _check_existing(path: Path, want: dict) -> None:
    """Raise if an existing dataset file was built with other settings (a resume must not mix them)."""
    try:
        meta = torch.load(path, map_location="cpu", weights_only=True, mmap=True)["meta"]
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported the same way
        raise ValueError(f"root: existing dataset file {path} cannot be read ({exc}); delete it to rebuild") from exc
    diff = {k: (meta.get(k), v) for k, v in want.items() if meta.get(k) != v}
    if diff:
        raise ValueError(f"root: existing dataset file {path} was built with other settings "
                         + ", ".join(f"{k}={a!r} (now {b!r})" for k, (a, b) in diff.items())
                         + "; use another --out or delete the folder")


def load_sample(path) -> dict:
    """Read a dataset file; octrees become :class:`thesislib.octree.fast.GridOctree`.

    .. math:: \\text{file} \\mapsto (\\text{meta}, t_R, x_R^{e}, d)

    Parameters
    ----------
    path : path-like

    Returns
    -------
    dict
        As the module docstring, with GridOctree values.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.

    Thesis: §4.4.4.4 (pre-computed inputs and targets)
    """
    raw = torch.load(Path(path), weights_only=True)
    raw["target"] = {r: octree_from_dict(d) for r, d in raw["target"].items()}
    raw["inputs"] = {r: {e: octree_from_dict(d) for e, d in encs.items()} for r, encs in raw["inputs"].items()}
    return raw


def list_samples(root=None, split: str = "train", classes: Sequence[str] | None = None) -> list[Path]:
    """Dataset files present for a split (sorted), optionally of some classes only.

    .. math:: \\{\\text{root}/\\text{version}/\\text{split}/\\text{cls}/*.pt\\}

    Parameters
    ----------
    root : path-like, optional
        Default :func:`default_root`.
    split : str
    classes : sequence of str, optional

    Returns
    -------
    list of Path

    Thesis: §4.4.4.4; Table 4.8 (subsets by category)
    """
    base = Path(root) if root is not None else default_root()
    folder = base / CODE_VERSION / split
    if not folder.is_dir():
        return []
    out = []
    for cls_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
        if classes is None or cls_dir.name in classes:
            # hidden names are temporary files of an interrupted write (pathlib's glob lists them)
            out.extend(sorted(p for p in cls_dir.glob("*.pt") if not p.name.startswith(".")))
    return out


def build(classes: Sequence[str], n_train: int, n_test: int, resolutions: Sequence[int] = (32, 64),
          n_views: int = 4, sigma: float = 0.02, seed: int = 0, root=None, progress: bool = True,
          log=None) -> int:
    """Build every missing dataset file (the first ``n_train``/``n_test`` shapes of each class).

    .. math:: \\text{work} = \\{s : \\text{sample\\_path}(s) \\text{ missing}\\}

    Parameters
    ----------
    classes : sequence of str
        ModelNet10 classes.
    n_train, n_test : int
        Shapes per class and split (in archive order).
    resolutions, n_views, sigma, seed
        As :func:`build_sample`.
    root : path-like, optional
        Default :func:`default_root`.
    progress : bool
        tqdm bar on stderr.
    log : callable, optional
        Called with one line per built shape.

    Returns
    -------
    int
        Files written.

    Raises
    ------
    ValueError
        If a class is unknown or a count negative, or a file already under ``root`` was built
        with other settings (:data:`RESUME_KEYS`) or cannot be read.

    Notes
    -----
    Resuming: files are written whole (``os.replace``) and their bytes depend only on the
    settings and the shape, so an interrupted run restarted with the same arguments ends with
    the files an uninterrupted run writes; temporary files a killed run leaves are ignored.

    Thesis: §4.4.4.4 (100/5/20 samples per category in the thesis; fewer here)
    """
    from thesislib.octree import modelnet

    root = Path(root) if root is not None else default_root()
    for name, v in (("n_train", n_train), ("n_test", n_test)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{name}: needs an integer >= 0, got {v!r}")
    for c in classes:
        if c not in modelnet.CLASSES:
            raise ValueError(f"classes: {c!r} is not a ModelNet10 class {modelnet.CLASSES}")
    want = {"code_version": CODE_VERSION, "seed": int(seed), "n_views": int(n_views), "sigma": float(sigma),
            "resolutions": sorted({_grid.check_resolution(r, "resolutions") for r in resolutions}),
            "n_gt_views": _views.N_GT_VIEWS, "gt_image_scale": _ev.GT_IMAGE_SCALE}
    todo = []
    for split, n in (("train", n_train), ("test", n_test)):
        for c in classes:
            for sh in modelnet.shapes(split, classes=[c])[:n]:
                p = sample_path(root, split, c, sh.name)
                if p.is_file():
                    _check_existing(p, want)
                else:
                    todo.append((split, sh))
    from tqdm import tqdm

    written = 0
    for split, sh in tqdm(todo, desc="fusion samples", unit="shape", disable=not progress,
                          file=sys.stderr, mininterval=2.0):
        t0 = time.perf_counter()
        mesh = modelnet.load_shape(sh)
        sample = build_sample(mesh, name=sh.name, cls=sh.cls, split=split, sha256=sh.sha256,
                              resolutions=resolutions, n_views=n_views, sigma=sigma, seed=seed)
        _save_atomic(sample, sample_path(root, split, sh.cls, sh.name))
        written += 1
        if log is not None:
            log(f"{split}/{sh.name} {time.perf_counter() - t0:.1f}s")
    return written


class FusionSamples(torch.utils.data.Dataset):
    """Dataset files of a split as ``(input octree, target octree)`` pairs for training.

    .. math:: i \\mapsto (x_R^{e}, t_R)

    Parameters
    ----------
    split : str
    resolution : int
        :math:`R` of inputs and target.
    encoding : {"occ", "tdf_occ", "tsdf", "hist"}
    classes : sequence of str, optional
    root : path-like, optional

    Raises
    ------
    ValueError
        If no file matches or ``encoding`` is unknown.

    Thesis: §4.4.4.4 (training pairs), Table 4.2 (encodings)
    """

    def __init__(self, split: str, resolution: int, encoding: str = "hist",
                 classes: Sequence[str] | None = None, root=None):
        if encoding not in _enc.ENCODINGS:
            raise ValueError(f"encoding: needs one of {_enc.ENCODINGS}, got {encoding!r}")
        self.files = list_samples(root, split, classes)
        if not self.files:
            raise ValueError(f"split: no dataset files for {split!r} (classes {classes}) under "
                             f"{root or default_root()}; build them with python -m thesislib.fusion.dataset")
        self.resolution = _grid.check_resolution(resolution)
        self.encoding = encoding

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, i: int):
        s = load_sample(self.files[i])
        return s["inputs"][self.resolution][self.encoding], s["target"][self.resolution]


def main(argv: Sequence[str] | None = None) -> int:
    """CLI of the dataset builder (see the module docstring).

    .. math:: \\text{classes} \\times \\{\\text{train}, \\text{test}\\} \\to \\text{files}

    Parameters
    ----------
    argv : sequence of str, optional

    Returns
    -------
    int
        Exit status.

    Thesis: §4.4.4.4 (data generation)
    """
    ap = argparse.ArgumentParser(prog="python -m thesislib.fusion.dataset", description=__doc__.splitlines()[0])
    ap.add_argument("--classes", nargs="+", default=["chair", "desk"])
    ap.add_argument("--n-train", type=int, default=20)
    ap.add_argument("--n-test", type=int, default=10)
    ap.add_argument("--res", type=int, nargs="+", default=[32, 64])
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--sigma", type=float, default=0.02)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="cache root (default $THESISLIB_CACHE/fusion)")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    n = build(a.classes, a.n_train, a.n_test, a.res, a.views, a.sigma, a.seed, a.out,
              log=lambda line: print(line, flush=True))
    print(f"wrote {n} files under {a.out or default_root()}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
