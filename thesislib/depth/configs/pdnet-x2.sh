#!/bin/bash
# Reproduces data/results/pdnet-table-3-3-x2.json, data/weights/pdnet-x2.pt, its card data/weights/pdnet-x2.md and
# data/results/pdnet-x2-table.json (PD-Net x2, strategy Both, from net-x2: Table 3.7's x2 rows). Needs
# data/weights/net-x2.pt (net-x2.sh) and its renders. One thread: search ~2 min, training ~15 min (20 epochs of
# 15 steps), table ~3 min.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
# glibc returns large freed blocks to the system (the unrolled layers allocate and free many big buffers per step)
export MALLOC_MMAP_THRESHOLD_=131072 MALLOC_TRIM_THRESHOLD_=131072
C=thesislib/depth/configs
python -m thesislib.depth.pdnet table-3-3 --config $C/pdnet-table-3-3-x2.yaml --out data/results/pdnet-table-3-3-x2.json
python -m thesislib.depth.pdnet train --config $C/pdnet-x2.yaml
python -m thesislib.depth.pdnet table-3-5 --configs $C/pdnet-x2.yaml --out data/results/pdnet-x2-table.json
python -m thesislib.depth.pdnet export --runs $HOME/.cache/thesislib/train/pdnet-x2 --name pdnet-x2
python -c "from pathlib import Path; from thesislib.depth.pdnet import write_pdnet_card; write_pdnet_card('data/weights/pdnet-x2.pt', 'data/results/pdnet-x2-table.json', 'data/weights/pdnet-x2.md', command='bash thesislib/depth/configs/pdnet-x2.sh (see the script)', notes=Path('$C/pdnet-x2-card.txt').read_text())"
