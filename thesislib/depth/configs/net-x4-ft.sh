#!/bin/bash
# Reproduces data/weights/net-x4-ft.pt (MSRCNN(5,d,r) x4: the shipped net-x4 fine-tuned on all 80 renders),
# see data/weights/net-x4-ft.md. Needs data/weights/net-x4.pt (net-x4.sh) and the 80 renders of
# guided-renders.sh (val/00005-00024, train/00000-00059; val/00000-00004 validate).
# One thread; ~25 min per 20 epochs on one core of a 2-core machine running a second job.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
CFG=thesislib/depth/configs/net-x4-ft.yaml
RUN=$HOME/.cache/thesislib/train/net-x4-ft
python -m thesislib.depth.train --config $CFG
python -m thesislib.depth.experiments export --run $RUN --name net-x4-ft
python -m thesislib.depth.experiments evaluate --weights data/weights/net-x4-ft.pt --out data/results/net-x4-ft-eval.json
python -c "from pathlib import Path; from thesislib.depth.experiments import write_card; write_card('data/weights/net-x4-ft.pt', 'data/results/net-x4-ft-eval.json', 'data/weights/net-x4-ft.md', command='bash thesislib/depth/configs/net-x4-ft.sh (see the script)', notes=Path('thesislib/depth/configs/net-x4-ft-card.txt').read_text())"
