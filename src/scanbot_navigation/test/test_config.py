"""Config validation, flat parameter names, and the shipped YAML mirroring the dataclasses."""

from pathlib import Path

import pytest
import yaml

from scanbot_navigation.config import (
    ControllerConfig,
    CostmapConfig,
    NavigatorConfig,
    NodeConfig,
    RecoveryConfig,
    TurnCountConfig,
)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: CostmapConfig(robot_radius_m=-0.1), "robot_radius_m"),
        (lambda: CostmapConfig(occupied_threshold=0), "occupied_threshold"),
        (lambda: CostmapConfig(unknown_cost=float("nan")), "unknown_cost"),
        (lambda: ControllerConfig(heading_tolerance_rad=4.0), "heading_tolerance_rad"),
        (lambda: ControllerConfig(arrival_radius_m=0.0), "arrival_radius_m"),
        (lambda: TurnCountConfig(counted_steps=0), "counted_steps"),
        (lambda: RecoveryConfig(stuck_window_s=0.0), "stuck_window_s"),
        (lambda: NodeConfig(cmd_vel_topic="cmd_vel"), "cmd_vel_topic"),
        (lambda: NodeConfig(pose_qos="fast"), "pose_qos"),
    ],
)
def test_nonsense_is_rejected_naming_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_flat_names_round_trip_and_types_are_checked():
    cfg = NavigatorConfig()
    flat = cfg.flat()
    assert flat["controller.heading_tolerance_rad"] == pytest.approx(0.5235987755982988)
    assert flat["controller.arrival_radius_m"] == 0.3
    assert cfg.with_flat(flat) == cfg
    new = cfg.with_flat({"costmap.unknown_cost": 3, "turns.counted_steps": 3})
    assert new.costmap.unknown_cost == 3.0 and new.turns.counted_steps == 3
    with pytest.raises(ValueError, match="unknown navigator parameter"):
        cfg.with_flat({"costmap.nope": 1})
    with pytest.raises(ValueError, match="must be an integer"):
        cfg.with_flat({"turns.counted_steps": 2.5})
    with pytest.raises(ValueError, match="must be a bool"):
        cfg.with_flat({"controller.align_goal_yaw": 1})


def test_shipped_yaml_has_exactly_the_config_fields_with_their_defaults():
    path = Path(__file__).resolve().parents[1] / "config" / "navigator.yaml"
    params = yaml.safe_load(path.read_text())["navigator"]["ros__parameters"]
    flat = {f"{sec}.{k}": v for sec, sub in params.items() for k, v in sub.items()}
    defaults = NavigatorConfig().flat()
    assert set(flat) == set(defaults)
    for k, v in flat.items():
        assert v == pytest.approx(defaults[k]) if isinstance(v, float) else v == defaults[k], k
