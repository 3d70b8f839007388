#!/bin/bash
# Reproduces data/results/pdnet-table-3-3.json, the three Table 3.5 runs, data/results/pdnet-table-3-5.json
# and data/weights/pdnet-x4.pt (see data/weights/pdnet-x4.md). Needs data/weights/net-x4.pt and the
# renders of thesislib/depth/configs/net-x4.sh (step 1 there). One thread: Table 3.3 ~1 h, the three runs ~20 min, Table 3.5 ~5 min.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
C=thesislib/depth/configs
python -m thesislib.depth.pdnet table-3-3 --config $C/pdnet-table-3-3.yaml --out data/results/pdnet-table-3-3.json
for s in both net var; do
  python -m thesislib.depth.pdnet train --config $C/pdnet-x4-$s.yaml
done
python -m thesislib.depth.pdnet table-3-5 --configs $C/pdnet-x4-both.yaml $C/pdnet-x4-net.yaml $C/pdnet-x4-var.yaml --out data/results/pdnet-table-3-5.json
python -m thesislib.depth.pdnet export --runs $HOME/.cache/thesislib/train/pdnet-x4-{both,net,var} --name pdnet-x4
python -c "from pathlib import Path; from thesislib.depth.pdnet import write_pdnet_card; write_pdnet_card('data/weights/pdnet-x4.pt', 'data/results/pdnet-table-3-5.json', 'data/weights/pdnet-x4.md', command='bash thesislib/depth/configs/pdnet-x4.sh (see the script)', notes=Path('$C/pdnet-x4-card.txt').read_text())"
