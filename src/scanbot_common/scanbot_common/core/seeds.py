"""The scene-seed ranges of training, validation and evaluation — named once, used everywhere.

- training: seeds 0 … 89 999 (policies learn on these scenes);
- validation: seeds 90 000 … 99 999 (hyperparameters, checkpoints and the baselines' tuning);
- evaluation (test): seeds ≥ 100 000 (only for judging; never for choosing anything).

Scenes are generated per (split, seed), so every split has the same three ranges.
"""

from __future__ import annotations

TRAIN_SEEDS = range(0, 90_000)
VALIDATION_SEEDS = range(90_000, 100_000)
#: Seeds ≥ this are the evaluation split.
EVAL_SEED_BASE = 100_000


def seed_role(seed: int) -> str:
    """'train', 'validation' or 'eval' for a scene seed; ValueError for a negative one."""
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed: must be an integer ≥ 0, got {seed!r}")
    if seed in TRAIN_SEEDS:
        return "train"
    if seed in VALIDATION_SEEDS:
        return "validation"
    return "eval"
