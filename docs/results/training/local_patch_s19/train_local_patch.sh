#!/usr/bin/env bash
# (copied from runs/: to resume, copy this directory back to runs/train_local_patch/ (it2/ aside) and recreate the snapshot: scripts/snapshot.sh runs/snap_s19c 1783fd3, then point SNAPSHOT at it)
# session 19 (#14): the local policy with candidate floor patches, the original run's protocol
# (same seeds; iteration 0 follows the teacher, so its states equal the original run's). Resumable.
set -e
cd /work/main
export SNAPSHOT=/work/main/runs/snap_s19c
source scripts/_env.sh
export OMP_NUM_THREADS=1
python -m scanbot_bringup.cli train local run --out runs/train_local_patch --iterations ${ITERS:-2} --patch-cells 24
