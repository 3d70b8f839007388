#!/bin/bash
# Reproduces data/weights/guided-x4.pt (Guided Inverse Net(3) x4, thesis §3.4.6), its card
# data/weights/guided-x4.md, data/results/guided-x4.json and guided-pd-x4.json (Tables 3.9/3.10 rows at our scale).
# Needs data/weights/net-x4.pt. One thread, ~40 min on a loaded 2-core machine.
# 1. Training data: the Mitsuba renders v1 with their intensity images (the guides), guided-renders.sh
# 2. Fine-tune the guidance parts (resumable), 3. evaluate the Net and the selected epoch on the
# noisy Middlebury benchmark with the colour views as guides, 4. export, 5. write the card.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
C=thesislib/depth/configs
bash $C/guided-renders.sh
python -m thesislib.depth.guided train --config $C/guided-x4.yaml
python -m thesislib.depth.guided tables --rows "Net*=$C/guided-x4.yaml" --out data/results/guided-x4.json
python -m thesislib.depth.guided export --run $HOME/.cache/thesislib/train/guided-x4 --name guided-x4
python -m thesislib.depth.guided card --weights data/weights/guided-x4.pt --results data/results/guided-x4.json \
  --out data/weights/guided-x4.md --notes $C/guided-x4-card.txt \
  --command "bash thesislib/depth/configs/guided-x4.sh (python -m thesislib.depth.guided train --config thesislib/depth/configs/guided-x4.yaml; ... tables; ... export --name guided-x4; ... card)"
# 6. Net+PD* (Table 3.10): the shipped guided-x4 + untrained NLHuber_7-L2 with guide weights (epochs: 0)
python -m thesislib.depth.guided train --config $C/guided-pd-x4.yaml
python -m thesislib.depth.guided tables --rows "Net+PD*=$C/guided-pd-x4.yaml" --out data/results/guided-pd-x4.json
