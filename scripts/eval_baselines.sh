#!/usr/bin/env bash
# The baseline evaluation of docs/results.md (issue #12's protocol): every command appends to
# one resumable run dir; rerunning the script resumes where it stopped (finished episodes are
# kept). Commands are ordered by importance, so an interrupted run still leaves complete tables
# for what it reached. Evaluation seeds only (≥ 100000); frontier = the tuned FrontierConfig
# (scripts/tune_frontier.sh, validation seeds). WORKERS (default 2) episodes run at a time.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/_env.sh
OUT=${OUT:-runs/baselines}
WORKERS=${WORKERS:-2}
EVAL="python -m scanbot_bringup.cli evaluate --out $OUT --workers $WORKERS"
ALL=frontier,frontier+greedy,random,oracle
# 1. all four methods, GT poses, realistic sensor, 30 small and 30 medium houses
$EVAL --methods $ALL --splits small --seeds 100000-100029 --pose-modes gt --sensors realistic
$EVAL --methods $ALL --splits medium --seeds 100000-100029 --pose-modes gt --sensors realistic
# 2. the ideal sensor for comparison, small houses
$EVAL --methods $ALL --splits small --seeds 100000-100029 --pose-modes gt --sensors ideal
# 3. 10 large and 5 extra-large houses (200 m / 400 m budgets)
$EVAL --methods $ALL --splits large --seeds 100000-100009 --pose-modes gt --sensors realistic
$EVAL --methods $ALL --splits xlarge --seeds 100000-100004 --pose-modes gt --sensors realistic
# 4. estimated poses (KISS-ICP on the drifting odometry), small and medium houses
$EVAL --methods $ALL --splits small,medium --seeds 100000-100029 --pose-modes slam --sensors realistic
