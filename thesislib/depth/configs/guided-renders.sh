#!/bin/bash
# The training data of the guided runs (guided-x4.sh, pdnet-guided-x4.sh): the Mitsuba renders v1 with their
# intensity images (the guides), 25 validation and 60 training maps of 622 x 810. One thread, ~20 min on a
# loaded 2-core machine (14-21 s per render); deterministic (seed 0), files already there are kept.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
R=$HOME/.cache/thesislib/renders/v1
for split in "val 25" "train 60"; do
  set -- $split
  python -m thesislib.depth.render --n $2 --size 622 810 --split $1 --seed 0 --spp 4 --threads 1 --out $R --no-progress
done
