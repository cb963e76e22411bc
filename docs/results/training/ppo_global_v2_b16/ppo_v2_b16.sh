#!/bin/bash
# (--pcp-coef 0 --spr-coef 0: this run predates the auxiliary tasks, which are on by default since session 18)
# PPO fine-tuning of v2, 16 episodes per update (the shipped imitation model) on the fast environment, v2 view tables
cd /work/main && source .venv/bin/activate && source install/setup.bash && export OMP_NUM_THREADS=1
python -m scanbot_global_planner.training.cli ppo --out runs/ppo_global_v2_b16 \
    --init-model models/global_policy --train "small:0-19;medium:0-9" \
    --val "small:90000-90007;medium:90000-90005" --updates 50 --episodes-per-update 16 \
    --max-decisions 40 --epochs 4 --batch-episodes 4 --lr 0.0001 --critic-warmup 3 --val-every 4 \
    --pcp-coef 0 --spr-coef 0
