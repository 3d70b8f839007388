#!/bin/sh
# Reproduces data/results/fusion/octnetfusion-views-noise.json (Tables 4.4 / 4.6: the shipped OctNetFusion
# nets beside VolFus and TV-L1 on the shapes and inputs of data/results/fusion/baselines.json, ~1 min per
# shape on one core) and data/results/fusion/octnetfusion-categories.json (Table 4.8: chair/desk test shapes
# vs 5 test shapes each of bed, monitor, sofa, table, built into <cache>/fusion-unseen, ~12 s per shape).
# Needs the fusion dataset of tools/octnetfusion_64.sh. Both steps resume from their result files.
# Usage (repository root): sh tools/octnetfusion_tables.sh
set -e
PY=${PY:-.venv/bin/python}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
$PY -m thesislib.fusion.robustness views-noise
$PY -m thesislib.fusion.robustness categories --classes bed monitor sofa table --n-test 5
