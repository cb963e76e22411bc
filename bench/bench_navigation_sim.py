"""Navigation in the simulator, in-process (no DDS): random goals in generated houses per split.

For each split, houses from ``scanbot_sim_bridge.core.generator.generate(split, seed)``; the
navigator gets the ground-truth free-space grid as its map and the ground-truth pose, and drives
``SimWorld`` (diff-drive base with disc-footprint collisions) at the node's control rate. Goals:
random cells of ``ground_truth.reachable_grid`` (the robot's centre fits and the cell is
connected to the start) — each must end ``succeeded`` with no collision — and a few unreachable
ones (inside walls or object footprints), which must end ``unreachable``. The robot starts
each goal where the previous one left it.

    python bench/bench_navigation_sim.py [--houses 5] [--goals 10] [--unreachable 2]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from scanbot_common.core.transforms import matrix_to_se2
from scanbot_navigation.config import NavigatorConfig
from scanbot_navigation.core.navigator import Navigator
from scanbot_sim_bridge.config import WorldConfig
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.generator import generate
from scanbot_sim_bridge.core.scene import SPLITS
from scanbot_sim_bridge.core.world import SimWorld

SPLIT_NAMES = tuple(SPLITS)
FOV_RAD = math.radians(90.0)


def nav_config_for(world_cfg: WorldConfig) -> NavigatorConfig:
    """The navigator's defaults, with the robot radius of the simulated base."""
    cfg = NavigatorConfig()
    return replace(cfg, costmap=replace(cfg.costmap, robot_radius_m=world_cfg.robot.radius_m))


class FovReveal:
    """Map mode 'reveal': furniture starts missing from the map (its cells free) and appears as
    the robot sees it — ground-truth cells within ``range_m`` and ``fov_rad`` of the heading
    are copied into the map every ``every`` control steps (no occlusion: a crude sensor)."""

    def __init__(self, scene, range_m=2.5, fov_rad=FOV_RAD, every=5):
        self.truth = gt.free_space_grid(scene)
        walls = gt.obstacle_mask(scene) & ~self._objects(scene)
        data = self.truth.data.copy()
        data[(data == 100) & ~walls] = 0
        self.map = type(self.truth)(data, self.truth.resolution_m, self.truth.origin_xy_m)
        H, W = data.shape
        self.xy = self.truth.cell_to_world(np.argwhere(np.ones((H, W), bool))).reshape(H, W, 2)
        self.range_m, self.fov_rad, self.every, self.k = range_m, fov_rad, every, 0

    @staticmethod
    def _objects(scene):
        from scanbot_sim_bridge.core.ground_truth import _fill, grid_geometry

        origin, h, w = grid_geometry(scene)
        mask = np.zeros((h, w), bool)
        for o in scene.objects:
            b = o.bounds()
            _fill(mask, [(b[0], b[1], b[3], b[4])], origin, gt.GT_RESOLUTION_M)
        return mask

    def snapshot(self):
        return type(self.map)(self.map.data.copy(), self.map.resolution_m, self.map.origin_xy_m)

    def update(self, nav, x, y, yaw) -> None:
        self.k += 1
        if self.k % self.every:
            return
        res = self.truth.resolution_m
        r, c = self.truth.world_to_cell(np.array([[x, y]]))[0]
        k = int(self.range_m / res) + 2
        win = (slice(max(0, r - k), r + k + 1), slice(max(0, c - k), c + k + 1))
        xy = self.xy[win]
        dx, dy = xy[..., 0] - x, xy[..., 1] - y
        ang = np.abs((np.arctan2(dy, dx) - yaw + math.pi) % (2 * math.pi) - math.pi)
        seen = (np.hypot(dx, dy) <= self.range_m) & (ang <= self.fov_rad / 2)
        mdata, tdata = self.map.data[win], self.truth.data[win]
        new = seen & (mdata != tdata)
        if new.any():
            mdata[new] = tdata[new]
            nav.set_map(self.snapshot())


def drive_goal(
    world: SimWorld, nav: Navigator, gx, gy, source, max_time_s=600.0, sensor=None
) -> dict:
    """Drive one goal to its end; returns the result dict plus collisions and sim time."""
    period = 1.0 / nav.cfg.node.control_rate_hz
    substeps = max(1, round(period / world.dt_s))
    t0 = world.time_s
    d = nav.set_goal(gx, gy, None, "map", source, t0)
    if not d.accepted:
        return {"status": "rejected", "reason": d.reason, "sim_collisions": 0, "sim_time_s": 0.0}
    collisions = 0
    collided = False
    while world.time_s - t0 < max_time_s:
        x, y, yaw = matrix_to_se2(world.T_map_base)
        if sensor is not None:
            sensor.update(nav, x, y, yaw)
        out = nav.step(x, y, yaw, world.time_s, collided=collided)
        if out.results:
            r = out.results[-1].to_dict()
            r.update(sim_collisions=collisions, sim_time_s=round(world.time_s - t0, 2))
            return r
        collided = False
        for _ in range(substeps):
            s = world.step(out.command.linear_mps, out.command.angular_radps)
            collided |= s.collided
        collisions += int(collided)
    nav.cancel("bench time limit", world.time_s)
    return {"status": "timeout", "reason": "bench time limit", "sim_collisions": collisions,
            "sim_time_s": max_time_s}  # fmt: skip


def sample_goals(scene, radius_m, rng, n_reachable, n_unreachable):
    reach = gt.reachable_grid(scene, radius_m)
    free = gt.free_space_grid(scene)
    ok = np.argwhere(reach.data == 0)
    # Unreachable: inside a wall or an object's footprint (inside the building).
    bad_mask = (free.data == 100) & gt.interior_mask(scene)
    bad = np.argwhere(bad_mask)
    goals = [(tuple(reach.cell_to_world(ok[i][None])[0]), True)
             for i in rng.choice(len(ok), n_reachable, replace=False)]  # fmt: skip
    goals += [(tuple(reach.cell_to_world(bad[i][None])[0]), False)
              for i in rng.choice(len(bad), n_unreachable, replace=False)]  # fmt: skip
    order = rng.permutation(len(goals))
    return [goals[i] for i in order]


def evaluate(
    split: str, seeds, goals_per_house: int, unreachable_per_house: int, rng, map_mode="known"
) -> list:
    """``map_mode``: 'known' (the ground-truth grid) or 'reveal' (furniture appears when seen)."""
    world_cfg = WorldConfig()
    rows = []
    for seed in seeds:
        scene = generate(split, seed)
        world = SimWorld(scene, world_cfg)
        nav = Navigator(nav_config_for(world_cfg))
        sensor = FovReveal(scene) if map_mode == "reveal" else None
        nav.set_map(gt.free_space_grid(scene) if sensor is None else sensor.snapshot())
        goals = sample_goals(scene, world_cfg.robot.radius_m, rng, goals_per_house,
                             unreachable_per_house)  # fmt: skip
        for (gx, gy), reachable in goals:
            t = time.perf_counter()
            r = drive_goal(world, nav, float(gx), float(gy), "bench", sensor=sensor)
            r.update(split=split, seed=seed, reachable=reachable,
                     wall_s=round(time.perf_counter() - t, 3))  # fmt: skip
            r["ok"] = (r["status"] == "succeeded" and r["sim_collisions"] == 0) if reachable else (
                r["status"] == "unreachable")  # fmt: skip
            rows.append(r)
    return rows


def summarize(rows) -> dict:
    out = {}
    for split in [*SPLIT_NAMES, "all"]:
        sel = [r for r in rows if split == "all" or r["split"] == split]
        if not sel:
            continue
        reach = [r for r in sel if r["reachable"]]
        unreach = [r for r in sel if not r["reachable"]]
        out[split] = dict(
            reachable_goals=len(reach),
            reached=sum(r["ok"] for r in reach),
            success_rate=sum(r["ok"] for r in reach) / max(1, len(reach)),
            goals_with_collision=sum(r["sim_collisions"] > 0 for r in reach),
            unreachable_goals=len(unreach),
            reported_unreachable=sum(r["ok"] for r in unreach),
            mean_distance_m=float(np.mean([r.get("distance_m", 0.0) for r in reach])),
            mean_replans=float(np.mean([r.get("replans", 0) for r in reach])),
            failures=[
                {k: r.get(k) for k in ("seed", "status", "reason", "sim_collisions", "goal_xy")}
                for r in sel
                if not r["ok"]
            ],  # fmt: skip
        )
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--houses", type=int, default=5, help="houses per split")
    ap.add_argument("--goals", type=int, default=10, help="reachable goals per house")
    ap.add_argument("--unreachable", type=int, default=2, help="unreachable goals per house")
    ap.add_argument("--splits", default=",".join(SPLIT_NAMES))
    ap.add_argument("--maps", default="known,reveal", help="map modes: known, reveal")
    ap.add_argument("--no-report", action="store_true")
    args = ap.parse_args()
    t = time.perf_counter()
    summaries, all_rows = {}, {}
    for mode in args.maps.split(","):
        rng = np.random.default_rng(2026)
        rows = []
        for split in args.splits.split(","):
            rows += evaluate(split, range(args.houses), args.goals, args.unreachable, rng, mode)
        summaries[mode], all_rows[mode] = summarize(rows), rows
        for split, s in summaries[mode].items():
            print(f"{mode:6s} {split:8s} reached {s['reached']}/{s['reachable_goals']} "
                  f"({100 * s['success_rate']:.1f} %), collisions in {s['goals_with_collision']}, "
                  f"unreachable reported {s['reported_unreachable']}/{s['unreachable_goals']}, "
                  f"mean replans {s['mean_replans']:.2f}")  # fmt: skip
            for f in s["failures"][:10]:
                print("   ", f)
    wall = time.perf_counter() - t
    if args.no_report:
        return
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _report import write

    lines = [
        "## Navigation in the simulator (in-process)",
        "",
        f"`bench/bench_navigation_sim.py`: per split {args.houses} generated houses × "
        f"{args.goals} random reachable goals (cells of `ground_truth.reachable_grid` for the "
        f"base's 0.3 m radius) plus {args.unreachable} unreachable ones per house (inside walls "
        "or object footprints); ground-truth pose, SimWorld diff-drive base with footprint "
        "collisions, navigator at 10 Hz, the robot starting each goal where the last one ended. "
        "A reachable goal counts only if it ends `succeeded` with no collision; an unreachable "
        f"one only if it ends `unreachable`. {wall:.0f} s wall time for all modes.",
        "",
        "- **known**: the navigator's map is the ground-truth free-space grid.",
        "- **reveal**: furniture is missing from the map until seen (ground truth within 2.5 m "
        "and ±45° of the heading copied in every 0.5 s, no occlusion), so paths are repaired "
        "incrementally as it appears.",
        "",
        "| map | split | reached without collision | goals with a collision | unreachable "
        "reported as unreachable | mean distance | mean replans |",
        "|---|---|---|---|---|---|---|",
    ]
    for mode, summary in summaries.items():
        for split, s in summary.items():
            lines.append(
                f"| {mode} | {split} | {s['reached']}/{s['reachable_goals']} "
                f"({100 * s['success_rate']:.1f} %) | {s['goals_with_collision']} | "
                f"{s['reported_unreachable']}/{s['unreachable_goals']} | "
                f"{s['mean_distance_m']:.1f} m | {s['mean_replans']:.2f} |"
            )
    write("navigation_sim", dict(summary=summaries, goals=all_rows), "\n".join(lines),
          "python bench/bench_navigation_sim.py")  # fmt: skip


if __name__ == "__main__":
    main()
