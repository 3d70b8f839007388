#!/bin/sh
# Reproduces data/fusion/octnetfusion-64-v2.pt and data/results/fusion/octnetfusion-64-v2-eval.json
# (card data/fusion/octnetfusion-64-v2.md; issue 13, §4.4.4.4): octnetfusion-64 fine-tuned in its
# stage 2 (levels 32^3 -> 64^3 together) on the first 40 chair + 40 desk training shapes, with the
# next 10 + 10 held out for model selection (validation MAE after every epoch, best epoch kept),
# 20 steps of linear warm-up, then a cosine learning-rate schedule 3e-4 -> 1e-5, tested on the same
# 20 test shapes (never used for training or selection). Needs data/fusion/octnetfusion-64.pt
# (tools/octnetfusion_64.sh made it). Then the error breakdown of both networks (fusion.diagnose).
# The dataset builder skips the shapes already in the cache (~12-30 s per new shape on one core);
# the training resumes from $CKPT after an interruption.
# Usage (repository root): sh tools/octnetfusion_64_v2.sh
set -e
PY=${PY:-.venv/bin/python}
CKPT=${CKPT:-$HOME/.cache/thesislib/fusion-runs/onf-tsdf-32-64-v2}
EPOCHS=${EPOCHS:-20}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
$PY -m thesislib.fusion.dataset --classes chair desk --n-train 50 --n-test 10 --res 32 64 --threads 1
$PY -m thesislib.fusion.train --levels 32 64 --encoding tsdf --width 8 --epochs 0 "$EPOCHS" --batch 4 \
    --lr 3e-4 --lr-schedule cosine --lr-min 1e-5 --lr-warmup 20 --init-from data/fusion/octnetfusion-64.pt \
    --classes chair desk --per-class 50 --n-val 10 --seed 0 --ckpt-dir "$CKPT" --no-progress \
    --out data/fusion/octnetfusion-64-v2.pt --eval-json data/results/fusion/octnetfusion-64-v2-eval.json
$PY -m thesislib.fusion.diagnose --weights data/fusion/octnetfusion-64.pt data/fusion/octnetfusion-64-v2.pt \
    --per-class 50 --n-val 10 --out data/results/fusion/octnetfusion-64-v2-diagnosis.json
