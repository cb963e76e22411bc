#!/usr/bin/env bash
# Issue #14's full-pipeline judgement of the learned local policy: frontier + greedy NBV against
# frontier + learned and learned + learned (the shipped global and local policies), GT poses,
# realistic sensor, held-out houses, paired scene by scene. Resumable (finished episodes kept).
# LOCAL_MODEL / GLOBAL_MODEL (default: the shipped models/), WORKERS (default 2), SEEDS, SPLITS;
# with SNAPSHOT=DIR (scripts/snapshot.sh) name the models: the snapshot holds no models/.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/_env.sh
OUT=${OUT:-runs/learned_local_eval}
WORKERS=${WORKERS:-2}
SEEDS=${SEEDS:-100000-100009}
for split in ${SPLITS:-small medium}; do
  python -m scanbot_bringup.cli evaluate --out "$OUT" --workers "$WORKERS" \
    --methods frontier+greedy,frontier+learned,learned+learned --splits "$split" \
    --seeds "$SEEDS" --pose-modes gt --sensors realistic ${LOCAL_MODEL:+--local-model "$LOCAL_MODEL"} \
    ${GLOBAL_MODEL:+--model "$GLOBAL_MODEL"}
done
python -m scanbot_bringup.cli compare "$OUT" --baseline frontier+greedy --out "$OUT/paired.md" \
  --metrics auc_oc_distance,auc_oq_distance,final_oc,final_oq,distance,auc_sc_distance,final_sc,distance_to_threshold
