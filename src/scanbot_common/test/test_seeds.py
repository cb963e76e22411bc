"""The seed ranges are named once and do not overlap."""

import pytest

from scanbot_common.core.seeds import EVAL_SEED_BASE, TRAIN_SEEDS, VALIDATION_SEEDS, seed_role


def test_seed_roles():
    assert seed_role(0) == "train" and seed_role(89_999) == "train"
    assert seed_role(90_000) == "validation" and seed_role(99_999) == "validation"
    assert seed_role(EVAL_SEED_BASE) == "eval" and seed_role(10**9) == "eval"
    assert TRAIN_SEEDS.stop == VALIDATION_SEEDS.start and VALIDATION_SEEDS.stop == EVAL_SEED_BASE
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError):
            seed_role(bad)
