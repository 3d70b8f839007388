#!/bin/sh
# Classification (§4.4.1) at 128^3, OctNet only (the dense twin's step costs ~24 s on two threads, ~37 s
# on one: 3 epochs would take ~3 h of one core): the 64^3 equal-budget protocol of
# octnet_classification_runs_64.sh (3 epochs of batch 8, Adam 1e-3 dropped to 1e-4 for the last epoch,
# weight decay 1e-4, one thread), so that its accuracy continues that curve. Octrees: ~3 s per shape.
# Usage (repository root): sh tools/octnet_classification_runs_128.sh       SEEDS="0 1" sh ...
RES=128 ARCHS=octnet exec sh "$(dirname "$0")/octnet_classification_runs_64.sh"
