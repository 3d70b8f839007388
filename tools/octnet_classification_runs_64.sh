#!/bin/sh
# Classification (§4.4.1) OctNet against its dense twin at EQUAL budgets at 64^3 (issue 12): as
# tools/octnet_classification_runs.sh but 3 epochs, Adam 1e-3 with one step decay to 1e-4 from epoch 3
# (0-based 2): a dense 64^3 step costs ~10 s on one thread, so the 6-epoch protocol of 32^3 (~1.7 h for
# the dense run alone) does not fit a session; both architectures get the same shorter budget.
# Usage (repository root): sh tools/octnet_classification_runs_64.sh     (SEEDS="0" by default)
# RES (default 64) and ARCHS (default "octnet dense") select other runs of the same protocol
# (tools/octnet_classification_runs_128.sh: RES=128 ARCHS=octnet); EPOCHS and LR_DROP another protocol, e.g.
# the 6 epochs of 32^3 at 64^3:
#   EPOCHS=6 LR_DROP=4 OUT=data/results/octnet/r64-6-epochs CKPT=$HOME/.cache/thesislib/octnet-runs/r64-6-epochs \
#     sh tools/octnet_classification_runs_64.sh
set -e
export EPOCHS=${EPOCHS:-3} LR_DROP=${LR_DROP:-2} SEEDS=${SEEDS:-0}
exec sh "$(dirname "$0")/octnet_classification_runs.sh" ${RES:-64}
