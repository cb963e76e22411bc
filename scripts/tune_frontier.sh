#!/usr/bin/env bash
# Tune the frontier baseline the way a careful explore_lite user would, on the VALIDATION split
# only (seeds 90000–90007, small houses, realistic sensor, GT poses): each configuration is one
# resumable evaluate run in runs/tune_frontier/<name>; the summary (mean AUC of SC@5 against
# distance, the tuning objective, plus distance to SC ≥ 0.7 & MC ≥ 0.6 and final SC) is written to
# docs/results/frontier_tuning.md by scripts/tune_frontier_summary.py. Round 1 is explore_lite's
# gain/cost ratio (only the ratio matters), minimum frontier size and goal clearance; round 2 the
# neighbourhood of round 1's best with blacklisting and the revisit memory.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/_env.sh
OUT=${OUT:-runs/tune_frontier}
SEEDS=${SEEDS:-90000-90007}
WORKERS=${WORKERS:-2}
declare -A CFG=(
  [default]='{}'
  [cost1_gain1]='{"potential_scale": 1.0, "gain_scale": 1.0}'
  [cost6_gain1]='{"potential_scale": 6.0, "gain_scale": 1.0}'
  [cost3_gain3]='{"potential_scale": 3.0, "gain_scale": 3.0}'
  [minsize1]='{"min_frontier_size_m": 1.0}'
  [clear06]='{"goal_clearance_m": 0.6}'
  # round 2, around the best of round 1 (cost6_gain1)
  [cost12_gain1]='{"potential_scale": 12.0, "gain_scale": 1.0}'
  [cost6_blacklist1]='{"potential_scale": 6.0, "blacklist_radius_m": 1.0}'
  [cost6_revisit15]='{"potential_scale": 6.0, "revisit_radius_m": 1.5}'
  # round 3: round 2's best (cost12_gain1) pushed further, towards nearest-frontier
  [cost40_gain1]='{"potential_scale": 40.0, "gain_scale": 1.0}'
)
for name in default cost1_gain1 cost6_gain1 cost3_gain3 minsize1 clear06 \
    cost12_gain1 cost6_blacklist1 cost6_revisit15 cost40_gain1; do
  python -m scanbot_bringup.cli evaluate --methods frontier --splits small --seeds "$SEEDS" \
    --sensors realistic --pose-modes gt --allow-training-seeds --workers "$WORKERS" \
    --frontier "${CFG[$name]}" --out "$OUT/$name" > /dev/null
done
python scripts/tune_frontier_summary.py "$OUT"
