#!/bin/sh
# Reproduces data/fusion/octnetfusion-64.pt, data/results/fusion/octnetfusion-64-eval.json and
# data/results/fusion/baselines-64.json (card data/fusion/octnetfusion-64.md; issue 13, §4.4.4.4):
# the fusion dataset (30 + 30 chair/desk training shapes, the 10 + 10 test shapes; ~12 s per shape),
# OctNetFusion trained on 32^3 -> 64^3 (20 + 20 epochs, ~41 min on one loaded core; resumable from
# $CKPT), then VolFus and TV-L1 (lambda 2, the 64^3 grid-search choice) on the same test shapes.
# Usage (repository root): sh tools/octnetfusion_64.sh
set -e
PY=${PY:-.venv/bin/python}
CKPT=${CKPT:-$HOME/.cache/thesislib/fusion-runs/onf-tsdf-32-64}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
$PY -m thesislib.fusion.dataset --classes chair desk --n-train 30 --n-test 10 --res 32 64 --threads 1
$PY -m thesislib.fusion.train --levels 32 64 --encoding tsdf --width 8 --epochs 20 20 --batch 4 --lr 1e-3 \
    --seed 0 --ckpt-dir "$CKPT" --no-progress \
    --out data/fusion/octnetfusion-64.pt --eval-json data/results/fusion/octnetfusion-64-eval.json
$PY -m thesislib.fusion.train --levels 32 64 --tvl1-lambda 2.0 --baselines-json data/results/fusion/baselines-64.json
