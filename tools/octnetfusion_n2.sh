#!/bin/sh
# Reproduces data/fusion/octnetfusion-32-n2.pt (card data/fusion/octnetfusion-32-n2.md), its test record
# data/results/fusion/octnetfusion-32-n2-eval.json and data/results/fusion/octnetfusion-32-n2-views-noise.json:
# octnetfusion-32's recipe (16^3 -> 32^3, TSDF input, 20 + 25 epochs, the same 40 chair/desk training shapes)
# trained on N = 2 noisy views (sigma 0.02) instead of 4, i.e. one more setting of Table 4.4 trained as the
# thesis does (a network per setting), then evaluated on the shapes and inputs of baselines.json at 32^3.
# The N = 2 inputs are re-encoded from the fusion dataset's stored renders into a copy under $DST
# (python -m thesislib.fusion.robustness derive); needs the dataset of tools/octnetfusion_64.sh. Resumable.
# Usage (repository root): sh tools/octnetfusion_n2.sh
set -e
PY=${PY:-.venv/bin/python}
DST=${DST:-$HOME/.cache/thesislib/fusion-n2}
CKPT=${CKPT:-$HOME/.cache/thesislib/fusion-runs/onf-tsdf-16-32-n2}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
$PY -m thesislib.fusion.robustness derive --views 2 --sigma 0.02 --dst "$DST" --n-train 20 --n-test 10
THESISLIB_CACHE="$DST" $PY -m thesislib.fusion.train --levels 16 32 --encoding tsdf --width 8 --epochs 20 25 \
    --batch 4 --lr 1e-3 --seed 0 --ckpt-dir "$CKPT" --no-progress \
    --out data/fusion/octnetfusion-32-n2.pt --eval-json data/results/fusion/octnetfusion-32-n2-eval.json
$PY -m thesislib.fusion.robustness views-noise --weights data/fusion/octnetfusion-32-n2.pt --res 32 \
    --trained-views 2 --trained-sigma 0.02 --out data/results/fusion/octnetfusion-32-n2-views-noise.json
