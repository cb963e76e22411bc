"""The camera's blind zone: paths keep the footprint out of space that was never seen.

The level camera (1.25 m, 90° vertical field of view) sees at horizontal distance r only down to
1.25 m − r, so what it did not see from farther away stays unknown while the robot is next to
it: e.g. the floor behind a wall's end that the robot turns round (small house 90011, random
ROIs). A low object there (a 0.45 m table is in view from 0.8 m on) is hit without ever being
mapped. Known cells whose footprint reaches an unknown cell cost ``unknown_footprint_cost``.
"""

import math
from dataclasses import replace

import numpy as np

from scanbot_common.core.grid import GridMap
from scanbot_navigation.config import NavigatorConfig
from scanbot_navigation.core.navigator import Navigator

RES = 0.05
RADIUS_M = 0.3  # the simulated base; the costmap's default robot_radius_m


def _footprint_hits(occ: np.ndarray, x: float, y: float) -> bool:
    rows, cols = np.nonzero(occ)
    dx = np.maximum(np.maximum(cols * RES - x, 0), x - (cols + 1) * RES)
    dy = np.maximum(np.maximum(rows * RES - y, 0), y - (rows + 1) * RES)
    return bool((np.hypot(dx, dy) < RADIUS_M).any())


def _drive(nav: Navigator, truth: np.ndarray, x, y, yaw, dt=0.1, t_max=120.0):
    """A unicycle that stops at the true obstacles; returns (result, collision steps, min
    distance from the robot's centre to the unknown cells)."""
    t, collisions, collided = 0.0, 0, False
    unknown = np.argwhere(nav.costmap.grid.data < 0)
    centres = (unknown[:, ::-1] + 0.5) * RES
    closest = math.inf
    while t < t_max:
        out = nav.step(x, y, yaw, t, collided=collided)
        closest = min(closest, float(np.hypot(*(centres - (x, y)).T).min()))
        if out.results:
            return out.results[-1], collisions, closest
        v, w = out.command.linear_mps, out.command.angular_radps
        nx, ny = x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt
        collided = _footprint_hits(truth, nx, ny)
        collisions += collided
        if not collided:
            x, y = nx, ny
        yaw += w * dt
        t += dt
    raise AssertionError("the goal neither succeeded nor failed")


def _scene():
    """5 m × 4 m of known floor; beside the straight line start → goal, a 1 m × 1.25 m patch
    never seen (unknown) that hides a low stand (an obstacle in truth, not in the map)."""
    known = np.zeros((80, 100), np.int8)
    known[43:68, 40:60] = -1  # x 2.0–3.0 m, y 2.15–3.4 m
    truth = np.zeros_like(known)
    truth[44:52, 46:54] = 100  # the stand: x 2.3–2.7 m, y 2.2–2.6 m
    return known, truth


def _run(cfg: NavigatorConfig):
    known, truth = _scene()
    nav = Navigator(cfg)
    nav.set_map(GridMap(known, RES))
    assert nav.set_goal(4.2, 2.0, None, "map", "roi", 0.0).accepted
    return _drive(nav, truth, 0.8, 2.0, 0.0)


def test_paths_keep_the_footprint_out_of_unseen_space_and_miss_what_hides_there():
    res, collisions, closest = _run(NavigatorConfig())
    assert res.status == "succeeded" and collisions == 0
    # the footprint (plus margin) stayed off the unknown patch
    assert closest >= RADIUS_M + 0.025
    # without the footprint cost the straight path grazes the patch and hits the stand
    base = NavigatorConfig()
    off = replace(base, costmap=replace(base.costmap, unknown_footprint_cost=0.0))
    _, collisions_off, closest_off = _run(off)
    assert collisions_off > 0 and closest_off < RADIUS_M
