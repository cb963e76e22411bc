#!/usr/bin/env bash
# (copied from runs/: to resume, copy this directory back to runs/ppo_aux_s18/ and recreate the snapshot the script names: scripts/snapshot.sh runs/snap_s18 b9a953a, or runs/snap_s18b 3114c42)
# session 18: view tables (v2 format, rebuilt: the cache was gone), then PPO from v2 with the PCP + SPR auxiliary tasks (0.05 each),
# otherwise the lr 3e-5 run's settings (rloo 6 starts x 4, threshold weight 1); resumable: rerun this script
cd /work/main
export SNAPSHOT=/work/main/runs/snap_s18
source scripts/_env.sh
export OMP_NUM_THREADS=1
T="python -m scanbot_global_planner.training.cli"
$T tables --splits small --seeds 90000-90007
$T tables --splits medium --seeds 90000-90005
$T tables --splits small --seeds 0-19
$T tables --splits medium --seeds 0-9
$T ppo --out runs/ppo_aux_s18 \
    --init-model models/global_policy --train "small:0-19;medium:0-9" \
    --val "small:90000-90007;medium:90000-90005" --updates 300 --episodes-per-update 24 \
    --group-size 4 --advantage rloo --threshold-weight 1.0 \
    --max-decisions 60 --epochs 2 --batch-episodes 4 --lr 0.00003 --critic-warmup 2 --val-every 4 \
    --pcp-coef 0.05 --spr-coef 0.05
