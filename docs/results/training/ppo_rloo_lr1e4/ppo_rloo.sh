#!/bin/bash
# (--pcp-coef 0 --spr-coef 0: this run predates the auxiliary tasks, which are on by default since session 18)
# PPO from v2 with a per-start leave-one-out baseline (4 starts x 4 episodes per update) and the
# threshold reward (w 1) on the fast environment, v2 view tables; resumable (rerun this script)
cd /work/main && source .venv/bin/activate && source install/setup.bash && export OMP_NUM_THREADS=1
python -m scanbot_global_planner.training.cli ppo --out runs/ppo_rloo \
    --init-model models/global_policy --train "small:0-19;medium:0-9" \
    --val "small:90000-90007;medium:90000-90005" --updates 300 --episodes-per-update 16 \
    --group-size 4 --advantage rloo --threshold-weight 1.0 \
    --max-decisions 60 --epochs 4 --batch-episodes 4 --lr 0.0001 --critic-warmup 2 --val-every 4 \
    --pcp-coef 0 --spr-coef 0
