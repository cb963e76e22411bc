#!/bin/bash
# DAgger on the real pipeline's observations, fine-tuning v2 (small training houses)
cd /work/main && source .venv/bin/activate && source install/setup.bash && export OMP_NUM_THREADS=1
python scripts/dagger_full.py --out runs/dagger_full --init-model models/global_policy \
    --train "small:0-19" --iterations 5 --episodes-per-iteration 16 --betas 0.5,0.25,0.1 \
    --epochs 4 --lr 0.0003 --workers 2
