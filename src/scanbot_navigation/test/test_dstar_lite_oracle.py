"""D* Lite against an independent oracle: scipy.sparse.csgraph Dijkstra on the same graph.

The oracle graph is built here with numpy from the definition in grid_graph's docstring (octile
step × (1 + mean penalty), no edge into a blocked cell, no corner cutting), not from the
planner's kernels, so a shared bug cannot hide.
"""

import math

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from scanbot_navigation.core.astar import AStar
from scanbot_navigation.core.dstar_lite import OK, UNREACHABLE, DStarLite
from scanbot_navigation.core.grid_graph import grid_path_cost


def oracle_graph(pen: np.ndarray) -> csr_matrix:
    H, W = pen.shape
    idx = np.arange(H * W).reshape(H, W)
    rows, cols, w = [], [], []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            r0, r1 = max(0, -dr), H - max(0, dr)
            c0, c1 = max(0, -dc), W - max(0, dc)
            pu = pen[r0:r1, c0:c1]
            pv = pen[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
            ok = np.isfinite(pu) & np.isfinite(pv)
            step = 1.0
            if dr and dc:
                ok &= np.isfinite(pen[r0:r1, c0 + dc : c1 + dc])
                ok &= np.isfinite(pen[r0 + dr : r1 + dr, c0:c1])
                step = math.sqrt(2.0)
            rows.append(idx[r0:r1, c0:c1][ok])
            cols.append(idx[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok])
            w.append((step * (1.0 + 0.5 * (pu + pv)))[ok])
    return csr_matrix(
        (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(H * W, H * W)
    )


def oracle_cost(pen, start, goal) -> float:
    W = pen.shape[1]
    d = dijkstra(oracle_graph(pen), indices=goal[0] * W + goal[1])
    return float(d[start[0] * W + start[1]])


def check_path(pen, path, start, goal):
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    assert np.isfinite(pen[path[:, 0], path[:, 1]]).all(), "path crosses a blocked cell"
    steps = np.diff(path, axis=0)
    assert (np.abs(steps).max(axis=1) == 1).all(), "path steps are not 8-neighbour moves"
    for (r, c), (dr, dc) in zip(path[:-1], steps):
        if dr and dc:
            assert np.isfinite(pen[r, c + dc]) and np.isfinite(pen[r + dr, c]), "corner cut"


def random_penalties(rng, H, W):
    blocked = rng.random((H, W)) < rng.uniform(0.0, 0.45)
    soft = rng.choice([0.0, 0.0, 0.0, 0.5, 1.0, 3.0], size=(H, W))
    return np.where(blocked, np.inf, soft)


def test_dstar_lite_matches_dijkstra_on_200_random_change_sequences():
    rng = np.random.default_rng(20260501)
    compared = unreachable = 0
    for case in range(200):
        H, W = (int(v) for v in rng.integers(4, 32, size=2))
        pen = random_penalties(rng, H, W)
        start = (int(rng.integers(H)), int(rng.integers(W)))
        goal = (int(rng.integers(H)), int(rng.integers(W)))
        pen[start] = 0.0
        planner = DStarLite(pen)
        planner.set_goal(goal, start)
        for step in range(8):
            res = planner.plan()
            truth = oracle_cost(planner.penalties, start, goal)
            where = f"case {case} step {step} ({H}x{W}, start {start}, goal {goal})"
            if math.isinf(truth):
                assert res.status == UNREACHABLE, f"{where}: oracle says no path, got {res}"
                unreachable += 1
            else:
                assert res.status == OK, f"{where}: oracle cost {truth}, got {res.status}"
                assert abs(res.cost - truth) <= 1e-6, f"{where}: cost {res.cost} ≠ {truth}"
                assert abs(grid_path_cost(planner.penalties, res.path) - truth) <= 1e-6, where
                check_path(planner.penalties, res.path, start, goal)
                compared += 1
            if res.status == OK and len(res.path) > 1:  # the robot moves: k_m changes
                start = tuple(
                    int(v) for v in res.path[int(rng.integers(1, min(4, len(res.path))))]
                )
                planner.set_start(start)
            if step == 5 and rng.random() < 0.3:  # a new goal restarts cleanly
                goal = (int(rng.integers(H)), int(rng.integers(W)))
                planner.set_goal(goal, start)
            k = int(rng.integers(1, max(2, H * W // 10)))
            rr, cc = rng.integers(0, H, k), rng.integers(0, W, k)
            vals = rng.choice([0.0, np.inf, 0.5, 2.0, 4.0], size=k)  # raises and lowerings
            keep = (rr != start[0]) | (cc != start[1])
            planner.update_cells(rr[keep], cc[keep], vals[keep])
    assert compared > 600 and unreachable > 50, (compared, unreachable)


def test_astar_baseline_matches_dijkstra():
    rng = np.random.default_rng(7)
    for _ in range(40):
        H, W = (int(v) for v in rng.integers(4, 40, size=2))
        pen = random_penalties(rng, H, W)
        s = (int(rng.integers(H)), int(rng.integers(W)))
        g = (int(rng.integers(H)), int(rng.integers(W)))
        truth = oracle_cost(pen, s, g) if np.isfinite(pen[s]) else math.inf
        cost, path = AStar(H, W).plan(pen, s, g)
        assert cost == pytest.approx(truth, abs=1e-6) if np.isfinite(truth) else math.isinf(cost)
        if np.isfinite(truth):
            check_path(pen, path, s, g)


def test_nearest_reachable_cell_is_the_closest_to_the_goal():
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(100):
        H, W = (int(v) for v in rng.integers(6, 30, size=2))
        pen = random_penalties(rng, H, W)
        s = (int(rng.integers(H)), int(rng.integers(W)))
        g = (int(rng.integers(H)), int(rng.integers(W)))
        pen[s] = 0.0
        planner = DStarLite(pen)
        planner.set_goal(g, s)
        res = planner.plan()
        if res.status != UNREACHABLE:
            continue
        reach = np.isfinite(dijkstra(oracle_graph(pen), indices=s[0] * W + s[1]).reshape(H, W))
        rr, cc = np.nonzero(reach)
        best = ((rr - g[0]) ** 2 + (cc - g[1]) ** 2).min()
        nr, nc = res.nearest
        assert reach[nr, nc], "nearest cell is not reachable from the start"
        assert (nr - g[0]) ** 2 + (nc - g[1]) ** 2 == best
        checked += 1
    assert checked > 10


def test_unreachable_goal_returns_in_bounded_work():
    """A goal sealed in a box, and one inside an obstacle: 'unreachable', never a hang."""
    H = W = 200
    pen = np.zeros((H, W))
    pen[90:111, 90] = pen[90:111, 110] = pen[90, 90:111] = pen[110, 90:111] = np.inf
    planner = DStarLite(pen)
    planner.set_goal((100, 100), (5, 5))
    res = planner.plan()
    assert res.status == UNREACHABLE
    # D* Lite expands each vertex at most twice per call (once over-, once under-consistent).
    assert res.expansions <= 2 * H * W
    assert res.nearest is not None and pen[res.nearest] == 0
    assert abs(res.nearest[0] - 100) + abs(res.nearest[1] - 100) == 11  # just outside the box
    # Replanning while still unreachable is cheap and still says so.
    planner.set_start((6, 6))
    again = planner.plan()
    assert again.status == UNREACHABLE and again.expansions == 0
    # Opening a door makes it reachable, incrementally.
    planner.update_cells([100], [90], [0.0])
    assert planner.plan().status == OK
    # A goal inside an obstacle.
    planner.set_goal((90, 95), (6, 6))
    res = planner.plan()
    assert res.status == UNREACHABLE and res.nearest is not None
    assert np.hypot(res.nearest[0] - 90, res.nearest[1] - 95) <= 1.5


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="pen"):
        DStarLite(np.full((3, 3), np.nan))
    planner = DStarLite(np.zeros((5, 5)))
    with pytest.raises(ValueError, match="goal"):
        planner.set_goal((9, 9), (0, 0))
    with pytest.raises(ValueError, match="outside"):
        planner.update_cells([7], [0], [1.0])
    with pytest.raises(RuntimeError, match="no goal"):
        planner.plan()
