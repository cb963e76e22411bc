"""Benchmark: incremental D* Lite replans vs from-scratch A* on 720×720 grids, two scenarios.

Synthetic houses (scanbot_navigation.core.synthetic) at 0.05 m. Each step the robot drives
0.5 m along its path, the map changes (see :func:`change_band` and :func:`change_reveal`), the
costmap is updated locally, D* Lite repairs its search, and A* plans from scratch on the same
costs from the same cell; both costs must agree to 1e-6.

    python bench/bench_navigation.py [--houses 4] [--steps 40] [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.ndimage import distance_transform_edt

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import write  # noqa: E402

from scanbot_common.core.grid import GridMap  # noqa: E402
from scanbot_navigation.config import CostmapConfig  # noqa: E402
from scanbot_navigation.core.astar import AStar  # noqa: E402
from scanbot_navigation.core.costmap import Costmap  # noqa: E402
from scanbot_navigation.core.dstar_lite import DStarLite  # noqa: E402
from scanbot_navigation.core.grid_graph import PaddedGrid, reachable_from  # noqa: E402
from scanbot_navigation.core.synthetic import house_grid  # noqa: E402

RES = 0.05
SCENARIOS = ("local", "band", "reveal")


def disc(shape, centre, radius):
    r0, c0 = centre
    rr, cc = np.ogrid[: shape[0], : shape[1]]
    return (rr - r0) ** 2 + (cc - c0) ** 2 <= radius**2


def pick_start_goal(gt_pen, rng, min_dist_cells):
    H, W = gt_pen.shape
    free = np.argwhere(np.isfinite(gt_pen))
    for _ in range(1000):
        s, g = free[rng.integers(len(free))], free[rng.integers(len(free))]
        if np.hypot(*(s - g)) < min_dist_cells:
            continue
        pg = PaddedGrid(gt_pen)
        seen = np.zeros(len(pg.pen), bool)
        reachable_from(pg.pen, pg.Wp, pg.vertex(s), seen)
        if seen[pg.vertex(g)]:
            return tuple(int(v) for v in s), tuple(int(v) for v in g)
    raise RuntimeError("no reachable start/goal pair")


_CLEARANCE = {}


def clearance_m(gt):
    key = id(gt)
    if key not in _CLEARANCE:
        _CLEARANCE.clear()
        _CLEARANCE[key] = distance_transform_edt(gt < 50) * RES
    return _CLEARANCE[key]


def path_band(shape, path, radius_cells):
    """(H, W) bool: cells within ``radius_cells`` of any cell of ``path`` ((M, 2) row, col)."""
    m = np.zeros(shape, bool)
    m[path[:, 0], path[:, 1]] = True
    return distance_transform_edt(~m) <= radius_cells


def change_band(gt, known, path, goal, rng, boxes, ahead_m=None):
    """Scenarios 'local' and 'band': 1–5 % of the cells within 1 m of the path change.

    'local' (``ahead_m`` = 4): the path's next 4 m only, what a depth camera sees; 'band'
    (``ahead_m`` None): the whole remaining path, so changes also land far from the robot — the
    worst case for a search rooted at the goal. The previous step's boxes vanish (cost
    decreases) and new boxes of 0.15–0.5 m appear on random cells of the band (cost increases)
    until the target count of cells has changed. Boxes go where the house has ≥ 1.2 m of
    clearance, so they clutter rooms without sealing doors, and not within 1 m of the robot
    or the goal.
    """
    if ahead_m is not None:
        steps = np.hypot(*np.diff(path, axis=0).T.astype(float)) * RES
        n = int(np.searchsorted(np.cumsum(steps), ahead_m)) + 1
        path = path[: max(2, n)]
    band = path_band(gt.shape, path, 1.0 / RES) & (clearance_m(gt) >= 1.2)
    # Not on the robot or the goal (a robot inside a box, or a boxed-in goal, is no replan).
    band &= ~disc(gt.shape, path[0], 1.0 / RES) & ~disc(gt.shape, goal, 1.0 / RES)
    frac = rng.uniform(0.01, 0.05)
    target = frac * band.sum()
    for b in boxes:
        known[b] = gt[b]
    boxes.clear()
    before = known.copy()
    cells = np.argwhere(band & (gt == 0))
    changed = 0
    while changed < target:
        r, c = cells[rng.integers(len(cells))]
        h, w = (int(v) for v in rng.integers(3, 11, size=2))
        box = (
            slice(max(0, r - h // 2), r - h // 2 + h),
            slice(max(0, c - w // 2), c - w // 2 + w),
        )
        known[box] = 100
        boxes.append(box)
        changed = int((known != before).sum())
    return frac


def change_reveal(gt, known, path, rng, boxes, step):
    """Scenario 'reveal': a disc of 1–5 % of the whole grid on the path 1.5 m ahead becomes
    known (unknown → free lowers costs, unknown → wall raises them); every 5th step a 0.5 m box
    appears on the path 1 m ahead and the previous one vanishes."""
    ahead = path[min(30, len(path) - 1)]
    frac = rng.uniform(0.01, 0.05)
    # Grow the disc until 1–5 % of the grid really changes (much of it may be known).
    radius = math.sqrt(frac * gt.size / math.pi)
    for _ in range(60):
        m = disc(gt.shape, ahead, radius)
        if int((m & (known != gt)).sum()) >= frac * gt.size:
            break
        radius *= 1.03
    known[m] = gt[m]
    if step % 5 == 4:
        for b in boxes:
            known[b] = gt[b]
        boxes.clear()
        b = path[min(20, len(path) - 1)]
        half = round(0.25 / RES)
        boxes.append((slice(b[0] - half, b[0] + half), slice(b[1] - half, b[1] + half)))
        known[boxes[-1]] = 100
    return frac


def run_house(seed, size, steps, cfg, rng, scenario):
    gt = house_grid(size, size, np.random.default_rng(seed), RES)
    gt_pen = Costmap(cfg, GridMap(gt, RES)).pen
    start, goal = pick_start_goal(gt_pen, rng, 0.6 * size)
    if scenario in ("local", "band"):
        known = gt.copy()
    else:
        known = np.full_like(gt, -1)
        m = disc(gt.shape, start, 3.0 / RES)
        known[m] = gt[m]
    costmap = Costmap(cfg, GridMap(known.copy(), RES))
    astar = AStar(size, size)
    astar.plan(costmap.pen, start, goal)  # compile outside the timings

    t = time.perf_counter()
    dstar = DStarLite(costmap.pen)
    dstar.set_goal(goal, start)
    res = dstar.plan()
    first_dstar = time.perf_counter() - t
    t = time.perf_counter()
    a_cost, _ = astar.plan(costmap.pen, start, goal)
    first_astar = time.perf_counter() - t
    assert abs(a_cost - res.cost) < 1e-6, (a_cost, res.cost)

    rows = []
    boxes = []
    robot = start
    path = res.path
    for step in range(steps):
        if len(path) < 40:
            break
        if res.status == "ok":
            robot = tuple(int(v) for v in path[10])
            path = path[10:]
            dstar.set_start(robot)
        before = known.copy()
        if scenario == "local":
            frac = change_band(gt, known, path, goal, rng, boxes, ahead_m=4.0)
        elif scenario == "band":
            frac = change_band(gt, known, path, goal, rng, boxes)
        else:
            frac = change_reveal(gt, known, path, rng, boxes, step)
        changed_occ = int((known != before).sum())
        t = time.perf_counter()
        rr, cc = costmap.update(GridMap(known.copy(), RES))
        t_cost = time.perf_counter() - t
        t = time.perf_counter()
        dstar.update_cells(rr, cc, costmap.pen[rr, cc])
        res = dstar.plan()
        t_d = time.perf_counter() - t
        t = time.perf_counter()
        a_cost, _ = astar.plan(costmap.pen, robot, goal)
        t_a = time.perf_counter() - t
        d_cost = res.cost if res.status == "ok" else math.inf
        assert (math.isinf(a_cost) and math.isinf(d_cost)) or abs(a_cost - d_cost) < 1e-6, (
            step, a_cost, d_cost)  # fmt: skip
        if res.status == "ok":
            path = res.path
        rows.append(
            dict(
                status=res.status,
                changed_cells=changed_occ,
                changed_fraction_of_grid=changed_occ / gt.size,
                target_fraction=frac,
                changed_pen_cells=len(rr),
                costmap_ms=t_cost * 1e3,
                dstar_ms=t_d * 1e3,
                astar_ms=t_a * 1e3,
                dstar_expansions=res.expansions,
                astar_expansions=astar.expansions,
            )
        )
    return dict(seed=seed, first_dstar_ms=first_dstar * 1e3, first_astar_ms=first_astar * 1e3,
                steps=rows)  # fmt: skip


def summarize(houses, size):
    steps = [s for h in houses for s in h["steps"]]
    d = np.array([s["dstar_ms"] for s in steps])
    a = np.array([s["astar_ms"] for s in steps])
    c = np.array([s["costmap_ms"] for s in steps])
    ch = np.array([s["changed_cells"] for s in steps])
    fd = np.array([h["first_dstar_ms"] for h in houses])
    fa = np.array([h["first_astar_ms"] for h in houses])
    return dict(
        grid=f"{size}x{size}",
        houses=len(houses),
        replans=len(steps),
        unreachable_replans=sum(s["status"] != "ok" for s in steps),
        first_plan_dstar_ms_median=float(np.median(fd)),
        first_plan_astar_ms_median=float(np.median(fa)),
        replan_dstar_ms_median=float(np.median(d)),
        replan_dstar_ms_p95=float(np.percentile(d, 95)),
        replan_astar_ms_median=float(np.median(a)),
        replan_astar_ms_p95=float(np.percentile(a, 95)),
        speedup_median=float(np.median(a) / np.median(d)),
        speedup_per_replan_median=float(np.median(a / d)),
        costmap_update_ms_median=float(np.median(c)),
        changed_cells_median=float(np.median(ch)),
        changed_cells_max=int(ch.max()),
        target_fraction_median=float(np.median([s["target_fraction"] for s in steps])),
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--houses", type=int, default=4)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--size", type=int, default=720)
    ap.add_argument("--quick", action="store_true", help="1 house, 10 steps, no report")
    args = ap.parse_args()
    if args.quick:
        args.houses, args.steps = 1, 10
    cfg = CostmapConfig()
    # Compile every kernel once on a small grid so no timing includes numba's JIT.
    for sc in SCENARIOS:
        run_house(99, 120, 3, cfg, np.random.default_rng(0), sc)
    results = {}
    for sc in SCENARIOS:
        rng = np.random.default_rng(2026)
        houses = [
            run_house(seed, args.size, args.steps, cfg, rng, sc) for seed in range(args.houses)
        ]
        results[sc] = dict(summary=summarize(houses, args.size), houses=houses)
        print(f"--- scenario {sc}")
        for k, v in results[sc]["summary"].items():
            print(f"{k:34s} {v:.3f}" if isinstance(v, float) else f"{k:34s} {v}")
    if args.quick:
        return
    sums = [results[sc]["summary"] for sc in SCENARIOS]
    load = os.getloadavg()

    def row(name, key, fmt):
        return f"| {name} | " + " | ".join(fmt.format(x[key]) for x in sums) + " |"

    md = "\n".join([
        f"## Navigation: D* Lite replans vs A* from scratch ({sums[0]['grid']})",
        "",
        f"`bench/bench_navigation.py`: {args.houses} synthetic houses at 0.05 m per scenario, the",
        "robot driving 0.5 m along its path between changes. Both planners are numba-compiled over",
        "typed arrays with the same indexed binary heap and graph, in the same run on the same",
        "costs; their path costs agree to 1e-6 at every replan. Load average at the end of the",
        f"run: {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1/5/15 min) on {os.cpu_count()} cores:",
        "other jobs share the machine, so compare the two planners rather than absolute times.",
        "",
        "- **local**: known map; each step 1–5 % of the cells within 1 m of the next 4 m of path",
        "  change (the previous boxes vanish, new 0.15–0.5 m boxes appear): a sensor's view.",
        "- **band**: the same, but over the cells within 1 m of the *whole* remaining path, so",
        "  changes also land far from the robot (near the goal, where D* Lite's search is rooted).",
        "- **reveal**: exploring; the robot starts knowing a 3 m disc, and each step a disc of",
        "  1–5 % of the *whole grid* on the path ahead is revealed (plus a box on the path every",
        "  5th step).",
        "",
        "| | " + " | ".join(SCENARIOS) + " |",
        "|---|" + "---|" * len(SCENARIOS),
        row("replans measured", "replans", "{}"),
        row("of which unreachable", "unreachable_replans", "{}"),
        row("cells changed per step, median", "changed_cells_median", "{:.0f}"),
        row("D* Lite first plan, median", "first_plan_dstar_ms_median", "{:.1f} ms"),
        row("A* first plan, median", "first_plan_astar_ms_median", "{:.1f} ms"),
        row("**D* Lite replan, median**", "replan_dstar_ms_median", "**{:.2f} ms**"),
        row("D* Lite replan, p95", "replan_dstar_ms_p95", "{:.1f} ms"),
        row("A* from scratch, median", "replan_astar_ms_median", "{:.1f} ms"),
        row("A* from scratch, p95", "replan_astar_ms_p95", "{:.1f} ms"),
        row("**speedup of the medians**", "speedup_median", "**{:.1f}×**"),
        row("median of per-replan speedups", "speedup_per_replan_median", "{:.1f}×"),
        row("local costmap update, median (not above)", "costmap_update_ms_median", "{:.1f} ms"),
    ])  # fmt: skip
    data = {"load_average": list(load), **results}
    write("navigation", data, md, "python bench/bench_navigation.py")


if __name__ == "__main__":
    main()
