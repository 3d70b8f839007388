#!/bin/sh
# Orientation estimation (§4.4.2.1) at 16^3, 32^3, 64^3 under one protocol (issue 12): the 32^3 and
# 64^3 chair octrees built by the library's builder (16^3 and the 32^3 test set come from the shipped
# pack), then one OctNet per resolution, 12 epochs of batch 8, Adam 1e-3 with one step decay to 1e-4
# from epoch 9 (0-based 8), weight decay 1e-4, seed 0, one thread. Results JSON go to $OUT
# (default data/results/octnet); weights to the checkpoint folder (see thesislib.octree.train).
# Usage (repository root): sh tools/octnet_orientation_runs.sh [RES ...]   (default: 16 32 64)
set -e
PY=${PY:-.venv/bin/python}
OUT=${OUT:-data/results/octnet}
RES=${*:-16 32 64}
$PY -m thesislib.octree.modelnet build --res 32 64 --split train test --orientation --classes chair
for r in $RES; do
  $PY -m thesislib.octree.train --task orientation --res "$r" --arch octnet --epochs 12 --lr-drop 8 \
      --seed 0 --batch 8 --threads 1 --out "$OUT"
done
