#!/bin/sh
# Classification (§4.4.1) OctNet against its dense twin with the thesis's 20 epochs (issue 12, "on par"):
# the equal-budget protocol of tools/octnet_classification_runs.sh (batch 8, Adam 1e-3, weight decay 1e-4,
# one thread, the same ModelNet10 subset) run for 20 epochs with one step decay to 1e-4 from epoch 16
# (0-based 15). Does the 6-epoch gap between OctNet and dense twin close with the thesis's epoch count?
# Usage (repository root): sh tools/octnet_classification_runs_20.sh     (32^3, seeds 0 1 2, both archs)
#        SEEDS="0" ARCHS="dense" sh tools/octnet_classification_runs_20.sh   (one part, e.g. per core)
#        SEEDS="0 1" RES="8 16" sh tools/octnet_classification_runs_20.sh    (the 8^3 and 16^3 pairs of 04-05)
set -e
export EPOCHS=20 LR_DROP=15
export OUT=${OUT:-data/results/octnet/epochs-20}
export CKPT=${CKPT:-$HOME/.cache/thesislib/octnet-runs/epochs-20}
exec sh "$(dirname "$0")/octnet_classification_runs.sh" ${RES:-32}
