#!/bin/bash
# Reproduces data/weights/pdnet-x4-ft4.pt, its card data/weights/pdnet-x4-ft4.md and data/results/pdnet-x4-ft4-table.json
# (PD-Net x4: pdnet-x4-ft3 trained 24 more epochs). Needs data/weights/pdnet-x4-ft3.pt (pdnet-x4-ft3.sh) and the 750
# renders. One thread: training ~50 min (24 epochs of 93 steps), table ~4 min.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
# glibc returns large freed blocks to the system (without this the run's RSS grew past 13 GB)
export MALLOC_MMAP_THRESHOLD_=131072 MALLOC_TRIM_THRESHOLD_=131072
C=thesislib/depth/configs
python -m thesislib.depth.pdnet train --config $C/pdnet-x4-ft4.yaml
python -m thesislib.depth.pdnet table-3-5 --configs $C/pdnet-x4-ft4.yaml --out data/results/pdnet-x4-ft4-table.json
python -m thesislib.depth.pdnet export --runs $HOME/.cache/thesislib/train/pdnet-x4-ft4 --name pdnet-x4-ft4
python -c "from pathlib import Path; from thesislib.depth.pdnet import write_pdnet_card; write_pdnet_card('data/weights/pdnet-x4-ft4.pt', 'data/results/pdnet-x4-ft4-table.json', 'data/weights/pdnet-x4-ft4.md', command='bash thesislib/depth/configs/pdnet-x4-ft4.sh (see the script)', notes=Path('$C/pdnet-x4-ft4-card.txt').read_text())"
