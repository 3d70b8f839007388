#!/bin/bash
# Reproduces data/weights/pdnet-x4-ft3.pt, its card data/weights/pdnet-x4-ft3.md and data/results/pdnet-x4-ft3-table.json
# (PD-Net, strategy Both, from net-x4-ft3). Needs data/weights/net-x4-ft3.pt (net-x4-ft3.sh) and its 750 renders.
# Two threads: training ~12 min (6 epochs of 94 steps), table ~4 min.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=2 MKL_NUM_THREADS=2
C=thesislib/depth/configs
python -m thesislib.depth.pdnet train --config $C/pdnet-x4-ft3.yaml
python -m thesislib.depth.pdnet table-3-5 --configs $C/pdnet-x4-ft3.yaml --out data/results/pdnet-x4-ft3-table.json
python -m thesislib.depth.pdnet export --runs $HOME/.cache/thesislib/train/pdnet-x4-ft3 --name pdnet-x4-ft3
python -c "from pathlib import Path; from thesislib.depth.pdnet import write_pdnet_card; write_pdnet_card('data/weights/pdnet-x4-ft3.pt', 'data/results/pdnet-x4-ft3-table.json', 'data/weights/pdnet-x4-ft3.md', command='bash thesislib/depth/configs/pdnet-x4-ft3.sh (see the script)', notes=Path('$C/pdnet-x4-ft3-card.txt').read_text())"
