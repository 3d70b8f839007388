#!/bin/sh
# Classification (§4.4.1) OctNet against its dense twin at EQUAL budgets (issue 12, "on par"): the
# ModelNet10 subset (800 train / 250 test shapes, canonical pose) voxelized by the library's builder,
# then per resolution and seed one OctNet and one dense run under one protocol: 6 epochs of batch 8,
# Adam 1e-3 with one step decay to 1e-4 from epoch 5 (0-based 4), weight decay 1e-4, one thread.
# Results JSON go to $OUT (default data/results/octnet/equal-budget); weights to the checkpoint folder
# $CKPT (default ~/.cache/thesislib/octnet-runs/equal-budget).
# Usage (repository root): sh tools/octnet_classification_runs.sh [RES ...]   (default: 32)
#        SEEDS="0 1 2" sh tools/octnet_classification_runs.sh 32
# EPOCHS, LR_DROP (0-based epochs, space separated) and ARCHS (default "octnet dense") select another
# protocol or only some runs; the thesis's 20 epochs (tools/octnet_classification_runs_20.sh):
#        EPOCHS=20 LR_DROP=15 OUT=data/results/octnet/epochs-20 sh tools/octnet_classification_runs.sh 32
set -e
PY=${PY:-.venv/bin/python}
OUT=${OUT:-data/results/octnet/equal-budget}
CKPT=${CKPT:-$HOME/.cache/thesislib/octnet-runs/equal-budget}
RES=${*:-32}
SEEDS=${SEEDS:-0 1 2}
EPOCHS=${EPOCHS:-6}
LR_DROP=${LR_DROP:-4}
ARCHS=${ARCHS:-octnet dense}
$PY -m thesislib.octree.modelnet build --res $RES --split train test
for s in $SEEDS; do
  for r in $RES; do
    for a in $ARCHS; do
      $PY -m thesislib.octree.train --task classification --res "$r" --arch "$a" --epochs "$EPOCHS" \
          --lr-drop $LR_DROP --seed "$s" --batch 8 --threads 1 --out "$OUT" --ckpt-dir "$CKPT" --no-progress
    done
  done
done
