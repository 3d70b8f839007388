"""OctNetFusion at 128³ against dense 3D U-nets of the same channel widths: peak memory and voxels (§4.4.4).

Measured side by side in one process, per shape (a registered ModelNet mesh, 4 noisy views at
640 x 480, σ = 0.02, Eq. 4.21; input the VolFus TSDF of Eq. 4.20 / τ at 128³ and its 2³ average
pools at 64³ and 32³):

* **OctNetFusion** on the pyramid 32³ (dense) → 64³ → 128³ (OctNet), structures predicted at test
  time (Fig. 4.11): the shipped ``octnetfusion-32`` weights (trained on 16³ → 32³) on levels 0-1,
  level 2 initialised from level 1 as in stage-wise training (§4.4.4.4: "the other stages are
  initialized by the weights of the previous stage"). Not trained at 128³: the structure it
  predicts is the one a trained 32³ → 64³ network hands on, which is what the memory depends on.
* **dense U-net 128³**: one encoder–decoder of Fig. 4.28 (stem, w = 8, depth 2, head) with dense
  ``nn.Conv3d`` layers on the full 128³ grid, the weights of OctNetFusion's finest level on the
  encoding channel (the smallest dense network that outputs a 128³ TSDF with these widths).
* **dense pyramid**: the whole OctNetFusion with dense layers at every level (the same weights;
  features nearest-upsampled between levels), its dense twin.

For each: the peak resident-memory growth (:class:`thesislib.octree.bench.PeakRSS`) of one
inference (no gradients) and of one training step (forward, ℓ1 loss against the VolFus TSDF as a
stand-in target, backward), the peak of the bytes held by live torch tensors during the same call
(``*_tensor_mb``: the running sum of the CPU allocations and frees the torch profiler records, the
counterpart of a GPU's ``max_memory_allocated``, independent of the C allocator; recorded in the same
call, the profiler's own records add well under 1 MB and milliseconds), and the wall time.

**C allocator.** By default (``--malloc pinned``) glibc's mmap threshold is pinned to its initial
128 KiB before anything is measured (``mallopt(M_MMAP_THRESHOLD)``, which also switches off its
dynamic adjustment): every tensor buffer of 128 KiB or more is then its own mapping, returned to the
system when freed, and the RSS growth follows the live allocations. With glibc's default
(``--malloc glibc``) the threshold rises to the largest buffer freed so far (up to 32 MiB), after
which the 1-40 MB leaf-feature buffers of an octree step are carved from the heap, whose freed middle
is not returned while the step runs: the octree's RSS growth then carries up to ~200 MB of freed heap
(bed_0001 training step: 489 MB RSS growth, 301 MB live tensors at the peak) and depends on what ran
before it in the process (chair_0890: 276 MB when run first, 400 MB after the dense runs), while the
dense networks' 67-270 MB buffers are mappings under either policy. The leaves of the predicted 128³ octree against
128³ dense voxels are the "learned structure" ratio. Targets (issue 13): OctNetFusion at most 1/4
of the dense U-net's peak memory, the learned octree at most 1/8 of the dense voxels.

    .venv/bin/python benchmarks/octnetfusion_memory.py             # 128³, two shapes
    .venv/bin/python benchmarks/octnetfusion_memory.py --quick     # 64³ (16 -> 32 -> 64), one shape

Writes ``benchmarks/results/octnetfusion_memory[_quick].json`` (atomically); the 128³ run is copied
to ``data/results/fusion/octnetfusion_memory.json`` (sha256 in data/MANIFEST.md).

Thesis: §4.4.4 (OctNetFusion), §4.3.2 (Fig. 4.11), Fig. 4.27-4.28
"""
from __future__ import annotations

import argparse
import ctypes
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from thesislib import data as _data
from thesislib.fusion import encodings as E
from thesislib.fusion import evaluate as EV
from thesislib.fusion import grid as G
from thesislib.fusion import octnetfusion as onf
from thesislib.fusion import views as V
from thesislib.fusion.train import _pyramid, normalize_encoding
from thesislib.octree import bench, voxelize

RESULTS = Path(__file__).resolve().parent / "results"
MB = 1e6
M_MMAP_THRESHOLD = -3       # glibc's mallopt parameter number


def pin_malloc(threshold: int = 128 * 1024) -> bool:
    """Pin glibc's mmap threshold (no dynamic adjustment); False where the C library is not glibc."""
    try:
        return bool(ctypes.CDLL("libc.so.6").mallopt(M_MMAP_THRESHOLD, int(threshold)))
    except (OSError, AttributeError):
        return False


def tensor_peak(fn):
    """``fn()`` under the torch profiler: (result, peak bytes of live CPU tensors allocated during the call).

    The running sum of the allocations and frees the profiler records (``[memory]`` events), its
    maximum; tensors alive before the call count as zero.
    """
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU], profile_memory=True) as p:
        out = fn()
    ev = sorted((e.start_ns(), e.nbytes()) for e in p.profiler.kineto_results.events() if e.name() == "[memory]")
    return out, int(max(np.cumsum([b for _, b in ev]).max(initial=0), 0))


def octnetfusion_3(resolutions) -> onf.OctNetFusion:
    """The shipped two-level weights on a three-level pyramid, level 2 initialised from level 1."""
    base = onf.pretrained("octnetfusion-32")
    cfg = base.config()
    cfg["resolutions"] = list(resolutions)
    net = onf.OctNetFusion(**cfg)
    state = net.state_dict()
    state.update({k: v for k, v in base.state_dict().items()})
    net.load_state_dict(state)
    net.init_level_from_previous(2)
    return net.eval()


def dense_level(level: onf.FusionLevel, in_channels: int) -> onf.FusionLevel:
    """A dense FusionLevel with the weights of ``level`` (its first ``in_channels`` stem inputs)."""
    d = onf.FusionLevel(in_channels, level.body.width, octree=False, depth=level.body.depth)
    state = level.state_dict()
    state["stem.conv.weight"] = state["stem.conv.weight"][:, :in_channels].clone()
    d.load_state_dict(state)
    return d.eval()


def dense_pyramid_forward(levels, xs):
    """OctNetFusion's data flow with dense layers everywhere (nearest upsampling between levels)."""
    f, r = levels[0](xs[0])
    for lev, x in zip(levels[1:], xs[1:]):
        f, r = lev(torch.cat([x, F.interpolate(f, scale_factor=2, mode="nearest")], 1))
    return r


def shape_inputs(name: str, r: int, n_views: int = 4, sigma: float = 0.02, seed: int = 0):
    """Normalised mesh, 4 noisy renders, the TSDF / τ encoding at r and the VolFus target / τ."""
    mesh = G.normalize_mesh(voxelize.load_mesh(_data.load_mesh_path(name)))
    _, cams = EV.input_cameras(n_views, seed)
    depths = EV.noisy_inputs(V.render_depths(mesh, cams), sigma, seed)
    tau = G.truncation(r)
    x = normalize_encoding(E.encode(depths, cams, r, "tsdf"), "tsdf", tau)
    return x, x.clone()          # the VolFus TSDF is the tsdf encoding: a stand-in target of the right scale


def _first(peaks: list, fn):
    """``fn()``; the first call under :func:`tensor_peak` (its peak appended to ``peaks``), later calls bare."""
    if peaks:
        return fn()
    out, p = tensor_peak(fn)
    peaks.append(p)
    return out


def measure_shape(name: str, levels, repeat: int) -> dict:
    r = levels[-1]
    x, target = shape_inputs(name, r)
    xs = [v[None].contiguous() for v in _pyramid({r: x}, levels)]
    t = target[None].contiguous()
    net = octnetfusion_3(levels)
    unet = dense_level(net.levels[-1], 1)
    pyr = [dense_level(net.levels[0], net.levels[0].in_channels)] + \
        [dense_level(lv, lv.in_channels) for lv in net.levels[1:]]

    def oct_infer():
        with torch.no_grad():
            return net.predict(xs)

    def oct_train():
        out = net(xs, None, teacher_forcing=False)
        loss = (out.final.dense - t).abs().mean()
        loss.backward()
        return out

    def unet_infer():
        with torch.no_grad():
            return unet(xs[-1])[1]

    def unet_train():
        loss = (unet(xs[-1])[1] - t).abs().mean()
        loss.backward()
        return loss

    def pyr_infer():
        with torch.no_grad():
            return dense_pyramid_forward(pyr, xs)

    def pyr_train():
        loss = (dense_pyramid_forward(pyr, xs) - t).abs().mean()
        loss.backward()
        return loss

    row = dict(shape=name, resolution=r, levels=list(levels))
    for key, fn in (("octnetfusion_infer", oct_infer), ("unet_infer", unet_infer), ("pyramid_infer", pyr_infer),
                    ("octnetfusion_train", oct_train), ("unet_train", unet_train), ("pyramid_train", pyr_train)):
        for m in (net, unet, *pyr):
            m.zero_grad(set_to_none=True)
        tp = []
        best, peak, out = bench.measure(lambda: _first(tp, fn), repeat)
        tpeak = tp[0]
        row[f"{key}_mb"] = peak / MB
        row[f"{key}_s"] = best
        row[f"{key}_tensor_mb"] = tpeak / MB
        if key == "octnetfusion_infer":
            for l, lv in enumerate(out.levels[1:], start=1):
                st = onf.structure_stats(lv.octree)
                row[f"leaf_ratio_{lv.resolution}"] = st["ratio"]
                row[f"cells_{lv.resolution}"] = st["cells"]
            pred = net.reconstruction(out.final.dense)
            row["mae_vs_input_mm"] = float((pred - t).abs().mean()) * G.truncation(r) * 1000
        print(f"  {name} {key}: {peak / MB:8.1f} MB RSS, {tpeak / MB:8.1f} MB tensors  {best:6.2f} s", flush=True)
    return row


def table(rows) -> str:
    r = rows[0]["resolution"]
    head = ["shape", f"leaves/{r}^3", "ONF inf MB", "U-net inf MB", "ratio", "pyr inf MB", "ONF train MB",
            "U-net train MB", "ratio", "pyr train MB", "tensors: inf ratio", "train ratio", "ONF train s",
            "U-net train s"]
    lines = [head]
    for w in rows:
        lines.append([w["shape"], f"{w[f'leaf_ratio_{r}']:.4f}", f"{w['octnetfusion_infer_mb']:.0f}",
                      f"{w['unet_infer_mb']:.0f}", f"{w['octnetfusion_infer_mb'] / w['unet_infer_mb']:.3f}",
                      f"{w['pyramid_infer_mb']:.0f}", f"{w['octnetfusion_train_mb']:.0f}", f"{w['unet_train_mb']:.0f}",
                      f"{w['octnetfusion_train_mb'] / w['unet_train_mb']:.3f}", f"{w['pyramid_train_mb']:.0f}",
                      f"{w['octnetfusion_infer_tensor_mb'] / w['unet_infer_tensor_mb']:.3f}",
                      f"{w['octnetfusion_train_tensor_mb'] / w['unet_train_tensor_mb']:.3f}",
                      f"{w['octnetfusion_train_s']:.2f}", f"{w['unet_train_s']:.2f}"])
    widths = [max(len(l[i]) for l in lines) for i in range(len(head))]
    return "\n".join("  ".join(c.rjust(wd) for c, wd in zip(l, widths)) for l in lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="64^3 (16 -> 32 -> 64), one shape")
    ap.add_argument("--shapes", nargs="+", default=None, help="registered mesh names")
    ap.add_argument("--repeat", type=int, default=1, help="timed repetitions (memory: first run)")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--malloc", choices=("pinned", "glibc"), default="pinned",
                    help="pin glibc's mmap threshold to 128 KiB (default) or keep its dynamic default (docstring)")
    a = ap.parse_args(argv)
    pinned = a.malloc == "pinned" and pin_malloc()
    levels = (16, 32, 64) if a.quick else (32, 64, 128)
    shapes = a.shapes or (["chair_0890"] if a.quick else ["chair_0890", "bed_0001"])
    t0 = time.time()
    bench.measure(lambda: tensor_peak(lambda: onf.OctNetFusion((16, 32, 64), width=2)(
        [torch.zeros(1, 1, r, r, r) for r in (16, 32, 64)])), 1)        # warm-up: library and profiler initialisation
    rows = []
    for s in shapes:
        print(f"{s}: levels {levels}", flush=True)
        rows.append(measure_shape(s, levels, a.repeat))
    print(f"\nOctNetFusion {levels} vs dense 3D U-net {levels[-1]}^3 (w = 8, depth 2) and the dense pyramid; "
          "peak RSS growth per shape, batch 1")
    print(table(rows))
    r = levels[-1]
    summary = dict(leaf_ratio=float(np.mean([w[f"leaf_ratio_{r}"] for w in rows])),
                   infer_memory_ratio=float(np.mean([w["octnetfusion_infer_mb"] / w["unet_infer_mb"] for w in rows])),
                   train_memory_ratio=float(np.mean([w["octnetfusion_train_mb"] / w["unet_train_mb"] for w in rows])),
                   train_memory_ratio_vs_pyramid=float(np.mean([w["octnetfusion_train_mb"] / w["pyramid_train_mb"]
                                                                for w in rows])),
                   infer_tensor_ratio=float(np.mean([w["octnetfusion_infer_tensor_mb"] / w["unet_infer_tensor_mb"]
                                                     for w in rows])),
                   train_tensor_ratio=float(np.mean([w["octnetfusion_train_tensor_mb"] / w["unet_train_tensor_mb"]
                                                     for w in rows])),
                   max_train_memory_ratio=float(max(w["octnetfusion_train_mb"] / w["unet_train_mb"] for w in rows)),
                   max_infer_memory_ratio=float(max(w["octnetfusion_infer_mb"] / w["unet_infer_mb"] for w in rows)))
    print(f"\nmean: learned octree {summary['leaf_ratio']:.4f} of the dense voxels (target <= 0.125); "
          f"OctNetFusion / dense U-net peak memory: inference {summary['infer_memory_ratio']:.3f}, training step "
          f"{summary['train_memory_ratio']:.3f} (target <= 0.25 per shape; worst shape: inference "
          f"{summary['max_infer_memory_ratio']:.3f}, training {summary['max_train_memory_ratio']:.3f}); vs dense "
          f"pyramid (training) {summary['train_memory_ratio_vs_pyramid']:.3f}; live tensors: inference "
          f"{summary['infer_tensor_ratio']:.3f}, training {summary['train_tensor_ratio']:.3f}; C allocator: "
          f"{'mmap threshold pinned to 128 KiB' if pinned else 'glibc default (dynamic mmap threshold)'}")
    print(f"total {time.time() - t0:.0f} s, torch threads {torch.get_num_threads()}")
    res = dict(rows=rows, summary=summary, levels=list(levels),
               machine=dict(platform=platform.platform(), threads=torch.get_num_threads(), torch=torch.__version__,
                            malloc="mmap threshold pinned to 128 KiB" if pinned else "glibc default"))
    out = a.out or RESULTS / f"octnetfusion_memory{'_quick' if a.quick else ''}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=1))
    os.replace(tmp, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
