#!/bin/bash
# Reproduces data/weights/pdnet-guided-x4.pt (PD-Net* of Table 3.10, thesis §3.4.6.2: the shipped guided-x4 +
# NLHuber_7-L2, K = 10, guide weights; the network trained through the layer), its card data/weights/pdnet-guided-x4.md and
# data/results/guided-pdnet-x4.json (rows Net+PD* = epoch 0, PD-Net* (Both) and PD-Net*). Needs data/weights/guided-x4.pt
# (guided-x4.sh) and data/results/guided-x4.json, guided-pd-x4.json, pdnet-table-3-5.json (for the card).
# One thread, ~1.3 h on a loaded 2-core machine (renders 21 min, Both 21 min, Net only 26 min, tables ~8 min).
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
C=thesislib/depth/configs
# 1. Training data: the Mitsuba renders v1 with their intensity images (the guides)
bash $C/guided-renders.sh
# 2. The first run, strategy Both (not shipped: it fails on the photographs, see the card), and its rows
#    Net+PD* (epoch 0) and PD-Net* (Both) on the noisy Middlebury benchmark with the colour views as guides;
# 3. the shipped run, Net only (lr_var 0; resumable; epoch 0 = Net+PD*), its row PD-Net*; 4. export; 5. card.
python -m thesislib.depth.guided train --config $C/pdnet-guided-x4-both.yaml
python -m thesislib.depth.guided tables --rows "PD-Net* (Both)=$C/pdnet-guided-x4-both.yaml" --out data/results/guided-pdnet-x4.json
python -m thesislib.depth.guided train --config $C/pdnet-guided-x4.yaml
python -m thesislib.depth.guided tables --rows "PD-Net*=$C/pdnet-guided-x4.yaml" --out data/results/guided-pdnet-x4.json
python -m thesislib.depth.guided export --run $HOME/.cache/thesislib/train/pdnet-guided-x4 --name pdnet-guided-x4
python -m thesislib.depth.guided card --weights data/weights/pdnet-guided-x4.pt \
  --results data/results/guided-x4.json data/results/guided-pdnet-x4.json \
  --pdnet-results data/results/pdnet-table-3-5.json \
  --out data/weights/pdnet-guided-x4.md --notes $C/pdnet-guided-x4-card.txt \
  --command "bash thesislib/depth/configs/pdnet-guided-x4.sh (python -m thesislib.depth.guided train --config thesislib/depth/configs/pdnet-guided-x4-both.yaml / pdnet-guided-x4.yaml; ... tables --rows 'PD-Net* (Both)=...-both.yaml', then PD-Net*=...; ... export --name pdnet-guided-x4; ... card)"
