#!/bin/bash
# Reproduces data/weights/net-x2-nf.pt and net-x4-nf.pt (cards data/weights/net-x{2,4}-nf.md):
# net-x2 / net-x4 fine-tuned on noise-free nearest-neighbour inputs for Table 3.6
# (configs net-x2-nf.yaml, net-x4-nf.yaml; they start from data/weights/net-x{2,4}.pt).
# Training data: the renders of net-x4.sh, step 1.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
for F in 2 4; do
  python -m thesislib.depth.train --config thesislib/depth/configs/net-x$F-nf.yaml --no-progress
  python -m thesislib.depth.experiments export --run $HOME/.cache/thesislib/train/net-x$F-nf --name net-x$F-nf
  python -m thesislib.depth.experiments evaluate --weights data/weights/net-x$F-nf.pt --out data/results/net-x$F-nf-eval.json
done
