#!/bin/bash
# (--pcp-coef 0 --spr-coef 0: this run predates the auxiliary tasks, which are on by default since session 18)
# PPO from v2, gentler (lr 3e-5, 2 epochs, 6 starts x 4 episodes per update), leave-one-out baseline, threshold reward w 1; resumable
cd /work/main && source .venv/bin/activate && source install/setup.bash && export OMP_NUM_THREADS=1
python -m scanbot_global_planner.training.cli ppo --out runs/ppo_rloo_lr3e5 \
    --init-model models/global_policy --train "small:0-19;medium:0-9" \
    --val "small:90000-90007;medium:90000-90005" --updates 300 --episodes-per-update 24 \
    --group-size 4 --advantage rloo --threshold-weight 1.0 \
    --max-decisions 60 --epochs 2 --batch-episodes 4 --lr 0.00003 --critic-warmup 2 --val-every 4 \
    --pcp-coef 0 --spr-coef 0
