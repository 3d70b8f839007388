"""A full training step of the Fig. 4.13 ResNet, OctNet vs its dense twin, side by side (Thesis §4.4.1).

One step = build the input (grid-octree, or the dense occupancy tensor), forward, cross-entropy,
backward, Adam update (lr 10⁻³, weight decay 10⁻⁴), batch 8, on the occupancy grids of the
registered meshes (bunny and ModelNet shapes, cycled). Both networks start from the same weights
(one state_dict). Per resolution it prints the best wall time of ``--repeat`` steps after one
warm-up step, the peak RSS growth of the first step (:class:`thesislib.octree.bench.PeakRSS`)
and the ratios dense / OctNet; the two networks are measured one right after the other in the
same process, so the ratios compare like with like on a shared machine.

The timed steps are interleaved (OctNet, dense, OctNet, dense, ...), so a load that changes
during the run hits both alike. ``--baseline REV`` also times the OctNet with the octree
convolution of the C++ extension as it was at git revision ``REV`` (compiled beside the current
one, see ``benchmarks/octree_conv.py``; the rest of the step is today's code), interleaved too, so
the speed-up of a conv change is measured in the same run as the ratios.

Targets (issue 12): ≥ 8× faster at 64³, ≥ 15× at 128³, ≤ 1/4 of the dense peak memory.

    .venv/bin/python benchmarks/octree_training_step.py            # 64³ and 128³
    .venv/bin/python benchmarks/octree_training_step.py --quick    # 16³ and 32³, seconds
    .venv/bin/python benchmarks/octree_training_step.py --res 128 --baseline HEAD~1
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from thesislib.octree import bench, fast, models

RESULTS = Path(__file__).resolve().parent / "results"


def step_fn(net, occ: np.ndarray, labels: torch.Tensor, octree: bool):
    """One training step (input building included) of ``net`` with its own Adam optimiser."""
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)

    def step():
        x = fast.from_occupancy(torch.from_numpy(occ)) if octree else torch.from_numpy(occ[:, None].astype(np.float32))
        loss = F.cross_entropy(net(x), labels)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return float(loss.detach())

    return step


@contextlib.contextmanager
def conv_extension(ext):
    """Run the octree convolution (``fast.conv3x3x3`` and its backward) on extension ``ext``."""
    old = fast.conv._ext
    fast.conv._ext = ext if ext is not None else old
    try:
        yield
    finally:
        fast.conv._ext = old


def measure(resolution: int, batch: int, repeat: int, seed: int = 0, baseline=None) -> dict:
    occ = np.stack([bench.occupancy(bench.MESHES[i % len(bench.MESHES)], resolution) for i in range(batch)])
    labels = torch.arange(batch) % models.N_CLASSES
    torch.manual_seed(seed)
    octnet = models.ShapeResNet(resolution, octree=True)
    dense = models.dense_twin(octnet)
    row = dict(resolution=resolution, batch=batch, repeat=repeat,
               leaves=int(fast.from_occupancy(torch.from_numpy(occ)).n_leaves), voxels=int(occ.size))
    variants = [("octnet", octnet, True, None), ("dense", dense, False, None)]
    if baseline is not None:
        ext, sha = baseline
        variants.append((f"octnet_{sha}", models.dense_twin(dense), True, ext))  # same start weights
    steps = {}
    for name, net, octree, ext in variants:
        step = step_fn(net, occ, labels, octree)
        with conv_extension(ext):
            t_first, peak, loss0 = bench.measure(step, 1)        # first step: memory (allocations included)
        steps[name] = (step, ext)
        row[f"{name}_first_s"], row[f"{name}_mb"], row[f"{name}_loss0"] = t_first, peak / 1e6, loss0
        row[f"{name}_s"] = float("inf")
    for _ in range(repeat):                                       # then the best of `repeat` steps, interleaved
        for name, (step, ext) in steps.items():
            with conv_extension(ext):
                best, _, _ = bench.measure(step, 1)
            row[f"{name}_s"] = min(row[f"{name}_s"], best)
    for name in steps:
        print(f"  {resolution:4d}^3 {name:14s} step {row[name + '_s']:8.3f} s (first {row[name + '_first_s']:.3f} s)  "
              f"peak {row[name + '_mb']:8.1f} MB", flush=True)
    row["speedup"] = row["dense_s"] / row["octnet_s"]
    row["memory_ratio"] = row["octnet_mb"] / row["dense_mb"]
    if baseline is not None:
        row["baseline"] = baseline[1]
        row["speedup_over_baseline"] = row[f"octnet_{baseline[1]}_s"] / row["octnet_s"]
        row["speedup_baseline"] = row["dense_s"] / row[f"octnet_{baseline[1]}_s"]
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="16³ and 32³ with batch 2 (seconds)")
    ap.add_argument("--res", type=int, nargs="+", default=None)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=int(os.environ.get("OMP_NUM_THREADS", "2")))
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--baseline", default=None,
                    help="git revision whose octree conv (csrc) to time side by side with today's")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    baseline = None
    if a.baseline:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from octree_conv import baseline_extension

        baseline = baseline_extension(a.baseline)
    res = a.res or ((16, 32) if a.quick else (64, 128))
    batch = 2 if a.quick else a.batch
    t0 = time.time()
    step_fn(models.ShapeResNet(16), np.stack([bench.occupancy(bench.MESHES[0], 16)]), torch.zeros(1, dtype=torch.long),
            True)()                                              # warm-up of the libraries
    rows = [measure(r, batch, a.repeat, baseline=baseline) for r in res]
    print(f"\nFull training step (forward, backward, Adam), batch {batch}, {a.threads} thread(s)")
    print(f"{'R':>5s} {'OctNet s':>9s} {'dense s':>9s} {'dense/oct':>9s} {'OctNet MB':>10s} {'dense MB':>9s} {'oct/dense mem':>13s}")
    for r in rows:
        print(f"{r['resolution']:5d} {r['octnet_s']:9.3f} {r['dense_s']:9.3f} {r['speedup']:9.2f} "
              f"{r['octnet_mb']:10.1f} {r['dense_mb']:9.1f} {r['memory_ratio']:13.3f}")
    for r in rows:
        if "baseline" in r:
            old_s = r["octnet_" + r["baseline"] + "_s"]
            print(f"{r['resolution']:5d} OctNet with the conv of {r['baseline']}: {old_s:.3f} s "
                  f"(dense/oct {r['speedup_baseline']:.2f}); today's conv: step {r['speedup_over_baseline']:.2f}x faster")
    targets = {64: 8.0, 128: 15.0}
    for r in rows:
        if r["resolution"] in targets:
            print(f"target {r['resolution']}^3: >= {targets[r['resolution']]:.0f}x faster -> {r['speedup']:.1f}x "
                  f"({'met' if r['speedup'] >= targets[r['resolution']] else 'NOT met'}); <= 1/4 memory -> "
                  f"{r['memory_ratio']:.3f} ({'met' if r['memory_ratio'] <= 0.25 else 'NOT met'})")
    print(f"total {time.time() - t0:.0f} s; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    out = a.out or RESULTS / ("octree_training_step_quick.json" if a.quick else "octree_training_step.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(dict(rows=rows, batch=batch, threads=a.threads, load_average=os.getloadavg()[0],
                                   machine=dict(platform=platform.platform(), cpus=os.cpu_count(),
                                                torch=torch.__version__)), indent=1) + "\n")
    os.replace(tmp, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
