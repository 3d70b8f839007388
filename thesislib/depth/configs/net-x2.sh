#!/bin/bash
# Reproduces data/weights/net-x2.pt (MSRCNN(5,d,r), x2, Huber eps=0.004), see data/weights/net-x2.md.
# 1. Training data: the Mitsuba renders v1 of thesislib.depth.render (code at commit 918ae9e),
#    seed 0, 622x810, spp 4, into $HOME/.cache/thesislib/renders/v1:
#      python -m thesislib.depth.render --n 25 --size 622 810 --split val --seed 0 --spp 4 --threads 1 --out $HOME/.cache/thesislib/renders/v1
#      python -m thesislib.depth.render --n 200 --size 622 810 --split train --seed 0 --spp 4 --threads 1 --out $HOME/.cache/thesislib/renders/v1
#    (net-x2.yaml names the files it uses; only those must exist).
# 2. Train (one core), 3. export the selected epoch, 4. evaluate on Tables 3.6/3.7.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
CFG=thesislib/depth/configs/net-x2.yaml
RUN=$HOME/.cache/thesislib/train/net-x2
python -m thesislib.depth.train --config $CFG
python -m thesislib.depth.experiments export --run $RUN --name net-x2
python -m thesislib.depth.experiments evaluate --weights data/weights/net-x2.pt --out data/results/net-x2-eval.json
