"""Benchmark: one PD-Net training step against the network's step alone (thesis §3.4.4).

Batch of 8 patches of 128² (the original code's patch size), up-sampling ×4 (inputs 32²),
MSRCNN(5, d, r) of :mod:`thesislib.depth.networks` with K = 30 NLHuber₇-L2 iterations on
top (:class:`thesislib.depth.pdnet.PDNet`).  A step is forward, MSE loss, backward and an
Adam update.  After one warm-up step each, the steps are **interleaved**: every round times one
Net step, then one PD-Net step (and, with ``--reference``, one PD-Net step through autograd's
per-edge graph, the implementation before the fused node), so that a change of the machine's
load hits both sides of a ratio alike.  Printed: per round and the median over the rounds, wall
and process CPU time, and the ratios (target <= 3).  CPU time is the fairer one on a shared,
over-subscribed machine, where wall time mostly measures waiting.

Threads: one by default, as the training runs.  With two threads on a loaded 2-core machine
the OpenMP workers of the many small element-wise kernels spin while they wait for a core, and
the CPU time of the PD-Net step says more about the other jobs than about the code.

Usage::

    .venv/bin/python benchmarks/pdnet_step.py                 # batch 8, 128², K = 30, 3 rounds
    .venv/bin/python benchmarks/pdnet_step.py --reference     # also the per-edge autograd path
    .venv/bin/python benchmarks/pdnet_step.py --quick         # batch 2, 64², K = 10
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch

from thesislib.depth.networks import MSRCNN
from thesislib.depth.pdnet import PDNet


def _stepper(model, forward, x, t):
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-4)

    def step() -> tuple[float, float]:
        t0, c0 = time.perf_counter(), time.process_time()
        opt.zero_grad(set_to_none=True)
        loss = torch.nn.functional.mse_loss(forward(x), t)
        loss.backward()
        opt.step()
        return time.perf_counter() - t0, time.process_time() - c0

    step()  # warm-up
    return step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--reference", action="store_true",
                    help="also time the PD-Net step through autograd's per-edge graph")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    B, S, K = (2, 64, 10) if args.quick else (8, 128, 30)
    factor = 4
    x = torch.rand(B, 1, S // factor, S // factor)
    t = torch.rand(B, 1, S, S)
    net = MSRCNN(5, "d", residual=True, factor=factor)
    model = PDNet(net, n_iter=K)
    with torch.no_grad():  # non-uniform weights, as after training
        model.weight_head.weight.normal_(0, 0.05)

    def per_edge(xx):  # the same model through the per-edge operators and autograd's graph
        fd, w = model.estimate(xx)
        (u, _), = model.variational._run(fd, w.to(fd.dtype), None, (K,)).values()
        return u

    steps = {"Net": _stepper(net, net, x, t), "PD-Net": _stepper(model, model, x, t)}
    if args.reference:
        steps["PD-Net (per-edge autograd)"] = _stepper(model, per_edge, x, t)
    times: dict = {k: [] for k in steps}
    print(f"batch {B} x {S}x{S}, x{factor}, K = {K} NLHuber_7 iterations, "
          f"{torch.get_num_threads()} thread(s), {args.rounds} interleaved rounds")
    for r in range(args.rounds):
        for k, step in steps.items():
            times[k].append(step())
        net_w, net_c = times["Net"][-1]
        print(f"round {r + 1}: " + "; ".join(
            f"{k} {w:.3f} s wall {c:.3f} s CPU" + ("" if k == "Net" else
                                                   f" (x{w / net_w:.2f} wall, x{c / net_c:.2f} CPU)")
            for k, (w, c) in ((k, v[-1]) for k, v in times.items())), flush=True)
    print("median over the rounds:")
    med = {k: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v))
           for k, v in times.items()}
    for k, (w, c) in med.items():
        print(f"  {k:28s}: {w:8.3f} s wall, {c:8.3f} s CPU")
    for k in steps:
        if k != "Net":
            rw = statistics.median(a[0] / b[0] for a, b in zip(times[k], times["Net"]))
            rc = statistics.median(a[1] / b[1] for a, b in zip(times[k], times["Net"]))
            print(f"ratio {k} / Net (median of the per-round ratios): {rw:.2f} wall, {rc:.2f} "
                  f"CPU (target <= 3)")


if __name__ == "__main__":
    main()
