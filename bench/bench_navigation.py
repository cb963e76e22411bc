"""Benchmark: incremental D* Lite replans vs from-scratch A* on a 720×720 exploration sequence.

A synthetic house (scanbot_navigation.core.synthetic) at 0.05 m is the ground truth; the robot
starts knowing only a 3 m disc around itself (the rest unknown, traversable at a cost). Each
step it drives 0.5 m along its path, then a disc of 1–5 % of the grid's cells centred on the
path 1.5 m ahead is revealed (unknown → free lowers costs, unknown → wall raises them), and every
5th step a 0.5 m box appears on the path 1 m ahead while the previous box disappears. After each
change the costmap is updated locally, D* Lite repairs its search, and A* plans from scratch on
the same costs from the same cell; both costs must agree to 1e-6.

    python bench/bench_navigation.py [--houses 4] [--steps 40] [--quick]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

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


def run_house(seed, size, steps, cfg, rng):
    gt = house_grid(size, size, np.random.default_rng(seed), RES)
    gt_pen = Costmap(cfg, GridMap(gt, RES)).pen
    start, goal = pick_start_goal(gt_pen, rng, 0.6 * size)
    known = np.full_like(gt, -1)
    m = disc(gt.shape, start, 3.0 / RES)
    known[m] = gt[m]
    # The start cell must be plannable from: reveal guarantees it is free in the ground truth.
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
    box = None
    robot = start
    for step in range(steps):
        if res.status != "ok" or len(res.path) < 40:
            break
        robot = tuple(int(v) for v in res.path[10])
        dstar.set_start(robot)
        ahead = res.path[min(30, len(res.path) - 1)]
        frac = rng.uniform(0.01, 0.05)
        before = known.copy()
        # Grow the disc until 1–5 % of the grid really changes (much of it may be known).
        radius = math.sqrt(frac * gt.size / math.pi)
        for _ in range(60):
            m = disc(gt.shape, ahead, radius)
            if int((m & (known != gt)).sum()) >= frac * gt.size:
                break
            radius *= 1.03
        known[m] = gt[m]
        if step % 5 == 4:
            if box is not None:
                known[box] = gt[box]
            b = res.path[min(20, len(res.path) - 1)]
            half = round(0.25 / RES)
            box = (slice(b[0] - half, b[0] + half), slice(b[1] - half, b[1] + half))
            known[box] = 100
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
        rows.append(
            dict(
                changed_cells=changed_occ,
                changed_fraction=changed_occ / gt.size,
                region_fraction=frac,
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
    rng = np.random.default_rng(2026)
    # Compile every kernel once on a small grid so no timing includes numba's JIT.
    run_house(99, 120, 3, cfg, np.random.default_rng(0))
    houses = [run_house(seed, args.size, args.steps, cfg, rng) for seed in range(args.houses)]
    steps = [s for h in houses for s in h["steps"]]
    d = np.array([s["dstar_ms"] for s in steps])
    a = np.array([s["astar_ms"] for s in steps])
    c = np.array([s["costmap_ms"] for s in steps])
    ch = np.array([s["changed_fraction"] for s in steps])
    fd = np.array([h["first_dstar_ms"] for h in houses])
    fa = np.array([h["first_astar_ms"] for h in houses])
    summary = dict(
        grid=f"{args.size}x{args.size}",
        houses=args.houses,
        replans=len(steps),
        first_plan_dstar_ms_median=float(np.median(fd)),
        first_plan_astar_ms_median=float(np.median(fa)),
        replan_dstar_ms_median=float(np.median(d)),
        replan_dstar_ms_p95=float(np.percentile(d, 95)),
        replan_astar_ms_median=float(np.median(a)),
        replan_astar_ms_p95=float(np.percentile(a, 95)),
        speedup_median=float(np.median(a) / np.median(d)),
        speedup_per_replan_median=float(np.median(a / d)),
        costmap_update_ms_median=float(np.median(c)),
        costmap_update_ms_p95=float(np.percentile(c, 95)),
        changed_cells_fraction_median=float(np.median(ch)),
        changed_cells_fraction_max=float(ch.max()),
    )
    for k, v in summary.items():
        print(f"{k:34s} {v:.3f}" if isinstance(v, float) else f"{k:34s} {v}")
    if args.quick:
        return
    md = f"""## Navigation: D* Lite replans vs A* from scratch ({summary["grid"]})

`bench/bench_navigation.py`: {args.houses} synthetic houses at 0.05 m, {len(steps)} replans while
exploring (each step: drive 0.5 m, reveal a disc of 1–5 % of the grid on the path ahead; every
5th step a box appears on the path and the previous one vanishes). Both planners are numba-compiled
over typed arrays with the same indexed binary heap and graph; their path costs agree to 1e-6.

| | D* Lite (incremental) | A* (from scratch) |
|---|---|---|
| first plan, median | {summary["first_plan_dstar_ms_median"]:.1f} ms | {summary["first_plan_astar_ms_median"]:.1f} ms |
| replan, median | **{summary["replan_dstar_ms_median"]:.2f} ms** | {summary["replan_astar_ms_median"]:.1f} ms |
| replan, p95 | {summary["replan_dstar_ms_p95"]:.2f} ms | {summary["replan_astar_ms_p95"]:.1f} ms |

Speedup of the median replan: **{summary["speedup_median"]:.1f}×** (median of per-replan ratios
{summary["speedup_per_replan_median"]:.1f}×). Occupancy cells changed per step: median
{100 * summary["changed_cells_fraction_median"]:.2f} %, max {100 * summary["changed_cells_fraction_max"]:.2f} % of the grid.
The local costmap update (not included above) takes {summary["costmap_update_ms_median"]:.1f} ms
median, {summary["costmap_update_ms_p95"]:.1f} ms p95.
"""
    write("navigation", dict(summary=summary, houses=houses), md,
          "python bench/bench_navigation.py")  # fmt: skip


if __name__ == "__main__":
    main()
