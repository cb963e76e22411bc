"""Frontier and random-ROI baselines on grids small enough to check by hand."""

import numpy as np
import pytest

from scanbot_common.core.grid import GridMap
from scanbot_global_planner.core.frontier import (
    FrontierConfig,
    FrontierPolicy,
    find_frontiers,
    frontier_cells,
)
from scanbot_global_planner.core.interface import GlobalObservation
from scanbot_global_planner.core.random_roi import RandomRoiConfig, RandomRoiPolicy


def _grid(data, res=0.1):
    return GridMap(np.asarray(data, dtype=np.int8), res, (0.0, 0.0))


def test_frontier_cells_are_free_cells_next_to_unknown():
    occ = np.array(
        [
            [0, 0, -1],
            [0, 100, -1],
            [0, 0, 0],
        ]
    )
    f = frontier_cells(occ)
    # (0,1) touches (0,2),(1,2); (2,1),(2,2) touch (1,2); obstacles are never frontiers
    assert f.tolist() == [
        [False, True, False],
        [False, False, False],
        [False, True, True],
    ]


def test_explore_lite_cost_prefers_near_over_far_when_sizes_match():
    occ = np.full((20, 40), 0, np.int8)
    occ[:, :2] = -1  # frontier along the left edge (column 2), 20 cells
    occ[:, 38:] = -1  # frontier along the right edge (column 37), 20 cells
    obs = GlobalObservation(_grid(occ), (1.0, 1.0, 0.0))  # robot nearer the left edge
    cfg = FrontierConfig(potential_scale=3.0)  # explore_lite's default weights
    fr = find_frontiers(obs, cfg)
    assert len(fr) == 2
    assert fr[0].goal_cell[1] == 2 and fr[1].goal_cell[1] == 37
    # cost = 3·distance − 1·size: left: distance (10 − 2)·0.1 = 0.8 m, size 2.0 m
    assert fr[0].size_m == pytest.approx(2.0)
    assert fr[0].distance_m == pytest.approx(0.8)
    assert fr[0].cost == pytest.approx(3 * 0.8 - 2.0)
    assert fr[1].cost == pytest.approx(3 * 2.7 - 2.0)
    assert FrontierPolicy(cfg).select(obs).xy_m[0] == pytest.approx(0.25)
    # the tuned default weighs distance 12:1: the nearer frontier still wins
    assert FrontierConfig().potential_scale == 12.0
    assert FrontierPolicy().select(obs).xy_m[0] == pytest.approx(0.25)


def test_bigger_frontier_wins_when_gain_dominates():
    occ = np.zeros((30, 30), np.int8)
    occ[:, :1] = -1  # long frontier (30 cells) at column 1, far from the robot
    occ[28:, 25:] = -1  # short frontier near the robot
    obs = GlobalObservation(_grid(occ), (2.0, 2.0, 0.0))
    small_gain = FrontierPolicy(FrontierConfig(gain_scale=0.0)).select(obs)
    big_gain = FrontierPolicy(FrontierConfig(gain_scale=10.0)).select(obs)
    assert small_gain.xy_m[0] > 2.0 and big_gain.xy_m[0] < 0.5


def test_small_frontiers_and_blacklisted_goals_are_skipped():
    occ = np.zeros((10, 10), np.int8)
    occ[0, 0] = -1  # 3 frontier cells = 0.3 m < 0.5 m
    obs = GlobalObservation(_grid(occ), (0.5, 0.5, 0.0))
    assert FrontierPolicy().select(obs) is None
    occ = np.zeros((10, 30), np.int8)
    occ[:, :1] = -1
    goal = FrontierPolicy().select(GlobalObservation(_grid(occ), (2.0, 0.5, 0.0)))
    assert goal is not None
    again = FrontierPolicy().select(
        GlobalObservation(_grid(occ), (2.0, 0.5, 0.0), failed_goals_xy=(goal.xy_m,))
    )
    assert again is None


def test_fully_explored_map_has_no_frontier():
    occ = np.zeros((10, 10), np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = 100
    assert FrontierPolicy().select(GlobalObservation(_grid(occ), (0.5, 0.5, 0.0))) is None


def test_random_roi_is_seeded_in_window_and_avoids_obstacles():
    occ = np.full((200, 200), -1, np.int8)
    occ[:, 100:] = 100  # the right half is wall
    obs = GlobalObservation(_grid(occ, 0.05), (5.0, 5.0, 0.0))
    p = RandomRoiPolicy(RandomRoiConfig(half_window_m=3.0))
    p.reset(7)
    goals = [p.select(obs).xy_m for _ in range(50)]
    p.reset(7)
    assert goals == [p.select(obs).xy_m for _ in range(50)]
    xy = np.array(goals)
    assert (np.abs(xy - 5.0) <= 3.0).all()
    assert (xy[:, 0] < 5.0).all(), "goals must avoid the known obstacle half"


def test_random_roi_gives_up_when_everything_is_blocked():
    occ = np.full((20, 20), 100, np.int8)
    p = RandomRoiPolicy(RandomRoiConfig(half_window_m=0.5, max_tries=20))
    assert p.select(GlobalObservation(_grid(occ), (1.0, 1.0, 0.0))) is None


def test_configs_reject_nonsense():
    with pytest.raises(ValueError):
        FrontierConfig(potential_scale=-1)
    with pytest.raises(ValueError):
        RandomRoiConfig(half_window_m=0)


def test_a_frontier_that_survives_a_visit_is_not_chosen_again():
    occ = np.zeros((20, 40), np.int8)
    occ[:, :2] = -1
    occ[:, 38:] = -1
    obs = GlobalObservation(_grid(occ), (1.0, 1.0, 0.0))
    p = FrontierPolicy()
    first = p.select(obs)
    second = p.select(obs)  # same map: the left frontier was visited, so the right one is next
    assert first.xy_m[0] < 1.0 and second.xy_m[0] > 3.0
    assert p.select(obs) is None
    p.reset(0)
    assert p.select(obs).xy_m == first.xy_m


def test_goal_keeps_clear_of_walls_and_wall_hugging_frontiers_are_skipped():
    occ = np.zeros((40, 40), np.int8)
    occ[:, :1] = -1  # frontier along column 1 ...
    occ[:20, 3] = 100  # ... with a wall 2 cells (0.2 m) away along its lower half
    obs = GlobalObservation(_grid(occ), (2.0, 2.0, 0.0))
    goal = FrontierPolicy(FrontierConfig(goal_clearance_m=0.25)).select(obs)
    rc = obs.occupancy.world_to_cell(np.array(goal.xy_m))[0]
    assert rc[0] >= 21, "the goal must lie where the wall leaves 0.25 m"
    occ[:, 3] = 100  # the wall along the whole frontier: no cell has 0.35 m clearance
    assert FrontierPolicy().select(GlobalObservation(_grid(occ), (2.0, 2.0, 0.0))) is None


def _room_behind_gap(gap_cells: int) -> np.ndarray:
    """A 4 m × 6 m map (0.1 m cells): the robot's room (x < 3 m), a wall at x = 3 m with a gap of
    ``gap_cells`` cells, a known room behind it and unknown space beyond x = 5 m."""
    occ = np.zeros((40, 60), np.int8)
    occ[:, 30] = 100
    occ[20 - gap_cells // 2 : 20 - gap_cells // 2 + gap_cells, 30] = 0
    occ[:, 50:] = -1
    return occ


def test_a_frontier_behind_a_gap_the_robot_cannot_pass_is_skipped():
    obs = GlobalObservation(_grid(_room_behind_gap(4)), (1.0, 2.0, 0.0))  # a 0.4 m gap
    strict = FrontierConfig(fallback_unconnected=False)
    assert FrontierPolicy(strict).select(obs) is None, "0.4 m < 2 × 0.375 m: not reachable"
    # without the connectivity check the same frontier is chosen (the navigator then fails)
    assert FrontierPolicy(FrontierConfig(passage_clearance_m=0.0)).select(obs) is not None
    wide = GlobalObservation(_grid(_room_behind_gap(10)), (1.0, 2.0, 0.0))  # a 1 m door
    goal = FrontierPolicy().select(wide)
    assert goal is not None and goal.xy_m[0] > 4.5


def test_a_robot_hugging_a_wall_still_finds_its_component():
    occ = _room_behind_gap(10)
    occ[:, 0] = 100
    # the robot's own cell is 0.15 m from the wall (inside the blocked radius)
    goal = FrontierPolicy().select(GlobalObservation(_grid(occ), (0.2, 2.0, 0.0)))
    assert goal is not None and goal.xy_m[0] > 4.5


def test_when_no_frontier_is_connected_the_scan_goes_on_with_an_unconnected_one():
    # small/100001 (frontier + greedy) ended after 6.9 m: every frontier lay behind a passage
    # the map drew narrower than the blocked radius. The fallback chooses one anyway.
    obs = GlobalObservation(_grid(_room_behind_gap(4)), (1.0, 2.0, 0.0))
    goal = FrontierPolicy().select(obs)
    assert goal is not None and goal.xy_m[0] > 4.5 and goal.info["unconnected_fallback"]
    # while a connected frontier exists, the unconnected ones are not considered
    occ = _room_behind_gap(4)
    occ[:, :2] = -1  # a short frontier in the robot's own room, along x = 0.2 m
    occ[:10, :2] = 0
    goal = FrontierPolicy().select(GlobalObservation(_grid(occ), (2.5, 2.0, 0.0)))
    assert goal is not None and goal.xy_m[0] < 1.0 and not goal.info["unconnected_fallback"]


def _frontier_tuples(fs):
    return [(f.goal_cell, round(f.size_m, 9), round(f.distance_m, 9), round(f.cost, 9),
             f.cells.tolist()) for f in fs]  # fmt: skip


@pytest.mark.parametrize("seed", range(6))
def test_the_known_window_search_equals_the_whole_grid_search(seed):
    rng = np.random.default_rng(seed)
    occ = np.full((160, 160), -1, np.int8)
    r0, c0 = rng.integers(20, 60, 2)
    h, w = rng.integers(30, 80, 2)
    occ[r0 : r0 + h, c0 : c0 + w] = 0  # a known room ...
    walls = rng.random((h, w)) < 0.04
    occ[r0 : r0 + h, c0 : c0 + w][walls] = 100  # ... with clutter
    occ[r0 : r0 + h, c0] = 100
    occ[r0 + h // 2 : r0 + h // 2 + 6, c0] = 0  # a door in its west wall
    pose = (float((c0 + w // 2) * 0.1), float((r0 + h // 2) * 0.1), 0.0)
    obs = GlobalObservation(_grid(occ), pose, failed_goals_xy=((pose[0] + 1.0, pose[1]),))
    for cfg in (FrontierConfig(), FrontierConfig(passage_clearance_m=0.0)):
        a = find_frontiers(obs, cfg, ((pose[0], pose[1] + 1.0),))
        b = find_frontiers(obs, cfg, ((pose[0], pose[1] + 1.0),), window=False)
        assert _frontier_tuples(a) == _frontier_tuples(b)
