"""Greedy NBV on a box seen from one side: selection, feasibility, gain, STOP."""

import json
import math

import numpy as np
import pytest

from scanbot_common.core.grid import GridMap
from scanbot_local_planner.core.greedy_nbv import (
    GreedyNbvConfig,
    GreedyNbvPolicy,
    line_of_sight,
    proxy_surface,
)
from scanbot_local_planner.core.interface import LocalObservation
from scanbot_perception.config import ObjectMapConfig
from scanbot_perception.core.object_map import ObjectMap

BOX = np.array([[2.0, -0.3, 0.0], [2.6, 0.3, 0.8]])


def _face_points(x, step=0.01):
    ys, zs = np.meshgrid(np.arange(-0.3, 0.3, step), np.arange(0.0, 0.8, step))
    return np.stack([np.full(ys.size, x), ys.ravel(), zs.ravel()], 1)


def _map_seen_from_front(also_back=False):
    """Object 5 observed from a camera at the map origin (identity T_map_camera)."""
    om = ObjectMap(ObjectMapConfig())
    p = _face_points(2.0)
    om.update(p, np.tile([-1.0, 0, 0], (len(p), 1)), np.full(len(p), 5), np.eye(4))
    if also_back:
        T = np.eye(4)
        T[0, 3] = 4.5  # a camera behind the box at x = 4.5 (same orientation)
        pb = _face_points(2.6) - [4.5, 0, 0]
        om.update(pb, np.tile([1.0, 0, 0], (len(pb), 1)), np.full(len(pb), 5), T)
    return om


def _free_grid(size_m=10.0, res=0.05):
    n = int(size_m / res)
    data = np.zeros((n, n), np.int8)
    grid = GridMap(data, res, (-size_m / 2, -size_m / 2))
    rc = grid.world_to_cell(BOX[:, :2])
    data[rc[0, 0] : rc[1, 0] + 1, rc[0, 1] : rc[1, 1] + 1] = 100  # the box's footprint
    return grid


def test_proxy_surface_areas():
    pts, nrm, area = proxy_surface(np.array([[0, 0, 0], [1.0, 0.5, 0.4]]), 0.1)
    # 2 sides 5×4, 2 sides 10×4, top 10×5 points
    assert len(pts) == 2 * 20 + 2 * 40 + 50
    assert area == pytest.approx(0.01)
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0)


def test_line_of_sight():
    blocked = np.zeros((10, 10), bool)
    blocked[5, :] = True
    assert not line_of_sight(blocked, (0, 0), (9, 9))
    assert line_of_sight(blocked, (0, 0), (4, 9))


def test_best_view_looks_at_the_unseen_back_side():
    policy = GreedyNbvPolicy(GreedyNbvConfig(min_object_extent_m=0.3))
    obs = LocalObservation(_map_seen_from_front(), _free_grid(), (0.0, 0.0, 0.0), (2.3, 0.0))
    d = policy.select(obs)
    assert d.selected_objects == (5,)
    assert len(d.candidates) == 8
    assert not d.stop
    # the chosen view sees an unseen side: not the front views (x < 1.5 m, facing +x)
    x, y, yaw = d.view
    assert x > 1.5 and math.cos(yaw) < 0.8
    feasible = [c for c in d.candidates if c.feasible]
    front = min(feasible, key=lambda c: c.xy_yaw[0])
    back = max(feasible, key=lambda c: c.xy_yaw[0])
    assert back.gain > front.gain


def test_views_in_obstacles_or_behind_walls_are_infeasible():
    grid = _free_grid()
    rc = grid.world_to_cell(np.array([[3.0, -5.0], [5.0, 5.0]]))
    grid.data[:, rc[0, 1] :] = 100  # a wall filling x ≥ 3 m
    obs = LocalObservation(_map_seen_from_front(), grid, (0.0, 0.0, 0.0), (2.3, 0.0))
    d = GreedyNbvPolicy().select(obs)
    assert any(c.why_infeasible == "not known free with clearance" for c in d.candidates)
    for c in d.candidates:
        if c.feasible:
            assert c.xy_yaw[0] < 3.0 - 0.3


def test_stop_when_the_object_is_complete_or_far_from_the_roi():
    policy = GreedyNbvPolicy(GreedyNbvConfig(done_quality=0.3))
    seen_twice = _map_seen_from_front(also_back=True)
    obs = LocalObservation(seen_twice, _free_grid(), (0.0, 0.0, 0.0), (2.3, 0.0))
    assert policy.select(obs).stop
    far = LocalObservation(_map_seen_from_front(), _free_grid(), (0.0, 0.0, 0.0), (-4.0, -4.0))
    d = GreedyNbvPolicy().select(far)
    assert d.stop and "no incomplete object" in d.info["why"]


def test_unknown_space_views_are_not_feasible():
    grid = _free_grid()
    grid.data[:] = -1
    grid.data[95:105, 95:105] = 0  # only the robot's ±0.25 m neighbourhood is known
    obs = LocalObservation(_map_seen_from_front(), grid, (0.0, 0.0, 0.0), (2.3, 0.0))
    d = GreedyNbvPolicy().select(obs)
    assert d.stop and all(not c.feasible for c in d.candidates)


def test_a_view_is_not_taken_twice():
    policy = GreedyNbvPolicy()
    obs = LocalObservation(_map_seen_from_front(), _free_grid(), (0.0, 0.0, 0.0), (2.3, 0.0))
    first = policy.select(obs).view
    second = policy.select(obs)  # nothing was observed in between
    assert second.view != first
    assert any(c.why_infeasible == "taken before" for c in second.candidates)
    policy.reset(0)
    assert policy.select(obs).view == first


def test_a_restored_memory_keeps_a_view_from_being_taken_twice():
    """A restarted node restores ``memory()``: the new instance goes on as the old one would
    have (the kill table's restarted greedy planner re-sent views it had already sent)."""
    obs = LocalObservation(_map_seen_from_front(), _free_grid(), (0.0, 0.0, 0.0), (2.3, 0.0))
    old = GreedyNbvPolicy()
    first = old.select(obs).view
    saved = json.loads(json.dumps(old.memory()))  # what the node writes and reads back
    expected = old.select(obs).view
    new = GreedyNbvPolicy()
    new.restore_memory(saved)
    assert new.select(obs).view == expected != first
    assert GreedyNbvPolicy().select(obs).view == first  # without the memory: sent again


@pytest.mark.parametrize("memory", [None, {}, {"taken": "x"}, {"taken": [[1.0, 2.0]]},
                                    {"taken": [[1.0, float("nan"), 0.0]]},
                                    {"taken": [[1.0, True, 0.0]]}])  # fmt: skip
def test_a_malformed_memory_is_refused_by_name(memory):
    policy = GreedyNbvPolicy()
    with pytest.raises(ValueError, match="taken"):
        policy.restore_memory(memory)
