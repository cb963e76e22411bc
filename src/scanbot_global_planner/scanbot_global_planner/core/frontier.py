"""Frontier exploration (Yamauchi 1997) with the explore_lite cost, as a global policy.

Frontiers are free cells 8-adjacent to unknown cells, grouped by 8-connectivity. Each frontier
of at least ``min_frontier_size_m`` gets the explore_lite cost
``potential_scale · distance − gain_scale · size`` (both in metres; distance from the robot to
the frontier's nearest cell), and the cheapest one wins. The goal is the frontier cell nearest
its centroid among those at least ``goal_clearance_m`` from any known obstacle and connected to
the robot through cells farther than ``passage_clearance_m`` from known obstacles (unknown cells
included, as the navigator may cross them), so it is always a known free cell the navigator can
reach (a frontier hugging a wall, or one seen through a gap the robot cannot pass, would send it
to an unreachable goal); frontiers without such a cell are skipped — unless that leaves none,
when the connectivity check is dropped (``fallback_unconnected``). Frontiers near goals that already failed are
blacklisted, as in explore_lite; so are frontiers near goals this policy already chose: a
frontier that survives a visit is one the camera cannot resolve from there (unknown cells in
the blind zone at the robot's feet, under furniture), and choosing it again would loop.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from scanbot_common.core.grid import GridMap
from scanbot_common.core.policy_memory import float_rows
from scanbot_global_planner.core.interface import (
    GlobalObservation,
    RoiGoal,
    free_mask,
    near_failed,
)

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class FrontierConfig:
    """Parameters (explore_lite names; its defaults except the tuned ``potential_scale``)."""

    potential_scale: float = 12.0
    """Weight of the distance to the frontier (per metre). Tuned on validation seeds (small
    houses, realistic sensor; docs/results/frontier_tuning.md): 12 against explore_lite's 3
    raised the mean AUC of SC@5 from 0.710 to 0.732; only the ratio to ``gain_scale`` matters."""
    gain_scale: float = 1.0
    """Weight of the frontier size (per metre of frontier)."""
    min_frontier_size_m: float = 0.5
    """Frontiers shorter than this (cells × resolution) are ignored."""
    blacklist_radius_m: float = 0.5
    """A frontier whose goal is this close to a failed goal is skipped."""
    min_goal_distance_m: float = 0.3
    """Frontier goals closer than this to the robot are skipped (already there)."""
    revisit_radius_m: float = 0.75
    """Frontier goals this close to a goal chosen before are skipped (0 = no memory)."""
    goal_clearance_m: float = 0.4
    """The goal cell must be this far from known obstacles (more than the navigator's blocked
    radius: robot radius + safety margin + half a cell = 0.375 m by default)."""
    passage_clearance_m: float = 0.375
    """The goal must be connected to the robot through cells farther than this from known
    obstacles (the navigator's blocked radius); 0 = no connectivity check."""
    robot_search_radius_m: float = 0.5
    """When the robot's own cell is within ``passage_clearance_m`` of an obstacle, its component
    is that of the nearest clear cell within this radius (the navigator's escape radius)."""
    fallback_unconnected: bool = True
    """When the connectivity check rejects every frontier, choose among the frontiers without
    it (the navigator then tries, and a goal it cannot reach is blacklisted) instead of ending
    the scan: a passage the noisy map draws narrower than it is would otherwise end the mission
    (small/100001, frontier + greedy: ended after 6.9 m with MC 0.40)."""

    def __post_init__(self):
        for name in (
            "potential_scale",
            "gain_scale",
            "min_frontier_size_m",
            "blacklist_radius_m",
            "goal_clearance_m",
            "passage_clearance_m",
            "robot_search_radius_m",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be finite and ≥ 0, got {v}")


@dataclass(frozen=True)
class Frontier:
    cells: np.ndarray  # (K, 2) int (row, col)
    goal_cell: tuple[int, int]
    size_m: float
    distance_m: float
    cost: float


def frontier_cells(occ: np.ndarray) -> np.ndarray:
    """(H, W) bool: known-free cells with at least one unknown 8-neighbour."""
    unknown = occ < 0
    free = (occ >= 0) & (occ < 50)
    return free & ndimage.binary_dilation(unknown, structure=_EIGHT)


def robot_component(clear: np.ndarray, robot_rc, radius_cells: float) -> np.ndarray | None:
    """(H, W) bool: the 8-connected component of ``clear`` cells the robot is in (or the one of
    the nearest clear cell within ``radius_cells``); None when there is none."""
    H, W = clear.shape
    r0, c0 = int(robot_rc[0]), int(robot_rc[1])
    k = int(math.ceil(radius_cells))
    rr, cc = np.mgrid[max(0, r0 - k) : min(H, r0 + k + 1), max(0, c0 - k) : min(W, c0 + k + 1)]
    d2 = (rr - r0) ** 2 + (cc - c0) ** 2
    near = clear[rr, cc] & (d2 <= radius_cells**2)
    if not near.any():
        return None
    i = int(np.argmin(np.where(near, d2, np.iinfo(np.int64).max)))
    seed = (int(rr.flat[i]), int(cc.flat[i]))
    labels, _ = ndimage.label(clear, structure=_EIGHT)
    return labels == labels[seed]


def known_window(grid: GridMap, margin_m: float, include_rc=None) -> tuple[slice, slice] | None:
    """Row and column slices of the known cells' bounding box (and ``include_rc``, a cell to
    keep inside) grown by ``margin_m`` (clipped to the grid), or None when nothing is known.
    Outside it every cell is unknown, so a frontier search on the window equals the search on
    the whole grid once the margin exceeds the clearances it uses (a ring of clear unknown cells
    keeps every connection)."""
    known = grid.data >= 0
    rows = np.flatnonzero(known.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(known.any(axis=0))
    r0, r1, c0, c1 = rows[0], rows[-1], cols[0], cols[-1]
    if include_rc is not None:
        r0, r1 = min(r0, int(include_rc[0])), max(r1, int(include_rc[0]))
        c0, c1 = min(c0, int(include_rc[1])), max(c1, int(include_rc[1]))
    m = int(math.ceil(margin_m / grid.resolution_m)) + 2
    H, W = grid.data.shape
    return (slice(max(0, r0 - m), min(H, r1 + m + 1)),
            slice(max(0, c0 - m), min(W, c1 + m + 1)))  # fmt: skip


def window_grid(grid: GridMap, win: tuple[slice, slice]) -> GridMap:
    """The sub-grid of ``win`` (same resolution, origin moved)."""
    r0, c0 = win[0].start, win[1].start
    res = grid.resolution_m
    origin = (grid.origin_xy_m[0] + c0 * res, grid.origin_xy_m[1] + r0 * res)
    return GridMap(grid.data[win], res, origin)


def find_frontiers(
    obs: GlobalObservation, cfg: FrontierConfig, visited_xy=(), window: bool = True
) -> list[Frontier]:
    """Every frontier of the observation's grid with its explore_lite cost, cheapest first.

    Frontiers whose goal lies near a failed goal or near ``visited_xy`` are left out. With
    ``window`` the search runs on the known part of the grid only (:func:`known_window`: the
    same result for less work on a big map); cells are reported in the full grid."""
    full = obs.occupancy
    robot_full = full.world_to_cell(np.array(obs.pose_xy_yaw[:2]))[0]
    margin = cfg.passage_clearance_m + cfg.goal_clearance_m + full.resolution_m
    H, W = full.data.shape
    win = known_window(full, margin, robot_full) if window else (slice(0, H), slice(0, W))
    if win is None:
        return []
    grid = window_grid(full, win)
    r_off, c_off = win[0].start, win[1].start
    res = grid.resolution_m
    mask = frontier_cells(grid.data) & free_mask(grid)
    clearance_m = ndimage.distance_transform_edt(grid.data < 50) * res
    labels, n = ndimage.label(mask, structure=_EIGHT)
    if n == 0:
        return []
    robot_rc = robot_full - np.array([r_off, c_off])  # the full grid's cell: no rounding
    reachable = None
    if cfg.passage_clearance_m > 0 and grid.in_bounds(robot_rc[None])[0]:
        reachable = robot_component(clearance_m > cfg.passage_clearance_m, robot_rc,
                                    cfg.robot_search_radius_m / res)  # fmt: skip
    rows, cols = np.nonzero(labels)
    lab = labels[rows, cols] - 1
    order = np.argsort(lab, kind="stable")
    rows, cols, lab = rows[order], cols[order], lab[order]
    splits = np.flatnonzero(np.diff(lab)) + 1
    out = []
    for r, c in zip(np.split(rows, splits), np.split(cols, splits)):
        size_m = len(r) * res
        if size_m < cfg.min_frontier_size_m:
            continue
        d = np.hypot(r - robot_rc[0], c - robot_rc[1]) * res
        cr, cc = r.mean(), c.mean()
        ok = clearance_m[r, c] >= cfg.goal_clearance_m
        if reachable is not None:
            ok &= reachable[r, c]
        if not ok.any():
            continue
        k = int(np.argmin(np.where(ok, (r - cr) ** 2 + (c - cc) ** 2, np.inf)))
        goal = (int(r[k]), int(c[k]))
        goal_xy = full.cell_to_world(np.array([[goal[0] + r_off, goal[1] + c_off]]))[0]
        if near_failed(goal_xy, obs.failed_goals_xy, cfg.blacklist_radius_m):
            continue
        if cfg.revisit_radius_m > 0 and near_failed(goal_xy, visited_xy, cfg.revisit_radius_m):
            continue
        dist = float(d.min())
        if math.hypot(goal_xy[0] - obs.pose_xy_yaw[0], goal_xy[1] - obs.pose_xy_yaw[1]) < (
            cfg.min_goal_distance_m
        ):
            continue
        cost = cfg.potential_scale * dist - cfg.gain_scale * size_m
        cells = np.stack([r + r_off, c + c_off], axis=1)
        out.append(Frontier(cells, (goal[0] + r_off, goal[1] + c_off), size_m, dist, cost))
    # ties in cost keep the whole grid's label order (row-major by first cell) in both modes
    out.sort(key=lambda f: f.cost)
    return out


def find_frontiers_or_fallback(
    obs: GlobalObservation, cfg: FrontierConfig, visited_xy=()
) -> tuple[list[Frontier], bool]:
    """(frontiers, relaxed): :func:`find_frontiers`, and when the connectivity check leaves
    none (and ``cfg.fallback_unconnected``), the search without it (relaxed = True)."""
    frontiers = find_frontiers(obs, cfg, visited_xy)
    if not frontiers and cfg.fallback_unconnected and cfg.passage_clearance_m > 0:
        loose = dataclasses.replace(cfg, passage_clearance_m=0.0)
        frontiers = find_frontiers(obs, loose, visited_xy)
        return frontiers, bool(frontiers)
    return frontiers, False


class FrontierPolicy:
    """Global policy: the cheapest frontier (explore_lite cost); None when none is left."""

    name = "frontier"

    def __init__(self, cfg: FrontierConfig | None = None):
        self.cfg = cfg or FrontierConfig()
        self.visited: list[tuple[float, float]] = []

    def reset(self, seed: int) -> None:  # deterministic: only the memory is cleared
        del seed
        self.visited = []

    def memory(self) -> dict:
        """The state between decisions (the ROIs sent so far), JSON-able: what a respawned
        node restores (:mod:`scanbot_common.core.policy_memory`)."""
        return {"visited": [list(v) for v in self.visited]}

    def restore_memory(self, memory: dict) -> None:
        self.visited = float_rows(memory, "visited", 2)

    def select(self, obs: GlobalObservation) -> RoiGoal | None:
        frontiers, relaxed = find_frontiers_or_fallback(obs, self.cfg, tuple(self.visited))
        if not frontiers:
            return None
        best = frontiers[0]
        xy = obs.occupancy.cell_to_world(np.array([best.goal_cell]))[0]
        self.visited.append((float(xy[0]), float(xy[1])))
        return RoiGoal(
            (float(xy[0]), float(xy[1])),
            self.name,
            -best.cost,
            {
                "size_m": best.size_m,
                "distance_m": best.distance_m,
                "frontiers": len(frontiers),
                "unconnected_fallback": relaxed,
            },
        )
