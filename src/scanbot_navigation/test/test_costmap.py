"""Costmap: hard inflation, soft band, unknown cost, and local updates equal a full rebuild."""

import math
from dataclasses import replace

import numpy as np
import pytest

from scanbot_common.core.grid import GridMap
from scanbot_navigation.config import CostmapConfig
from scanbot_navigation.core.costmap import Costmap

RES = 0.05


def test_inflation_blocks_robot_radius_and_decays_over_the_band():
    data = np.zeros((61, 61), np.int8)
    data[30, 30] = 100
    cfg = CostmapConfig(
        robot_radius_m=0.2,
        safety_margin_m=0.05,
        inflation_band_m=0.3,
        inflation_cost=4.0,
        map_edge_is_obstacle=False,
    )
    pen = Costmap(cfg, GridMap(data, RES)).pen
    blocked_m = 0.2 + 0.05 + RES / 2
    for dc in range(0, 20):
        d = dc * RES
        value = pen[30, 30 + dc]
        if d <= blocked_m:
            assert value == math.inf, f"cell {dc} cells away must be blocked"
        elif d < blocked_m + 0.3:
            assert value == pytest.approx(4.0 * (1 - (d - blocked_m) / 0.3))
        else:
            assert value == 0.0
    # Monotone non-increasing away from the obstacle.
    row = pen[30, 35:]
    assert (np.diff(row) <= 1e-12).all()


def test_unknown_is_traversable_at_its_cost_or_blocked_when_asked():
    data = np.full((20, 20), -1, np.int8)
    data[:, :10] = 0
    no_edge = CostmapConfig(map_edge_is_obstacle=False, unknown_footprint_cost=0.0)
    pen = Costmap(replace(no_edge, unknown_cost=2.5), GridMap(data, RES)).pen
    assert (pen[:, :10] == 0).all() and (pen[:, 10:] == 2.5).all()
    pen = Costmap(replace(no_edge, unknown_is_blocked=True), GridMap(data, RES)).pen
    assert np.isinf(pen[:, 10:]).all()


@pytest.mark.parametrize("edge", [True, False])
def test_local_updates_equal_a_full_rebuild(edge):
    rng = np.random.default_rng(5)
    cfg = CostmapConfig(map_edge_is_obstacle=edge)
    data = np.full((150, 170), -1, np.int8)
    cm = Costmap(cfg, GridMap(data.copy(), RES))
    for _ in range(60):
        r, c = int(rng.integers(150)), int(rng.integers(170))
        h, w = int(rng.integers(1, 30)), int(rng.integers(1, 30))
        data[r : r + h, c : c + w] = rng.choice([-1, 0, 100, 30, 70])
        old = cm.pen.copy()
        rows, cols = cm.update(GridMap(data.copy(), RES))
        full = Costmap(cfg, GridMap(data.copy(), RES)).pen
        np.testing.assert_array_equal(cm.pen, full)
        changed = np.zeros_like(old, bool)
        changed[rows, cols] = True
        np.testing.assert_array_equal(changed, old != full)


def test_recovery_obstacles_are_added_and_cleared():
    data = np.zeros((40, 40), np.int8)
    cm = Costmap(CostmapConfig(map_edge_is_obstacle=False), GridMap(data, RES))
    rows, cols = cm.add_obstacles(np.array([20]), np.array([20]))
    assert len(rows) > 0 and np.isinf(cm.pen[20, 20])
    rows2, _ = cm.clear_obstacles()
    assert len(rows2) == len(rows) and (cm.pen == 0).all()


def test_geometry_change_is_refused():
    cm = Costmap(CostmapConfig(), GridMap(np.zeros((10, 10), np.int8), RES))
    with pytest.raises(ValueError, match="geometry"):
        cm.update(GridMap(np.zeros((10, 11), np.int8), RES))


def test_map_edge_is_an_obstacle_beyond_which_nothing_is_mapped():
    # medium house 100009: the 36 m quality map, centred on the start, ended 8 cm inside a
    # corridor wall's end (the map drops points beyond its edge), so the wall was never marked
    # and the robot, passing the door next to it, ran into it (29 collision steps).
    data = np.zeros((40, 60), np.int8)
    pen = Costmap(CostmapConfig(), GridMap(data, RES)).pen
    blocked_m = 0.3 + 0.05 + RES / 2
    for k in range(12):
        d = (k + 1) * RES  # cell k's centre lies (k + 1) cells from the ring outside the grid
        blocked = d <= blocked_m
        for value in (pen[20, k], pen[20, -1 - k], pen[k, 30], pen[-1 - k, 30]):
            assert (value == math.inf) == blocked, f"cell {k} from the edge"
    assert pen[20, 30] == 0.0
    off = Costmap(CostmapConfig(map_edge_is_obstacle=False), GridMap(data, RES)).pen
    assert (off == 0).all()


def test_known_cells_whose_footprint_reaches_unknown_space_cost_extra():
    # The level camera cannot see near the robot (at horizontal distance r only down to
    # 1.25 m − r): turning round a wall's end, the robot swept the floor behind it, never seen
    # (small 90011). A known cell within robot radius + margin of an unknown one costs
    # ``unknown_footprint_cost``, never more than the unknown cell itself.
    data = np.full((20, 40), -1, np.int8)
    data[:, :20] = 0
    cfg = CostmapConfig(map_edge_is_obstacle=False, unknown_cost=1.0, unknown_footprint_cost=0.5)
    pen = Costmap(cfg, GridMap(data, RES)).pen
    blocked_m = 0.3 + 0.05 + RES / 2
    for c in range(20):
        d = (20 - c) * RES  # centre of column c to the centre of the first unknown column
        assert pen[10, c] == (0.5 if d <= blocked_m else 0.0), f"column {c}"
    assert (pen[:, 20:] == 1.0).all()
    with pytest.raises(ValueError, match="unknown_footprint_cost"):
        CostmapConfig(unknown_cost=1.0, unknown_footprint_cost=2.0)
