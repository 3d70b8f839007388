#!/bin/bash
# Reproduces data/weights/net-x8.pt and data/weights/net-x16.pt (MSRCNN(5,d,r) for Table 3.7's x8 and x16 columns:
# net-x4-ft3 grown to x8 and fine-tuned, then grown to x16 and fine-tuned), their evaluations and cards
# (data/weights/net-x8.md, net-x16.md). Needs data/weights/net-x4-ft3.pt (net-x4-ft3.sh) and its 750 renders.
# One thread: ~31 min (x8, 10 epochs of 93 steps) + ~27 min (x16, 8 epochs of 93 steps).
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
C=thesislib/depth/configs
for f in 8 16; do
  python -m thesislib.depth.train --config $C/net-x$f.yaml
  python -m thesislib.depth.experiments export --run $HOME/.cache/thesislib/train/net-x$f --name net-x$f
  python -m thesislib.depth.experiments evaluate --weights data/weights/net-x$f.pt --out data/results/net-x$f-eval.json
  python -c "from pathlib import Path; from thesislib.depth.experiments import write_card; write_card('data/weights/net-x$f.pt', 'data/results/net-x$f-eval.json', 'data/weights/net-x$f.md', command='bash thesislib/depth/configs/net-x8-x16.sh (see the script)', notes=Path('$C/net-x$f-card.txt').read_text())"
done
