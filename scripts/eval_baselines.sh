#!/usr/bin/env bash
# The baseline evaluation of docs/results.md: every command appends to one resumable run dir.
# Rerunning the script resumes where it stopped (finished episodes are kept). The commands are
# ordered by importance, so an interrupted run still leaves complete tables for what it reached.
set -euo pipefail
cd "$(dirname "$0")/.."
set +u; source .venv/bin/activate; source install/setup.bash; set -u
OUT=${OUT:-runs/baselines}
EVAL="python -m scanbot_bringup.cli evaluate --out $OUT"
SEEDS=100000-100009
# all four methods with ground-truth poses on 10 small and 10 medium houses
$EVAL --methods frontier+greedy,frontier,random,oracle --splits small,medium --seeds $SEEDS --pose-modes gt
# the two online classical methods with SLAM poses (KISS-ICP on noisy odometry)
$EVAL --methods frontier+greedy,frontier --splits small,medium --seeds $SEEDS --pose-modes slam
# random ROI and the oracle tour with SLAM poses, small houses
$EVAL --methods random,oracle --splits small --seeds $SEEDS --pose-modes slam
# a few large houses (200 m budget), ground-truth poses
$EVAL --methods frontier+greedy,frontier,oracle --splits large --seeds 100000-100001 --pose-modes gt
# random ROI and the oracle tour with SLAM poses, medium houses
$EVAL --methods random,oracle --splits medium --seeds $SEEDS --pose-modes slam
# a third large house
$EVAL --methods frontier+greedy,frontier,oracle --splits large --seeds 100000-100002 --pose-modes gt
