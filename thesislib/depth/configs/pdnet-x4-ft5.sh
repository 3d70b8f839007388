#!/bin/bash
# Reproduces data/weights/pdnet-x4-ft5.pt, its card data/weights/pdnet-x4-ft5.md and data/results/pdnet-x4-ft5-table.json
# (PD-Net x4: pdnet-x4-ft4 trained 24 more epochs). Needs data/weights/pdnet-x4-ft4.pt (pdnet-x4-ft4.sh) and the 750
# renders. One thread: training ~50 min (24 epochs of 93 steps), table ~4 min.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
# glibc returns large freed blocks to the system (without this the run's RSS grew past 13 GB)
export MALLOC_MMAP_THRESHOLD_=131072 MALLOC_TRIM_THRESHOLD_=131072
C=thesislib/depth/configs
python -m thesislib.depth.pdnet train --config $C/pdnet-x4-ft5.yaml
python -m thesislib.depth.pdnet table-3-5 --configs $C/pdnet-x4-ft5.yaml --out data/results/pdnet-x4-ft5-table.json
python -m thesislib.depth.pdnet export --runs $HOME/.cache/thesislib/train/pdnet-x4-ft5 --name pdnet-x4-ft5
python -c "from pathlib import Path; from thesislib.depth.pdnet import write_pdnet_card; write_pdnet_card('data/weights/pdnet-x4-ft5.pt', 'data/results/pdnet-x4-ft5-table.json', 'data/weights/pdnet-x4-ft5.md', command='bash thesislib/depth/configs/pdnet-x4-ft5.sh (see the script)', notes=Path('$C/pdnet-x4-ft5-card.txt').read_text())"
