#!/usr/bin/env bash
# session 19 (#14): the local policy WITHOUT candidate patches (the ablation of train_local_patch.sh), the original run's protocol
# (same seeds; iteration 0 follows the teacher, so its states equal the original run's). Resumable.
set -e
cd /work/main
export SNAPSHOT=/work/main/runs/snap_s19c
source scripts/_env.sh
export OMP_NUM_THREADS=1
python -m scanbot_bringup.cli train local run --out runs/train_local_nopatch --iterations ${ITERS:-2} --patch-cells 0
