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


#: Distance budget per split (m): episodes stop there, and the curves and the areas under them
#: are taken up to it (evaluation and training alike).
BUDGET_M = {"small": 60.0, "medium": 120.0, "large": 200.0, "xlarge": 400.0}


def parse_seeds(text: str, role: str | None = None) -> list[int]:
    """'100000-100009' or '1,2,5' or a mix → sorted unique ints; with ``role`` ('train',
    'validation', 'eval') every seed must have that role (training never sees an evaluation
    seed)."""
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part:
            a, b = part.split("-", 1)
            lo, hi = int(a), int(b)
            if hi < lo:
                raise ValueError(f"seeds: empty range {part!r}")
            out.update(range(lo, hi + 1))
        else:
            out.add(int(part))
    if not out:
        raise ValueError("seeds: none given")
    if role is not None:
        for s in sorted(out):
            if seed_role(s) != role:
                raise ValueError(f"seed {s} is a {seed_role(s)} seed; only {role} seeds here")
    return sorted(out)


def parse_scenes(text: str, role: str) -> list[tuple[str, int]]:
    """'small:0-39;medium:0-9' → [(split, seed), …], every seed of ``role``."""
    out = []
    for part in text.split(";"):
        part = part.strip()
        if not part:
            continue
        if ":" not in part:
            raise ValueError(f"scenes {part!r}: expected split:seeds")
        split, seeds = part.split(":", 1)
        if split not in BUDGET_M:
            raise ValueError(f"split {split!r}: one of {', '.join(BUDGET_M)}")
        out += [(split, s) for s in parse_seeds(seeds, role)]
    if not out:
        raise ValueError("no scenes given")
    return out
