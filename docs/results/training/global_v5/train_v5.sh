#!/bin/bash
# v5: v2 fine-tuned with DAgger on view tables v2, the one-step teacher, with the gain features
# (path length on the known map, visible unknown area; their inputs start at zero weight)
cd /work/main && source .venv/bin/activate && source install/setup.bash && export OMP_NUM_THREADS=1
python -m scanbot_global_planner.training.cli run --out runs/train_global_v5 \
    --train "small:0-19;medium:0-9" --val "small:90000-90007;medium:90000-90005" \
    --init-model models/global_policy --gain-features true --teacher-lookahead 1 --lr 0.0003 \
    --iterations 6 --episodes-per-iteration 40 --max-decisions 60 --epochs 3 --threads 1
