"""The navigator core driven on a kinematic unicycle in synthetic houses (no ROS)."""

import math

import numpy as np
import pytest

from scanbot_common.core.grid import GridMap
from scanbot_navigation.config import ControllerConfig, NavigatorConfig, RecoveryConfig
from scanbot_navigation.core.navigator import Navigator
from scanbot_navigation.core.synthetic import house_grid

RES = 0.05
ROBOT_RADIUS_M = 0.15  # the body; the costmap inflates by 0.2 m


def collides(occ: np.ndarray, x: float, y: float, radius_m: float = ROBOT_RADIUS_M) -> bool:
    r = int(math.ceil(radius_m / RES))
    cr, cc = int(y / RES), int(x / RES)
    win = occ[max(0, cr - r) : cr + r + 1, max(0, cc - r) : cc + r + 1]
    rr, cs = np.nonzero(win)
    # distance from the robot centre to the nearest point of each occupied cell square
    px = (cs + max(0, cc - r)) * RES
    py = (rr + max(0, cr - r)) * RES
    dx = np.maximum(np.maximum(px - x, 0), x - (px + RES))
    dy = np.maximum(np.maximum(py - y, 0), y - (py + RES))
    return bool((np.hypot(dx, dy) < radius_m).any())


def drive(nav, occ, x, y, yaw, t_max=200.0, dt=0.1, on_step=None, radius_m=ROBOT_RADIUS_M):
    """Step the navigator and a unicycle that stops at obstacles; returns (result, collisions)."""
    t, collisions, collided = 0.0, 0, False
    while t < t_max:
        out = nav.step(x, y, yaw, t, collided=collided)
        if on_step is not None:
            on_step(nav, t)
        if out.results:
            return out.results[-1], collisions
        v, w = out.command.linear_mps, out.command.angular_radps
        nx, ny = x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt
        collided = collides(occ, nx, ny, radius_m)
        if collided:
            collisions += 1
        else:
            x, y = nx, ny
        yaw += w * dt
        t += dt
    raise AssertionError("navigator neither finished nor aborted the goal")


def revealer(gt, known, radius_m):
    """A crude sensor for drive()'s on_step: the truth within radius_m of the robot becomes
    known (written into ``known``) and the navigator gets the map."""

    def reveal(nav, t):
        g = nav.goal
        if g is None or g.last_pose is None:
            return
        x, y, _ = g.last_pose
        rr, cc = np.ogrid[: gt.shape[0], : gt.shape[1]]
        m = (rr * RES - y) ** 2 + (cc * RES - x) ** 2 <= radius_m**2
        known[m] = gt[m]
        nav.set_map(GridMap(known.copy(), RES))

    return reveal


def free_cells(nav):
    return np.argwhere(np.isfinite(nav.costmap.pen))


def test_reaches_random_goals_in_known_houses_without_collision():
    rng = np.random.default_rng(1)
    outcomes = []
    for seed in range(3):
        gt = house_grid(160, 160, np.random.default_rng(seed), RES)
        nav = Navigator()
        nav.set_map(GridMap(gt, RES))
        free = free_cells(nav)
        for _ in range(3):
            s, g = free[rng.integers(len(free))], free[rng.integers(len(free))]
            x, y = (s[::-1] + 0.5) * RES
            gx, gy = (g[::-1] + 0.5) * RES
            d = nav.set_goal(gx, gy, 0.5, "map", "roi", 0.0)
            assert d.accepted, d.reason
            res, collisions = drive(nav, gt >= 50, x, y, float(rng.uniform(-3, 3)))
            outcomes.append((res.status, collisions))
            assert res.status == "succeeded", res
            assert res.final_xy is not None
            assert math.hypot(res.final_xy[0] - gx, res.final_xy[1] - gy) <= 0.3 + 1e-9
            assert res.distance_m >= math.hypot(gx - x, gy - y) - 0.3
            assert collisions == 0
    assert len(outcomes) == 9


def test_unknown_space_is_explored_and_an_unseen_wall_forces_a_replan():
    # Known: a free corridor map; the truth has a wall with a gap the map does not show.
    gt = np.zeros((80, 120), np.int8)
    gt[:2, :] = gt[-2:, :] = gt[:, :2] = gt[:, -2:] = 100
    gt[2:60, 60:62] = 100  # wall from the top, gap at rows 60..77
    known = np.full_like(gt, -1)
    nav = Navigator()
    nav.set_map(GridMap(known, RES))
    nav.set_goal(5.0, 1.0, None, "map", "nbv", 0.0)

    res, collisions = drive(nav, gt >= 50, 1.0, 1.0, 0.0, on_step=revealer(gt, known, 1.5))
    assert res.status == "succeeded", res
    assert res.replans >= 1 and collisions == 0
    assert res.distance_m > 4.0  # it had to go round the wall through the gap


def _long_wall() -> np.ndarray:
    """6 m × 8 m, a wall at x = 3 m from the bottom to y = 4.8 m: (2, 0.5) → (4, 0.5) is 2 m
    in a straight line and about 9.5 m round the wall's end."""
    gt = np.zeros((120, 160), np.int8)
    gt[:2, :] = gt[-2:, :] = gt[:, :2] = gt[:, -2:] = 100
    gt[:96, 60:62] = 100
    return gt


def test_a_local_goal_round_a_long_detour_is_unreachable_and_a_global_one_is_driven():
    gt = _long_wall()
    nav = Navigator()
    nav.set_map(GridMap(gt, RES))
    assert nav.set_goal(4.0, 0.5, None, "map", "nbv", 0.0).accepted
    res, _ = drive(nav, gt >= 50, 2.0, 0.5, 0.0)
    # limit 3 × 2 m + 2 m = 8 m < the ~9.5 m path: refused before driving
    assert res.status == "unreachable" and "path too long for a local goal" in res.reason, res
    assert res.distance_m < 0.1
    nav.set_goal(4.0, 0.5, None, "map", "roi", 0.0)  # a global goal has no such limit
    res, collisions = drive(nav, gt >= 50, 2.0, 0.5, 0.0, t_max=400.0)
    assert res.status == "succeeded" and res.distance_m > 9.0 and collisions == 0, res
    unlimited = NavigatorConfig(recovery=RecoveryConfig(local_path_factor=0.0))
    nav = Navigator(unlimited)
    nav.set_map(GridMap(gt, RES))
    nav.set_goal(4.0, 0.5, None, "map", "nbv", 0.0)
    res, _ = drive(nav, gt >= 50, 2.0, 0.5, 0.0, t_max=400.0)
    assert res.status == "succeeded", res


def test_a_local_goal_is_given_up_when_the_map_reveals_its_path_is_a_detour():
    # unknown at first: the straight 2 m path is planned and driven until the wall is seen;
    # then driven + the path round the wall exceeds the limit and the goal ends there
    gt = _long_wall()
    known = np.full_like(gt, -1)
    nav = Navigator()
    nav.set_map(GridMap(known, RES))
    nav.set_goal(4.0, 0.5, None, "map", "nbv", 0.0)

    res, collisions = drive(nav, gt >= 50, 2.0, 0.5, 0.0, on_step=revealer(gt, known, 0.8))
    assert res.status == "unreachable" and "path too long for a local goal" in res.reason, res
    assert 0.05 < res.distance_m < 8.0 and collisions == 0, res  # driven some, never the limit


def test_a_goal_whose_route_keeps_flipping_is_aborted_for_no_progress():
    # a ring corridor round a block: the goal is as far over the top as round the bottom, and
    # the corridor the robot is in closes ahead of it while the other opens (a map that keeps
    # changing its mind about two doorways); the robot turns back and forth for ever
    gt = np.zeros((80, 80), np.int8)
    gt[:2, :] = gt[-2:, :] = gt[:, :2] = gt[:, -2:] = 100
    gt[20:60, 20:60] = 100
    top, bottom = (slice(60, 78), slice(39, 41)), (slice(2, 20), slice(39, 41))
    # the detour limit off (its default): this is the first-plan guard on its own
    nav = Navigator()
    nav.set_map(GridMap(gt, RES))
    assert nav.set_goal(3.5, 2.0, None, "map", "roi", 0.0).accepted
    flips = []

    def doors(nav_, t):
        g = nav_.goal
        if g is None or g.last_pose is None:
            return
        x, y, _ = g.last_pose
        closed = top if y > 2.0 else bottom
        if x > 1.2 and not (gt[closed] == 100).all():
            gt[top] = gt[bottom] = 0
            gt[closed] = 100
            flips.append(t)
            nav_.set_map(GridMap(gt.copy(), RES))

    res, collisions = drive(nav, np.zeros_like(gt, bool), 0.5, 2.0, 0.0, t_max=600.0,
                            on_step=doors)  # fmt: skip
    assert res.status == "aborted" and res.reason.startswith("no progress"), res
    assert len(flips) >= 2  # it did turn back more than once
    # the limit: 3 × the first plan (about 6 m round either way) + 10 m
    assert 20.0 < res.distance_m < 3 * 6.5 + 10 + 1.0, res


def _very_long_wall() -> np.ndarray:
    """6 m × 16 m, a wall at x = 3 m from the bottom to y = 14.8 m: (2, 0.5) → (4, 0.5) is
    2 m in a straight line and about 30 m round the wall's end."""
    gt = np.zeros((320, 120), np.int8)
    gt[:2, :] = gt[-2:, :] = gt[:, :2] = gt[:, -2:] = 100
    gt[:296, 60:62] = 100
    return gt


def test_a_global_goal_behind_a_wall_with_a_very_long_way_round_is_unreachable():
    """A graph scan's ROI 2.5 m away behind the outer wall was first planned 27.8 m round the
    house through unknown space and driven until the budget was spent (2026-12-21). Off by
    default (it did not pay, docs/navigation.md): on here at the values it was measured with."""
    limited = NavigatorConfig(recovery=RecoveryConfig(goal_detour_factor=4.0,
                                                      goal_detour_extra_m=15.0))  # fmt: skip
    gt = _very_long_wall()
    nav = Navigator(limited)
    nav.set_map(GridMap(gt, RES))
    assert nav.set_goal(4.0, 0.5, None, "map", "roi", 0.0).accepted
    res, _ = drive(nav, gt >= 50, 2.0, 0.5, 0.0)
    # limit 4 × 2 m + 15 m = 23 m < the ~30 m path: refused before driving
    assert res.status == "unreachable" and "path too long for its distance" in res.reason, res
    assert res.distance_m < 0.1
    # unknown at first: the straight path is driven until the wall shows, then given up — by
    # the first-plan guard here (its 2 m first plan: 3 × 2 + 10 m), the detour limit's twin
    known = np.full_like(gt, -1)
    nav = Navigator(limited)
    nav.set_map(GridMap(known, RES))
    nav.set_goal(4.0, 0.5, None, "map", "roi", 0.0)
    res, collisions = drive(nav, gt >= 50, 2.0, 0.5, 0.0, on_step=revealer(gt, known, 0.8))
    assert res.status in ("unreachable", "aborted"), res
    assert res.reason.startswith(("path too long for its distance", "no progress")), res
    assert 0.05 < res.distance_m < 23.0 and collisions == 0, res
    # without the limit (the default) the way round is driven
    nav = Navigator()
    nav.set_map(GridMap(gt, RES))
    nav.set_goal(4.0, 0.5, None, "map", "roi", 0.0)
    res, collisions = drive(nav, gt >= 50, 2.0, 0.5, 0.0, t_max=600.0)
    assert res.status == "succeeded" and res.distance_m > 28.0 and collisions == 0, res


def test_local_path_limit_is_validated():
    for bad in ({"local_path_factor": 0.5}, {"local_path_factor": -1.0},
                {"local_path_extra_m": -1.0}, {"local_path_factor": float("nan")},
                {"goal_path_factor": 0.5}, {"goal_path_extra_m": float("inf")}):  # fmt: skip
        with pytest.raises(ValueError, match="_path_"):
            RecoveryConfig(**bad)
    for bad in ({"goal_detour_factor": 0.9}, {"goal_detour_factor": float("nan")},
                {"goal_detour_extra_m": -0.1}):  # fmt: skip
        with pytest.raises(ValueError, match="goal_detour_"):
            RecoveryConfig(**bad)


def test_enclosed_goal_is_unreachable_with_the_nearest_reachable_cell():
    gt = np.zeros((60, 60), np.int8)
    gt[20:41, 20] = gt[20:41, 40] = gt[20, 20:41] = gt[40, 20:41] = 100
    nav = Navigator()
    nav.set_map(GridMap(gt, RES))
    d = nav.set_goal(1.5, 1.5, None, "map", "roi", 0.0)
    assert d.accepted
    res, _ = drive(nav, gt >= 50, 0.3, 0.3, 0.0)
    assert res.status == "unreachable"
    nx, ny = res.nearest_reachable_xy
    assert 0.7 < math.hypot(nx - 1.5, ny - 1.5) < 0.9  # just outside the inflated box


def test_hidden_obstacle_is_detected_by_collision_and_avoided():
    gt = np.zeros((80, 100), np.int8)
    gt[:2, :] = gt[-2:, :] = gt[:, :2] = gt[:, -2:] = 100
    truth = gt.copy()
    truth[30:50, 50:54] = 100  # a pillar the map does not know
    cfg = NavigatorConfig(recovery=RecoveryConfig(stuck_window_s=1.0))
    nav = Navigator(cfg)
    nav.set_map(GridMap(gt, RES))
    nav.set_goal(4.5, 2.0, None, "map", "roi", 0.0)
    res, collisions = drive(nav, truth >= 50, 0.5, 2.0, 0.0)
    assert res.status == "succeeded", res
    assert res.stuck_events >= 1 and res.replans >= 1 and res.collisions == collisions >= 1


def test_robot_that_cannot_move_is_aborted_as_stuck():
    gt = np.zeros((40, 40), np.int8)
    cfg = NavigatorConfig(recovery=RecoveryConfig(stuck_window_s=1.0, max_stuck_events=2))
    nav = Navigator(cfg)
    nav.set_map(GridMap(gt, RES))
    nav.set_goal(1.8, 1.0, 0.0, "map", "roi", 0.0)
    t, out = 0.0, None
    while t < 30:
        out = nav.step(0.3, 1.0, 0.0, t)  # wheels spin, the robot never moves
        if out.results:
            break
        t += 0.1
    assert out.results and out.results[0].status == "aborted"
    assert "stuck" in out.results[0].reason


def test_pose_that_moves_as_the_robot_turns_does_not_undo_the_arrival():
    """Regression: an NBV goal ~0.3 m away under SLAM poses flipped between ``align`` (turn to
    the view's yaw) and ``turn`` (head back to the goal) for minutes (small/100006, 1125 rad of
    rotation in one episode), because the estimated position moved a few cm with the heading
    and crossed the arrival radius. Here the pose carries a 5 cm forward lever arm."""
    nav = Navigator()
    nav.set_map(GridMap(np.zeros((40, 60), np.int8), RES))
    goal_yaw = math.pi / 2
    assert nav.set_goal(1.5, 1.0, goal_yaw, "map", "nbv", 0.0).accepted
    x, y, yaw, lever, t, dt = 1.18, 1.0, 0.0, 0.05, 0.0, 0.1
    phases = []
    while t < 30.0:
        ex, ey = x + lever * math.cos(yaw), y + lever * math.sin(yaw)
        out = nav.step(ex, ey, yaw, t)
        phases.append(out.command.phase)
        if out.results:
            break
        x += out.command.linear_mps * math.cos(yaw) * dt
        y += out.command.linear_mps * math.sin(yaw) * dt
        yaw += out.command.angular_radps * dt
        t += dt
    assert out.results and out.results[0].status == "succeeded", phases[-12:]
    assert abs(math.remainder(yaw - goal_yaw, 2 * math.pi)) <= math.radians(10.0)
    assert "turn" not in phases and t < 5.0  # one quarter turn, no approach/align cycles
    # With the margin off, the same start cycles until the stuck detector gives up.
    nav = Navigator(NavigatorConfig(controller=ControllerConfig(arrival_hysteresis_m=0.0)))
    nav.set_map(GridMap(np.zeros((40, 60), np.int8), RES))
    nav.set_goal(1.5, 1.0, goal_yaw, "map", "nbv", 0.0)
    x, y, yaw, t, phases = 1.18, 1.0, 0.0, 0.0, []
    while t < 30.0:
        out = nav.step(x + lever * math.cos(yaw), y + lever * math.sin(yaw), yaw, t)
        phases.append(out.command.phase)
        if out.results:
            break
        yaw += out.command.angular_radps * dt
        x += out.command.linear_mps * math.cos(yaw) * dt
        t += dt
    assert out.results and out.results[0].status == "aborted", out.results
    assert phases.count("turn") > 20 and phases.count("align") > 20


def test_goal_validation_and_preemption():
    nav = Navigator()
    assert "no occupancy grid" in nav.set_goal(1, 1, 0, "map", "roi", 0).reason
    nav.set_map(GridMap(np.zeros((40, 40), np.int8), RES))
    assert "NaN" in nav.set_goal(float("nan"), 1, 0, "map", "roi", 0).reason
    assert "NaN" in nav.set_goal(1, 1, float("inf"), "map", "roi", 0).reason
    assert "frame" in nav.set_goal(1, 1, 0, "odom", "roi", 0).reason
    assert "outside" in nav.set_goal(5, 1, 0, "map", "roi", 0).reason
    assert "outside" in nav.set_goal(-0.1, 1, 0, "map", "roi", 0).reason
    first = nav.set_goal(1.0, 1.0, 0.0, "map", "roi", 0.0)
    assert first.accepted and first.preempted is None
    nav.step(0.3, 0.3, 0.0, 0.1)
    second = nav.set_goal(1.5, 1.5, 0.0, "map", "nbv", 0.2)
    assert second.accepted and second.preempted is not None
    assert second.preempted.status == "aborted" and "preempted" in second.preempted.reason
    assert second.preempted.goal_id == first.goal_id
    with pytest.raises(ValueError, match="frame_id"):
        nav.set_map(GridMap(np.zeros((40, 40), np.int8), RES, frame_id="odom"))


def test_a_passage_closed_by_the_safety_margin_is_retried_with_the_narrow_margin():
    """A 0.70 m gap: with radius 0.3 + margin 0.05 no cell of it is free (no path); the retry
    plans the goal once more with margin 0 and drives through without touching the walls;
    the next goal is planned with the normal margin again. With the retry off: unreachable
    at once, as before."""
    occ = np.zeros((80, 120), np.int8)  # 4 m × 6 m, a wall at x = 3 m with a 0.70 m gap
    occ[:, 60:62] = 100
    occ[26:40, 60:62] = 0  # rows 26–39: y 1.30–2.00 m
    body = occ >= 50  # the unicycle collides with a 0.3 m body, the costmap's radius
    cfg = NavigatorConfig()  # radius 0.3 + margin 0.05
    nav = Navigator(cfg)
    nav.set_map(GridMap(occ, RES))
    assert nav.set_goal(4.5, 1.65, None, "map", "roi", 0.0).accepted
    res, collisions = drive(nav, body, 1.0, 1.65, 0.0, radius_m=0.3)
    assert res.status == "succeeded" and res.narrow_passage and collisions == 0, res
    assert not nav.narrow and nav.costmap.cfg.safety_margin_m == 0.05
    assert nav.set_goal(1.0, 1.65, None, "map", "roi", 0.0).accepted
    res, collisions = drive(nav, body, 4.5, 1.65, math.pi, radius_m=0.3)
    assert res.status == "succeeded" and res.narrow_passage  # again needed, again granted
    assert collisions == 0

    off = NavigatorConfig(recovery=RecoveryConfig(narrow_passage_retry=False))
    nav = Navigator(off)
    nav.set_map(GridMap(occ, RES))
    nav.set_goal(4.5, 1.65, None, "map", "roi", 0.0)
    res, _ = drive(nav, body, 1.0, 1.65, 0.0)
    assert res.status == "unreachable" and not res.narrow_passage


def test_a_goal_unreachable_even_with_the_narrow_margin_is_reported_once():
    occ = np.zeros((80, 120), np.int8)
    occ[:, 60:62] = 100  # no gap at all
    nav = Navigator()
    nav.set_map(GridMap(occ, RES))
    nav.set_goal(4.5, 1.65, None, "map", "roi", 0.0)
    res, _ = drive(nav, occ >= 50, 1.0, 1.65, 0.0)
    assert res.status == "unreachable" and res.narrow_passage and res.replans == 1
    assert not nav.narrow  # the next goal starts with the normal margin


def test_narrow_margin_is_validated():
    with pytest.raises(ValueError, match="narrow_safety_margin_m"):
        RecoveryConfig(narrow_safety_margin_m=-0.1)
