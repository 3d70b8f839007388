"""Memory and runtime of OctNet (compiled fast path) against dense 3D CNNs (Thesis §4.4.1).

Measures, in one run:
1. input memory, dense float32 vs grid-octree, at 32³..256³ for the bunny and ModelNet meshes
   (Fig. 4.14);
2. one 8 → 8 conv3x3x3 forward / backward on the bunny at 64³, 128³, 256³: fast path vs dense
   conv3d (same weights) vs the numpy reference (64³ and 128³ only);
3. the Fig. 4.13 ResNet classifier, OctNet vs dense twin, forward + backward (Figs. 4.15-4.16).

Prints tables with ratios and writes JSON to benchmarks/results/. ``--quick`` runs a small
version (seconds). Timings are wall clock on this machine (all cores torch uses; the network
times are the best of two passes); memory is the peak RSS growth while the measured code runs.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import torch

from thesislib.octree import bench

RESULTS = Path(__file__).resolve().parent / "results"

FULL = dict(memory_res=(32, 64, 128, 256), conv_res=(64, 128, 256), reference_res=(64, 128),
            net=((8, 8), (16, 8), (32, 8), (64, 8), (128, 8), (256, 1)), meshes=bench.MESHES, repeat={64: 7, 128: 5, 256: 2},
            net_repeat=2)
QUICK = dict(memory_res=(32, 64), conv_res=(32, 64), reference_res=(32,),
             net=((16, 2), (32, 2)), meshes=bench.MESHES[:2], repeat={32: 3, 64: 3},
             net_repeat=2)


def table(title: str, header: list[str], rows: list[list]) -> str:
    """Plain-text table."""
    cells = [header] + [[f"{v:.4g}" if isinstance(v, float) else str(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = [title, "  ".join(h.rjust(w) for h, w in zip(header, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells[1:]]
    return "\n".join(lines)


def run(cfg: dict) -> dict:
    t0 = time.time()
    bench.conv_layer(32)              # warm-up: library initialisation is not part of any measurement
    bench.network(16, 1, cfg["meshes"])
    mem = bench.input_memory(cfg["meshes"], cfg["memory_res"])
    print(table("Input memory (Fig. 4.14), MB", ["shape", "R", "occupancy", "leaves", "dense", "octree", "ratio"],
                [[m.name, m.resolution, m.occupancy, m.n_leaves, m.dense_mb, m.octree_mb, m.dense_mb / m.octree_mb]
                 for m in mem]), flush=True)
    conv = [bench.conv_layer(r, repeat=cfg["repeat"][r], reference=r in cfg["reference_res"]) for r in cfg["conv_res"]]
    print(table("\nconv3x3x3 8->8 on the bunny (fast vs dense conv3d vs numpy reference)",
                ["R", "leaves", "fast fwd s", "dense fwd s", "x", "fast bwd s", "dense bwd s", "x",
                 "fast MB", "dense MB", "x", "ref fwd s", "ref/fast", "rel err"],
                [[c.resolution, c.n_leaves, c.fast_fwd_s, c.dense_fwd_s, c.dense_fwd_s / c.fast_fwd_s,
                  c.fast_bwd_s, c.dense_bwd_s, c.dense_bwd_s / c.fast_bwd_s, c.fast_mb, c.dense_mb,
                  c.dense_mb / max(c.fast_mb, 1e-9), c.reference_fwd_s if c.reference_fwd_s else "-",
                  c.reference_fwd_s / c.fast_fwd_s if c.reference_fwd_s else "-", c.max_rel_err] for c in conv]),
          flush=True)
    nets = [bench.network(r, b, cfg["meshes"], repeat=cfg["net_repeat"]) for r, b in cfg["net"]]
    print(table("\nFig. 4.13 ResNet, forward + backward (Figs. 4.15-4.16)",
                ["R", "batch", "OctNet s", "dense s", "dense/oct", "OctNet MB", "dense MB", "dense/oct"],
                [[n.resolution, n.batch, n.octnet_s, n.dense_s, n.dense_s / n.octnet_s, n.octnet_mb, n.dense_mb,
                  n.dense_mb / max(n.octnet_mb, 1e-9)] for n in nets]), flush=True)
    print(f"\ntotal {time.time() - t0:.0f} s, torch threads {torch.get_num_threads()}")
    return dict(memory=bench.as_dicts(mem), conv=bench.as_dicts(conv), network=bench.as_dicts(nets),
                config={k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items() if k != "repeat"},
                machine=dict(platform=platform.platform(), threads=torch.get_num_threads(), torch=torch.__version__))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (seconds)")
    ap.add_argument("--out", type=Path, default=None, help="results JSON path")
    args = ap.parse_args(argv)
    res = run(QUICK if args.quick else FULL)
    out = args.out or RESULTS / f"octree_vs_dense{'_quick' if args.quick else ''}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=1))
    os.replace(tmp, out)  # atomic: a killed run never leaves half a JSON
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
