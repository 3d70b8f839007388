#!/bin/bash
# Reproduces data/weights/pdnet-x4-ft.pt, its card data/weights/pdnet-x4-ft.md and data/results/pdnet-x4-ft-table.json
# (PD-Net, strategy Both, from net-x4-ft). Needs data/weights/net-x4-ft.pt (net-x4-ft.sh) and its 80 renders.
# One thread: training ~10 min (12 epochs of 40 steps), table ~4 min.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
C=thesislib/depth/configs
python -m thesislib.depth.pdnet train --config $C/pdnet-x4-ft.yaml
python -m thesislib.depth.pdnet table-3-5 --configs $C/pdnet-x4-ft.yaml --out data/results/pdnet-x4-ft-table.json
python -m thesislib.depth.pdnet export --runs $HOME/.cache/thesislib/train/pdnet-x4-ft --name pdnet-x4-ft
python -c "from pathlib import Path; from thesislib.depth.pdnet import write_pdnet_card; write_pdnet_card('data/weights/pdnet-x4-ft.pt', 'data/results/pdnet-x4-ft-table.json', 'data/weights/pdnet-x4-ft.md', command='bash thesislib/depth/configs/pdnet-x4-ft.sh (see the script)', notes=Path('$C/pdnet-x4-ft-card.txt').read_text())"
