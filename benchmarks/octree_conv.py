"""The octree convolution alone: forward and backward of every conv layer of a Fig. 4.13 training step.

One OctNet training step (batch 8, the occupancy grids of the registered bunny and ModelNet
shapes, cycled, as ``benchmarks/octree_training_step.py``) is run once to record the input of
every :class:`thesislib.octree.nn.OctConv3d` (structure, data, weight, bias) and the gradient
that reaches its output.  Then each layer's forward (``conv3x3x3``) and backward
(``conv3x3x3_backward`` with the gradients the step needs: no data gradient for the stem) are
timed, the median of ``--repeat`` calls after one warm-up call, and summed over the layers.

``--baseline REV`` also compiles ``thesislib/octree/csrc`` as it was at git revision ``REV``
(under another module name, in ``build/octree_ext_<rev>``) and times it on the same layers in the
same process, interleaved call by call with the current extension, so the old / new speed-up is
measured side by side on a shared machine; it also checks that both give the same results.

    .venv/bin/python benchmarks/octree_conv.py --res 64 128 --threads 1 --baseline HEAD~1

Thesis: §4.3.1.2, Eq. (4.10) (the operation), §4.4.1, Fig. 4.13 (the network)
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from thesislib.octree import bench, build, fast, models
from thesislib.octree import nn as onn

REPO = Path(__file__).resolve().parents[1]


def baseline_extension(rev: str):
    """Compile ``thesislib/octree/csrc`` at git revision ``rev`` as a separate module and load it."""
    from torch.utils import cpp_extension

    sha = subprocess.check_output(["git", "rev-parse", "--short", rev], cwd=REPO, text=True).strip()
    out = REPO / "build" / f"octree_ext_{sha}"
    src = out / "src"
    src.mkdir(parents=True, exist_ok=True)
    names = subprocess.check_output(["git", "ls-tree", "--name-only", f"{sha}:thesislib/octree/csrc"], cwd=REPO,
                                    text=True).split()
    for name in names:
        text = subprocess.check_output(["git", "show", f"{sha}:thesislib/octree/csrc/{name}"], cwd=REPO)
        if not (src / name).exists() or (src / name).read_bytes() != text:
            (src / name).write_bytes(text)
    with build._env_path(build.tool_path()):
        return cpp_extension.load(name=f"thesislib_octree_ext_{sha}", sources=[str(src / n) for n in names
                                                                               if n.endswith(".cpp")],
                                  extra_cflags=["-O3", "-fopenmp", "-fno-tree-loop-distribute-patterns", "-Wno-psabi"],
                                  extra_ldflags=["-fopenmp"], extra_include_paths=[str(src)],
                                  build_directory=str(out), verbose=False), sha


def record_layers(resolution: int, batch: int, seed: int = 0) -> list[dict]:
    """Inputs, weights and output gradients of every octree conv of one training step."""
    occ = np.stack([bench.occupancy(bench.MESHES[i % len(bench.MESHES)], resolution) for i in range(batch)])
    labels = torch.arange(batch) % models.N_CLASSES
    torch.manual_seed(seed)
    net = models.ShapeResNet(resolution, octree=True)
    layers = []
    apply = onn.OctConv3dFunction.apply

    def recording(data, weight, bias, structure):
        out = apply(data, weight, bias, structure)
        rec = dict(trees=structure.trees, prefix=structure.prefix_leafs, grid=list(structure.grid),
                   data=data.detach(), weight=weight.detach().contiguous(), bias=bias.detach(),
                   need_data=data.requires_grad)
        if out.requires_grad:
            out.register_hook(lambda g: rec.__setitem__("grad", g.detach().contiguous()))
        layers.append(rec)
        return out

    onn.OctConv3dFunction.apply = recording
    try:
        loss = F.cross_entropy(net(fast.from_occupancy(torch.from_numpy(occ))), labels)
        loss.backward()
    finally:
        onn.OctConv3dFunction.apply = apply
    return layers


def calls(ext, L: dict):
    """(forward, backward) closures of one layer on extension ``ext``."""
    args = (L["trees"], L["prefix"], L["data"], L["grid"])
    return (lambda: ext.conv3x3x3(*args, L["weight"], L["bias"]),
            lambda: ext.conv3x3x3_backward(*args, L["weight"], L["grad"], L["need_data"], True))


CLOCK = time.perf_counter  # main() switches to the thread's CPU time with one thread


def median_time(f, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t = CLOCK()
        f()
        ts.append(CLOCK() - t)
    return statistics.median(ts)


def measure(resolution: int, batch: int, repeat: int, exts: dict) -> dict:
    layers = record_layers(resolution, batch)
    totals = {name: dict(fwd=0.0, bwd=0.0) for name in exts}
    print(f"\n{resolution}^3, batch {batch}: {len(layers)} conv layers")
    print(f"{'C_in':>5s} {'C_out':>5s} {'leaves':>8s} {'dgrad':>5s} " +
          " ".join(f"{n + ' fwd ms':>12s} {n + ' bwd ms':>12s} {'b/f':>5s}" for n in exts))
    for L in layers:
        fb = {name: calls(ext, L) for name, ext in exts.items()}
        for f, b in fb.values():  # warm-up
            f(), b()
        t = {name: dict(fwd=[], bwd=[]) for name in exts}
        for _ in range(repeat):  # interleaved, so load changes hit every variant alike
            for name, (f, b) in fb.items():
                t[name]["fwd"].append(median_time(f, 1))
                t[name]["bwd"].append(median_time(b, 1))
        cells = []
        for name in exts:
            fw, bw = statistics.median(t[name]["fwd"]), statistics.median(t[name]["bwd"])
            totals[name]["fwd"] += fw
            totals[name]["bwd"] += bw
            cells.append(f"{1e3 * fw:12.2f} {1e3 * bw:12.2f} {bw / fw:5.2f}")
        print(f"{L['data'].shape[1]:5d} {L['weight'].shape[0]:5d} {L['data'].shape[0]:8d} {str(L['need_data'])[0]:>5s} "
              + " ".join(cells), flush=True)
    for name, tt in totals.items():
        print(f"total {name}: forward {tt['fwd']:.3f} s, backward {tt['bwd']:.3f} s, backward/forward "
              f"{tt['bwd'] / tt['fwd']:.2f}, forward+backward {tt['fwd'] + tt['bwd']:.3f} s")
    names = list(exts)
    if len(names) == 2:
        a, b = (totals[n] for n in names)
        print(f"speed-up of {names[1]} over {names[0]} (time ratio old / new): forward {a['fwd'] / b['fwd']:.2f}x, backward "
              f"{a['bwd'] / b['bwd']:.2f}x, forward+backward {(a['fwd'] + a['bwd']) / (b['fwd'] + b['bwd']):.2f}x")
    return totals


def check_same(exts: dict, resolution: int) -> None:
    """Both extensions give the same forward and backward on the layers of a small step."""
    (n0, e0), (n1, e1) = exts.items()
    worst = 0.0
    for L in record_layers(resolution, 2):
        for x, y in zip(calls(e0, L), calls(e1, L)):
            for u, v in zip(*(r if isinstance(r, (list, tuple)) else [r] for r in (x(), y()))):
                if u is None or v is None:
                    assert u is None and v is None
                    continue
                worst = max(worst, float((u - v).abs().max() / (u.abs().max() + 1e-30)))
    print(f"{n0} vs {n1} at {resolution}^3: largest relative difference {worst:.1e}")
    assert worst < 1e-4, worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=int, nargs="+", default=[64, 128])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--baseline", default=None, help="git revision whose csrc to time side by side")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    global CLOCK
    if a.threads == 1:  # the calling thread does all the work: its CPU time ignores the other jobs' share
        CLOCK = time.thread_time
    exts = {}
    if a.baseline:
        old, sha = baseline_extension(a.baseline)
        exts[sha] = old
    exts["current"] = fast._extension.extension()
    if a.baseline:
        check_same(exts, 16)
    print(f"{a.threads} thread(s), {'CPU' if a.threads == 1 else 'wall'} time; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for r in a.res:
        measure(r, a.batch, a.repeat, exts)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(main())
