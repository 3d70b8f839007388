#!/bin/bash
# Reproduces the x8 and x16 PD-Nets of Table 3.7 (data/weights/pdnet-x8.pt, pdnet-x16.pt, their cards and
# data/results/pdnet-table-3-3-x{8,16}.json, pdnet-x{8,16}-table.json): per factor a K = 10 search of the NLHuber_7
# setting on the Net's validation renders (Net+PD), then strategy Both from it. Needs data/weights/net-x8.pt and
# net-x16.pt (net-x8-x16.sh) and the 750 renders. One thread: per factor search ~3 min, training ~8 min, table ~3 min.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
export MALLOC_MMAP_THRESHOLD_=131072 MALLOC_TRIM_THRESHOLD_=131072
C=thesislib/depth/configs
for f in 8 16; do
  python -m thesislib.depth.pdnet table-3-3 --config $C/pdnet-table-3-3-x$f.yaml --out data/results/pdnet-table-3-3-x$f.json
  python -m thesislib.depth.pdnet train --config $C/pdnet-x$f.yaml
  python -m thesislib.depth.pdnet table-3-5 --configs $C/pdnet-x$f.yaml --out data/results/pdnet-x$f-table.json
  python -m thesislib.depth.pdnet export --runs $HOME/.cache/thesislib/train/pdnet-x$f --name pdnet-x$f
  python -c "from pathlib import Path; from thesislib.depth.pdnet import write_pdnet_card; write_pdnet_card('data/weights/pdnet-x$f.pt', 'data/results/pdnet-x$f-table.json', 'data/weights/pdnet-x$f.md', command='bash thesislib/depth/configs/pdnet-x8-x16.sh (see the script)', notes=Path('$C/pdnet-x$f-card.txt').read_text())"
done
