#!/usr/bin/env bash
# (copied from runs/: to resume, copy this directory back to runs/ppo_goal_s18/ and recreate the snapshot the script names: scripts/snapshot.sh runs/snap_s18 b9a953a, or runs/snap_s18b 3114c42)
# session 18: the head ablation — PPO with the paper's goal head (GoalNet) on v2's trunk, PCP + SPR on, reachability term rho 1,
# otherwise the rank run's settings but lr 1e-4 (a new actor); waits for the view tables runs/ppo_aux_s18.sh builds; resumable
cd /work/main
export SNAPSHOT=/work/main/runs/snap_s18b
source scripts/_env.sh
export OMP_NUM_THREADS=1
until grep -q "validation AUC\|update=0" runs/ppo_aux_s18.log 2>/dev/null; do sleep 30; done
# the same validation baselines (frontier and the teacher on the same tables): not run twice
mkdir -p runs/ppo_goal_s18 && [ -f runs/ppo_goal_s18/validation_baselines.json ] || cp runs/ppo_aux_s18/validation_baselines.json runs/ppo_goal_s18/
python -m scanbot_global_planner.training.cli ppo --out runs/ppo_goal_s18 \
    --init-model models/global_policy --head gaussian --reach-weight 1.0 --train "small:0-19;medium:0-9" \
    --val "small:90000-90007;medium:90000-90005" --updates 300 --episodes-per-update 24 \
    --group-size 4 --advantage rloo --threshold-weight 1.0 \
    --max-decisions 60 --epochs 2 --batch-episodes 4 --lr 0.0001 --critic-warmup 2 --val-every 4 \
    --pcp-coef 0.05 --spr-coef 0.05
