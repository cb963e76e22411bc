#!/usr/bin/env bash
# (copied from runs/: to resume, copy this directory back to runs/train_local_mix/ (it2/ aside) and recreate the snapshot: scripts/snapshot.sh runs/snap_s19d c48a51d)
# session 19 (#14): the local policy with candidate patches, trained and validated on a mix of start
# conditions (0-16 prior frames within 4 m: the room evaluation's sparse 0-3 and dense 6-16 both inside). Resumable.
set -e
cd /work/main
export SNAPSHOT=/work/main/runs/snap_s19d
source scripts/_env.sh
export OMP_NUM_THREADS=1
python -m scanbot_bringup.cli train local run --out runs/train_local_mix --iterations ${ITERS:-3} --patch-cells 24 \
  --prior-views 0-16 --prior-radius-m 4.0
