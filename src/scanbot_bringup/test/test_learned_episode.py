"""The shipped learned global policy loads and scans in the full in-process pipeline."""

import math

from scanbot_bringup.core.episode import EpisodeConfig, run_episode
from scanbot_global_planner.core.learned import find_model_dir, load_model


def test_shipped_weights_load_with_their_card():
    net, cfg, card = load_model(find_model_dir())
    assert sum(p.numel() for p in net.parameters()) > 1e5
    assert card.get("train") and "90000" not in card["train"], "trained on training seeds only"
    assert cfg.candidates.max_candidates == 16


def test_one_full_backend_episode_with_the_shipped_policy():
    res = run_episode(EpisodeConfig(split="small", seed=90001, global_policy="learned",
                                    local_policy="none", max_distance_m=8.0))  # fmt: skip
    assert res.stats["rois"] >= 1 and len(res.stats["global_decision_ms"]) >= 1
    assert res.final["distance_m"] > 1.0 and res.final["mc"] > 0.1
    assert res.config["global_policy"] == "learned"
    assert all(math.isfinite(x) for x in res.stats["global_decision_ms"])


def test_learned_local_policy_in_the_full_pipeline():
    """frontier + learned local: the mission asks the shipped local policy for views at ROIs."""
    res = run_episode(EpisodeConfig(split="small", seed=90002, global_policy="frontier",
                                    local_policy="learned", max_distance_m=12.0))  # fmt: skip
    assert res.config["local_policy"] == "learned" and res.config["method"] == "frontier+learned"
    assert len(res.stats["local_decision_ms"]) >= 1, "no local decision was asked for"
    assert all(math.isfinite(x) for x in res.stats["local_decision_ms"])
    assert res.final["distance_m"] > 1.0 and res.final["oc"] > 0.0
