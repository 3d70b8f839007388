#!/bin/sh
# Reproduces data/results/fusion/octnetfusion-64-v2-views-noise.json (Tables 4.4 / 4.6) and
# data/results/fusion/octnetfusion-64-v2-categories.json (Table 4.8): the rows of tools/octnetfusion_tables.sh
# for the fine-tuned data/fusion/octnetfusion-64-v2.pt (card data/fusion/octnetfusion-64-v2.md; trained at
# 4 views, sigma 0.02, ModelNet10 chair + desk) at 64^3 only, on the same shapes and inputs, with VolFus and
# TV-L1 fused again beside it (on one core: views-noise ~20 s per TV-L1 shape, 6 s per other shape, 10 shapes;
# categories ~3 s per shape, 10 seen + 20 unseen; 4 min in all). Needs the fusion dataset of
# tools/octnetfusion_64.sh and the unseen shapes of tools/octnetfusion_tables.sh (built if missing).
# Both steps resume from their result files.
# Usage (repository root): sh tools/octnetfusion_tables_v2.sh
set -e
PY=${PY:-.venv/bin/python}
W=data/fusion/octnetfusion-64-v2.pt
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
$PY -m thesislib.fusion.robustness views-noise --weights $W --res 64 --trained-views 4 --trained-sigma 0.02 \
    --out data/results/fusion/octnetfusion-64-v2-views-noise.json
$PY -m thesislib.fusion.robustness categories --weights $W --res 64 --trained-views 4 --trained-sigma 0.02 \
    --classes bed monitor sofa table --n-test 5 --out data/results/fusion/octnetfusion-64-v2-categories.json
