#!/usr/bin/env bash
# The baseline evaluation of docs/results.md: every command appends to one resumable run dir.
# Rerunning the script resumes where it stopped (finished episodes are kept).
set -euo pipefail
cd "$(dirname "$0")/.."
set +u; source .venv/bin/activate; source install/setup.bash; set -u
OUT=${OUT:-runs/baselines}
M=frontier+greedy,frontier,random,oracle
python -m scanbot_bringup.cli evaluate --out "$OUT" --methods $M --splits small,medium --seeds 100000-100009 --pose-modes gt,slam
python -m scanbot_bringup.cli evaluate --out "$OUT" --methods frontier+greedy,frontier,oracle --splits large --seeds 100000-100002 --pose-modes gt
