#!/bin/bash
# Reproduces data/weights/net-x4-ft2.pt (MSRCNN(5,d,r) x4: net-x4-ft fine-tuned again, cosine-decayed rate),
# see data/weights/net-x4-ft2.md. Needs data/weights/net-x4-ft.pt (net-x4-ft.sh) and the 80 renders of
# guided-renders.sh (val/00005-00024, train/00000-00059; val/00000-00004 validate).
# One thread; ~47 min for 20 epochs on one core of a 2-core machine running a second job.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
CFG=thesislib/depth/configs/net-x4-ft2.yaml
RUN=$HOME/.cache/thesislib/train/net-x4-ft2
python -m thesislib.depth.train --config $CFG
python -m thesislib.depth.experiments export --run $RUN --name net-x4-ft2
python -m thesislib.depth.experiments evaluate --weights data/weights/net-x4-ft2.pt --out data/results/net-x4-ft2-eval.json
python -c "from pathlib import Path; from thesislib.depth.experiments import write_card; write_card('data/weights/net-x4-ft2.pt', 'data/results/net-x4-ft2-eval.json', 'data/weights/net-x4-ft2.md', command='bash thesislib/depth/configs/net-x4-ft2.sh (see the script)', notes=Path('thesislib/depth/configs/net-x4-ft2-card.txt').read_text())"
