#!/bin/bash
# Reproduces data/weights/net-x4-ft3.pt (MSRCNN(5,d,r) x4: net-x4-ft2 fine-tuned on the 750 training renders,
# cosine-decayed rate), see data/weights/net-x4-ft3.md. Needs data/weights/net-x4-ft2.pt (net-x4-ft2.sh) and the
# renders v1 train/00000-00749 and val/00000-00004 (step 1; ~6.5 s per render on one core, resumable; two
# processes with disjoint --first/--n ranges give the same files). One thread; ~50 min for 16 epochs.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
R=$HOME/.cache/thesislib/renders/v1
python -m thesislib.depth.render --n 5 --size 622 810 --split val --seed 0 --spp 4 --threads 1 --out $R
python -m thesislib.depth.render --n 750 --size 622 810 --split train --seed 0 --spp 4 --threads 1 --out $R
CFG=thesislib/depth/configs/net-x4-ft3.yaml
RUN=$HOME/.cache/thesislib/train/net-x4-ft3
python -m thesislib.depth.train --config $CFG
python -m thesislib.depth.experiments export --run $RUN --name net-x4-ft3
python -m thesislib.depth.experiments evaluate --weights data/weights/net-x4-ft3.pt --out data/results/net-x4-ft3-eval.json
python -c "from pathlib import Path; from thesislib.depth.experiments import write_card; write_card('data/weights/net-x4-ft3.pt', 'data/results/net-x4-ft3-eval.json', 'data/weights/net-x4-ft3.md', command='bash thesislib/depth/configs/net-x4-ft3.sh (see the script)', notes=Path('thesislib/depth/configs/net-x4-ft3-card.txt').read_text())"
