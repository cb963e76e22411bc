"""The in-process episode runner: determinism, bookkeeping, and a full small-house scan."""

import math

import numpy as np
import pytest

from scanbot_bringup.core.episode import EpisodeConfig, run_episode

SEED = 100_000  # an evaluation-split scene


def test_short_episodes_are_deterministic_for_their_seed():
    cfg = EpisodeConfig(split="small", seed=SEED, max_distance_m=4.0)
    a, b = run_episode(cfg), run_episode(cfg)
    np.testing.assert_array_equal(a.trajectory_gt, b.trajectory_gt)
    timing = ("global_decision_ms", "local_decision_ms")  # compute times: not deterministic
    assert a.final == b.final and a.auc == b.auc
    assert {k: v for k, v in a.stats.items() if k not in timing} == {
        k: v for k, v in b.stats.items() if k not in timing
    }
    # every ROI came from a timed global decision
    assert len(a.stats["global_decision_ms"]) >= max(1, a.stats["rois"])
    assert a.termination == "budget_spent" and a.final["distance_m"] >= 4.0
    assert a.stats["collisions"] == 0
    # the metrics curve is sampled in distance order and ends with the final metrics
    d = [c["distance_m"] for c in a.curve]
    assert d == sorted(d) and a.curve[-1] == a.final
    # sampled at ≤ 1 m (plus at most one control step of travel)
    assert max(y - x for x, y in zip(d, d[1:], strict=False)) <= 1.0 + 0.11
    assert (
        a.config["sensor"] == "realistic" and a.config["world"]["noise"]["depth_sigma_base_m"] > 0
    )
    assert set(a.auc) == {
        f"{m}_{x}" for m in ("sc", "mc", "oc", "oq") for x in ("distance", "time")
    }
    assert all(0.0 <= v <= 1.0 for v in a.auc.values())
    assert 0.3 < a.stats["observable_share"] < 1.0
    assert 0.0 < a.final["mc"] <= 1.0 and 0.0 < a.final["sc"]["0.05"] <= 1.0
    json_ready = a.to_json()
    assert len(json_ready["trajectory_gt"]) == len(a.trajectory_gt)


@pytest.mark.parametrize("mode", ["slam_model", "slam_loop"])
def test_a_short_frame_to_model_slam_episode_tracks_the_drive(mode):
    res = run_episode(EpisodeConfig(split="small", seed=SEED, pose_mode=mode,
                                    max_distance_m=4.0))  # fmt: skip
    assert res.config["pose_mode"] == mode and res.stats["frames"] > 20
    assert res.stats["loop_closures"] == 0  # (4 m: nothing old enough to close a loop with)
    gt, est = res.trajectory_gt, res.trajectory_est
    assert len(gt) == len(est) and not np.array_equal(gt, est)  # estimated, not copied
    err = np.hypot(*(np.asarray(gt)[:, :2] - np.asarray(est)[:, :2]).T)
    assert err.max() < 0.3, err.max()  # 4 m of realistic odometry, tracked
    assert res.final["mc"] > 0.0


def test_config_rejects_unknown_methods():
    with pytest.raises(ValueError, match="global_policy"):
        EpisodeConfig(global_policy="magic")
    with pytest.raises(ValueError, match="pose_mode"):
        EpisodeConfig(pose_mode="lidar")


def test_full_small_house_scan_with_frontier_and_greedy_nbv():
    res = run_episode(EpisodeConfig(split="small", seed=SEED, global_policy="frontier",
                                    local_policy="greedy", max_distance_m=60.0))  # fmt: skip
    sc = res.final["sc"]["0.05"]
    assert res.termination in ("no_reachable_goal", "budget_spent"), res.detail
    assert res.final["mc"] >= 0.9, res.final
    assert sc >= 0.8, f"SC@5cm {sc:.3f} < 0.8 after {res.final['distance_m']:.1f} m ({res.detail})"
    assert res.stats["collisions"] == 0
    assert not math.isnan(res.stats["distance_to_threshold_m"])
