"""PCP turn counting (reference rule, §4.5) and the path follower on a unicycle model."""

import math

import numpy as np
import pytest

from scanbot_navigation.config import ControllerConfig, TurnCountConfig
from scanbot_navigation.core.controller import PathFollower
from scanbot_navigation.core.turns import TurnCounter

STEP = math.radians(20)


def feed(seq):
    """Reference primitives: 'F' forward 0.5 m, 'L'/'R' 20° turns."""
    tc = TurnCounter(TurnCountConfig())
    for p in seq:
        tc.add(0.5, 0.0) if p == "F" else tc.add(0.0, STEP if p == "L" else -STEP)
    return tc.left, tc.right


@pytest.mark.parametrize(
    "seq, expected",
    [
        ("FLL", (1, 0)),  # second consecutive left counts
        ("FL", (0, 0)),  # one turn is not an event
        ("FLLLLL", (1, 0)),  # third and later add nothing
        ("LLF", (0, 0)),  # no forward move yet
        ("FLRLR", (0, 0)),  # opposite turns reset the run
        ("FLFL", (0, 0)),  # a forward move resets the run
        ("FRRFLLFRR", (1, 2)),
        ("FLLRR", (1, 1)),
    ],
)
def test_reference_turn_rule(seq, expected):
    assert feed(seq) == expected


def test_continuous_motion_is_cut_into_primitives():
    tc = TurnCounter(TurnCountConfig())
    tc.add(0.6, 0.0)  # one forward (0.5 m) and 0.1 m carried over
    for _ in range(90):  # a 90° left turn in place, 1° at a time
        tc.add(0.0, math.radians(1.0))
    assert (tc.left, tc.right, tc.forwards) == (1, 0, 1)
    # A gentle curve: heading changes 20° per metre while driving — never two turns in a row.
    tc2 = TurnCounter(TurnCountConfig())
    for _ in range(400):
        tc2.add(0.01, math.radians(20.0) / 100)
    assert (tc2.left, tc2.right) == (0, 0)
    with pytest.raises(ValueError):
        tc.add(-1.0, 0.0)


def simulate(follower, x, y, yaw, goal_yaw=None, dt=0.05, t_max=120.0):
    phases, t = [], 0.0
    while t < t_max:
        cmd = follower.command(x, y, yaw, goal_yaw)
        phases.append(cmd.phase)
        if cmd.phase == "arrived":
            return x, y, yaw, phases
        x += cmd.linear_mps * math.cos(yaw) * dt
        y += cmd.linear_mps * math.sin(yaw) * dt
        yaw += cmd.angular_radps * dt
        t += dt
    raise AssertionError(f"did not arrive in {t_max} s; last phases {phases[-5:]}")


def test_follower_turns_in_place_then_drives_and_arrives():
    cfg = ControllerConfig()
    f = PathFollower(cfg)
    # Facing away from an L-shaped path: must turn in place first.
    path = np.array([[0.05 * i, 0.0] for i in range(60)] + [[3.0, 0.05 * i] for i in range(60)])
    f.set_path(path)
    x, y, yaw, phases = simulate(f, 0.0, 0.0, math.pi, goal_yaw=0.0)
    assert phases[0] == "turn" and "drive" in phases and "align" in phases
    assert math.hypot(x - 3.0, y - 2.95) <= cfg.arrival_radius_m
    assert abs(math.remainder(yaw, 2 * math.pi)) <= cfg.goal_yaw_tolerance_rad
    # Turn in place first, then drive (no turning back and forth on a gentle path).
    first_drive = phases.index("drive")
    assert set(phases[:first_drive]) == {"turn"}


def test_follower_without_goal_yaw_stops_at_the_arrival_radius():
    f = PathFollower(ControllerConfig(arrival_radius_m=0.3))
    f.set_path(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]))
    x, y, _, phases = simulate(f, 0.0, 0.0, 0.0)
    assert 1.65 <= x <= 1.75 and abs(y) < 0.05 and "align" not in phases
    with pytest.raises(ValueError):
        f.set_path(np.array([[np.nan, 0.0]]))
