#!/bin/bash
# Reproduces data/weights/pdnet-x4-ft2-k30.pt, its card data/weights/pdnet-x4-ft2-k30.md and
# data/results/pdnet-x4-ft2-k30-table.json (PD-Net, strategy Both, K = 30, from net-x4-ft2).
# Needs data/weights/net-x4-ft2.pt (net-x4-ft2.sh) and its 80 renders.
# One thread: training ~30 min (8 epochs of 40 steps, K = 30; 4 epochs per process, each resuming from last.pt,
# so the allocator's memory is given back between them), table ~8 min.
export MALLOC_MMAP_THRESHOLD_=131072 MALLOC_TRIM_THRESHOLD_=131072  # glibc: give large freed buffers back
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
C=thesislib/depth/configs
for stop in 4 8; do
  python -m thesislib.depth.pdnet train --config $C/pdnet-x4-ft2-k30.yaml --stop-after-epoch $stop
done
python -m thesislib.depth.pdnet table-3-5 --configs $C/pdnet-x4-ft2-k30.yaml --out data/results/pdnet-x4-ft2-k30-table.json
python -m thesislib.depth.pdnet export --runs $HOME/.cache/thesislib/train/pdnet-x4-ft2-k30 --name pdnet-x4-ft2-k30
python -c "from pathlib import Path; from thesislib.depth.pdnet import write_pdnet_card; write_pdnet_card('data/weights/pdnet-x4-ft2-k30.pt', 'data/results/pdnet-x4-ft2-k30-table.json', 'data/weights/pdnet-x4-ft2-k30.md', command='bash thesislib/depth/configs/pdnet-x4-ft2-k30.sh (see the script)', notes=Path('$C/pdnet-x4-ft2-k30-card.txt').read_text())"
