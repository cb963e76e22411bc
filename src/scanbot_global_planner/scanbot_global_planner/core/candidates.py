"""The candidate goals a ranking policy chooses among, each a valid goal.

Three kinds (learning.md: margins come from choosing among candidates, not from regressing a
goal):

- **Frontiers**: the tuned frontier baseline's own (:func:`.frontier.find_frontiers` with its
  config: goal clearance, connectivity, blacklists, revisit memory, and the same fallback to
  unconnected frontiers when none is connected), cheapest explore_lite cost first, up to
  ``max_frontiers``. The frontier policy is the ranking policy that always picks candidate 0.
- **Quality viewpoints**: for an object of the quality map (a cluster of semantic cells) and a
  45° sector whose best quality is below ``quality_target``, a reachable cell 1.5 m out in that
  direction (:func:`quality_viewpoints`), up to ``max_quality``.
- **Coverage viewpoints**: known free cells the robot can reach (the frontier goals' clearance
  and connectivity rules) that lie at least ``coverage_away_m`` from the recent trajectory
  (the quality map's trajectory channel), spread by farthest-point sampling from the robot, up
  to ``max_coverage``. Exploration ends when frontiers run out — in the fast environment on
  small training house 3 frontier stopped after 45 m at a seen-surface share of 0.835, where
  every lattice view together sees 0.889; what is left is where the rest of the budget can buy
  surface coverage.

Per candidate, :data:`FEATURES` scalars (metres scaled by ``scale_m``) describe it relative to
the robot; the network adds what the maps show around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse.csgraph import dijkstra

from scanbot_global_planner.core.frontier import (
    FrontierConfig,
    find_frontiers_or_fallback,
    known_window,
    robot_component,
    window_grid,
)
from scanbot_global_planner.core.interface import GlobalObservation

FEATURES = (
    "dx",  # goal − robot along map x, / scale_m
    "dy",
    "goal_distance",  # straight-line distance robot → goal, / scale_m
    "frontier_distance",  # robot → nearest cell of the frontier, / scale_m
    "frontier_size",  # frontier length, / scale_m
    "rank",  # explore_lite cost rank / max_candidates
    "relative_cost",  # (cost − cheapest cost) / (|cheapest| + 1)
    "unconnected",  # 1 when only the fallback without the connectivity check found it
    "heading_cos",  # cos/sin of the goal bearing relative to the robot's heading
    "heading_sin",
    "quality",  # 1 for a quality viewpoint
    "coverage",  # 1 for a coverage viewpoint
    "deficit",  # quality viewpoint: log1p(cluster cells × (target − best quality))
    "trajectory_distance",  # distance to the recent trajectory, / scale_m (capped at 1)
    "frontiers_left",  # number of frontier candidates / max_frontiers
)

#: Appended to :data:`FEATURES` when ``CandidateConfig.gain_features``: what a classical
#: next-best-view planner ranks by (:func:`gain_features`).
GAIN_FEATURES = (
    "path_distance",  # shortest path robot → goal (not through obstacles), / scale_m (≤ 3; 3 = none)
    "visible_unknown",  # unknown area visible from the goal within gain_range_m, / (π range²)
    "unknown_rate",  # log1p(visible unknown m² / (path m + 1 m)) / 4
)


def feature_names(cfg: CandidateConfig) -> tuple[str, ...]:
    """The per-candidate feature columns of ``cfg``."""
    return FEATURES + (GAIN_FEATURES if cfg.gain_features else ())


@dataclass(frozen=True)
class CandidateConfig:
    max_frontiers: int = 8
    """The cheapest this many frontiers are candidates (the rest are not offered)."""
    max_quality: int = 4
    """Quality viewpoints offered (0 = none): object sectors seen below ``quality_target``."""
    quality_target: float = 0.5
    quality_distance_m: float = 1.5
    """Preferred viewpoint distance from the object (the quality map's best distance)."""
    quality_min_cells: int = 2
    """Objects (semantic clusters) smaller than this many quality-map cells are ignored."""
    quality_spread_m: float = 1.0
    max_coverage: int = 4
    """Coverage viewpoints offered (0 = none)."""
    coverage_spacing_m: float = 0.75
    """Coverage viewpoints are drawn from known free cells on this lattice."""
    coverage_away_m: float = 1.5
    """... at least this far from the recent trajectory (trajectory channel > 0)."""
    coverage_min_spread_m: float = 1.0
    """Farthest-point sampling stops when the next viewpoint would be closer than this."""
    scale_m: float = 10.0
    """Metres → features."""
    gain_features: bool = False
    """Append :data:`GAIN_FEATURES` (path length on the known map, visible unknown area)."""
    gain_range_m: float = 4.0
    """Range of the visible-unknown rays (the depth camera's useful range)."""
    gain_rays: int = 90
    """Rays per goal (2D, all around) for the visible unknown area."""
    frontier: FrontierConfig = field(default_factory=FrontierConfig)

    def __post_init__(self):
        counts = (self.max_frontiers, self.max_quality, self.max_coverage)
        if min(counts) < 0 or self.max_candidates < 1 or self.quality_min_cells < 1:
            raise ValueError("candidate counts ≥ 0, at least one candidate, quality_min_cells ≥ 1")
        if not 0 < self.quality_target <= 1:
            raise ValueError(f"quality_target: in (0, 1], got {self.quality_target}")
        if self.gain_rays < 4:
            raise ValueError(f"gain_rays: ≥ 4, got {self.gain_rays}")
        for name in ("coverage_spacing_m", "scale_m", "quality_distance_m", "gain_range_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be > 0, got {v}")
        for name in ("coverage_away_m", "coverage_min_spread_m", "quality_spread_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be ≥ 0, got {v}")

    @property
    def max_candidates(self) -> int:
        return self.max_frontiers + self.max_quality + self.max_coverage


@dataclass(frozen=True)
class Candidates:
    xy: np.ndarray
    """(K, 2) float64 goal positions in the map frame (rows past ``count`` are zero)."""
    features: np.ndarray
    """(K, len(feature_names(cfg))) float32."""
    mask: np.ndarray
    """(K,) bool: valid rows."""
    info: tuple[dict, ...]
    """(K,) per row: its kind and what it was chosen from ({} for padding)."""

    @property
    def count(self) -> int:
        return int(self.mask.sum())


def _trajectory_mask(obs: GlobalObservation, grid) -> np.ndarray | None:
    """(H, W) bool on the occupancy grid: cells of the recent trajectory, or None when the
    observation carries no quality map."""
    q = obs.quality_map
    if q is None or "trajectory" not in obs.channel_names:
        return None
    traj = q[obs.channel_names.index("trajectory")] > 0
    cell = obs.quality_cell_m or grid.resolution_m
    origin = obs.quality_origin_xy_m or grid.origin_xy_m
    rc = np.argwhere(traj)
    out = np.zeros(grid.data.shape, bool)
    if len(rc) == 0:
        return out
    xy = np.column_stack(
        [origin[0] + (rc[:, 1] + 0.5) * cell, origin[1] + (rc[:, 0] + 0.5) * cell]
    )
    g = grid.world_to_cell(xy)
    ok = grid.in_bounds(g)
    out[g[ok, 0], g[ok, 1]] = True
    return out


@dataclass(frozen=True)
class _Goals:
    """Known free cells a frontier goal could be (clearance, connectivity), on the known
    window of the grid: ``ok`` (h, w) bool, ``away`` (h, w) metres to the recent trajectory
    (inf without one), ``grid`` the window's GridMap, ``off`` its (row, col) offset."""

    ok: np.ndarray
    away: np.ndarray
    grid: object
    off: tuple[int, int]
    passable: np.ndarray
    """(h, w) bool: cells with passage clearance (unknown ones too, as the navigator plans
    through them), the robot's component of them (all of them when the robot is in none)."""

    def cell(self, xy) -> tuple[int, int] | None:
        rc = self.grid.world_to_cell(np.asarray(xy, dtype=np.float64).reshape(1, 2))
        if not self.grid.in_bounds(rc)[0]:
            return None
        return int(rc[0, 0]), int(rc[0, 1])


def _goal_cells(obs: GlobalObservation, cfg: CandidateConfig) -> _Goals | None:
    fcfg = cfg.frontier
    full = obs.occupancy
    res = full.resolution_m
    robot_full = full.world_to_cell(np.array(obs.pose_xy_yaw[:2]))[0]
    margin = fcfg.passage_clearance_m + fcfg.goal_clearance_m + res
    win = known_window(full, margin, robot_full)
    if win is None:
        return None
    grid = window_grid(full, win)
    off = (win[0].start, win[1].start)
    free = (grid.data >= 0) & (grid.data < 50)
    clearance = ndimage.distance_transform_edt(grid.data < 50) * res
    ok = free & (clearance >= fcfg.goal_clearance_m)
    robot_rc = robot_full - np.array(off)
    passable = clearance > fcfg.passage_clearance_m
    if fcfg.passage_clearance_m > 0 and grid.in_bounds(robot_rc[None])[0]:
        comp = robot_component(clearance > fcfg.passage_clearance_m, robot_rc,
                               fcfg.robot_search_radius_m / res)  # fmt: skip
        if comp is not None:
            ok &= comp
            passable &= comp
    traj = _trajectory_mask(obs, grid)
    if traj is not None and traj.any():
        away = ndimage.distance_transform_edt(~traj) * res
    else:
        away = np.full(grid.data.shape, np.inf)
    return _Goals(ok, away, grid, off, passable)


def _keep_clear_of(xy: np.ndarray, obs: GlobalObservation, cfg: CandidateConfig, visited_xy):
    keep = np.ones(len(xy), bool)
    for v in visited_xy:
        keep &= np.hypot(xy[:, 0] - v[0], xy[:, 1] - v[1]) >= cfg.frontier.revisit_radius_m
    for f in obs.failed_goals_xy:
        keep &= np.hypot(xy[:, 0] - f[0], xy[:, 1] - f[1]) >= cfg.frontier.blacklist_radius_m
    return keep


def coverage_viewpoints(
    obs: GlobalObservation, cfg: CandidateConfig, visited_xy=(), goals: _Goals | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """((M, 2) viewpoints in the map frame, (M,) their distance to the recent trajectory in
    metres, inf without a trajectory channel), farthest-point order from the robot."""
    goals = goals or _goal_cells(obs, cfg)
    if cfg.max_coverage == 0 or goals is None:
        return np.zeros((0, 2)), np.zeros(0)
    grid, res = goals.grid, goals.grid.resolution_m
    step = max(1, int(round(cfg.coverage_spacing_m / res)))
    ok = goals.ok & (goals.away >= cfg.coverage_away_m)
    lattice = np.zeros_like(ok)
    # a lattice fixed in the full grid, so it does not move with the window
    lattice[(-goals.off[0]) % step :: step, (-goals.off[1]) % step :: step] = True
    rc = np.argwhere(ok & lattice)
    if len(rc) == 0:
        return np.zeros((0, 2)), np.zeros(0)
    xy = grid.cell_to_world(rc)
    keep = _keep_clear_of(xy, obs, cfg, visited_xy)
    xy, rc = xy[keep], rc[keep]
    if len(xy) == 0:
        return np.zeros((0, 2)), np.zeros(0)
    # farthest-point sampling, seeded by the robot position
    d = np.hypot(xy[:, 0] - obs.pose_xy_yaw[0], xy[:, 1] - obs.pose_xy_yaw[1])
    chosen = []
    for _ in range(cfg.max_coverage):
        k = int(np.argmax(d))
        if d[k] < cfg.coverage_min_spread_m:
            break
        chosen.append(k)
        d = np.minimum(d, np.hypot(xy[:, 0] - xy[k, 0], xy[:, 1] - xy[k, 1]))
    chosen = np.asarray(chosen, dtype=np.int64)
    return xy[chosen], goals.away[rc[chosen, 0], rc[chosen, 1]]


def quality_viewpoints(
    obs: GlobalObservation, cfg: CandidateConfig, visited_xy=(), goals: _Goals | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """((M, 2) viewpoints, (M,) deficits): for each object seen in the quality map (a cluster
    of semantic cells) and each direction sector whose best quality over the cluster is below
    ``quality_target``, the reachable goal cell at ``best_distance`` (else 1 or 2 m) from the
    cluster centre in that direction; deficit = cluster cells × (target − best quality).
    Highest deficit first, ``quality_spread_m`` apart."""
    q = obs.quality_map
    names = obs.channel_names
    none = np.zeros((0, 2)), np.zeros(0)
    if cfg.max_quality == 0 or q is None or not names:
        return none
    goals = goals or _goal_cells(obs, cfg)
    if goals is None:
        return none
    scale = 255.0 if q.dtype == np.uint8 else 1.0
    sem = np.zeros(q.shape[1:], bool)
    for i, n in enumerate(names):
        if n.startswith("semantic_"):
            sem |= q[i] > 0
    bins = [i for i, n in enumerate(names) if n.startswith("quality_")]
    if not sem.any() or not bins:
        return none
    cell = obs.quality_cell_m or obs.occupancy.resolution_m
    origin = obs.quality_origin_xy_m or obs.occupancy.origin_xy_m
    labels, n = ndimage.label(sem, structure=np.ones((3, 3), bool))
    idx = np.arange(1, n + 1)
    size = ndimage.sum_labels(sem, labels, idx)
    cr = ndimage.mean(np.arange(sem.shape[0])[:, None] * np.ones(sem.shape[1]), labels, idx)
    cc = ndimage.mean(np.ones(sem.shape[0])[:, None] * np.arange(sem.shape[1]), labels, idx)
    best = np.stack([ndimage.maximum(q[b].astype(np.float32) / scale, labels, idx) for b in bins])
    out_xy, out_def = [], []
    nb = len(bins)
    for j in range(n):
        if size[j] < cfg.quality_min_cells:
            continue
        cx = origin[0] + (cc[j] + 0.5) * cell
        cy = origin[1] + (cr[j] + 0.5) * cell
        for b in range(nb):
            deficit = cfg.quality_target - float(best[b, j])
            if deficit <= 0:
                continue
            theta = 2 * math.pi * b / nb  # bin b: the direction point → scanner
            for r in (cfg.quality_distance_m, 1.0, 2.0):
                xy = (cx + r * math.cos(theta), cy + r * math.sin(theta))
                rc = goals.cell(xy)
                if rc is not None and goals.ok[rc]:
                    out_xy.append(goals.grid.cell_to_world(np.array([rc]))[0])
                    out_def.append(size[j] * deficit)
                    break
    if not out_xy:
        return none
    xy, deficit = np.asarray(out_xy), np.asarray(out_def)
    keep = _keep_clear_of(xy, obs, cfg, visited_xy)
    xy, deficit = xy[keep], deficit[keep]
    chosen = []
    for k in np.argsort(-deficit, kind="stable"):
        if len(chosen) == cfg.max_quality:
            break
        if all(math.dist(xy[k], xy[c]) >= cfg.quality_spread_m for c in chosen):
            chosen.append(int(k))
    chosen = np.asarray(chosen, dtype=np.int64)
    return xy[chosen], deficit[chosen]


#: Path lengths (:func:`path_lengths`) are searched on cells of about this size.
PATH_CELL_M = 0.1


def path_lengths(goals: _Goals, start_xy, xy: np.ndarray) -> np.ndarray:
    """(M,) shortest 8-connected path lengths (m) over ``goals.passable`` from the cell nearest
    ``start_xy`` to the cells nearest each of ``xy`` (M, 2), searched on cells pooled to about
    :data:`PATH_CELL_M` (a pooled cell is passable when any of its cells is); inf where no
    path connects them (a goal more than two pooled cells from any passable one)."""
    grid = goals.grid
    p = max(1, int(round(PATH_CELL_M / grid.resolution_m)))
    step = p * grid.resolution_m
    H, W = goals.passable.shape
    Hp, Wp = -(-H // p), -(-W // p)
    pad = np.zeros((Hp * p, Wp * p), bool)
    pad[:H, :W] = goals.passable
    pooled = pad.reshape(Hp, p, Wp, p).any(axis=(1, 3))
    out = np.full(len(xy), np.inf)
    if len(xy) == 0 or not pooled.any():
        return out
    gap, near = ndimage.distance_transform_edt(~pooled, return_indices=True)

    def nodes(points) -> tuple[np.ndarray, np.ndarray]:
        """The nearest passable pooled cell of each point, and whether it is within two
        pooled cells of the point's (farther, the point is not in the robot's component)."""
        rc = grid.world_to_cell(np.asarray(points, dtype=np.float64).reshape(-1, 2)) // p
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < Hp) & (rc[:, 1] >= 0) & (rc[:, 1] < Wp)
        r = np.clip(rc[:, 0], 0, Hp - 1)
        c = np.clip(rc[:, 1], 0, Wp - 1)
        return near[0][r, c] * Wp + near[1][r, c], inside & (gap[r, c] <= 2.0)

    ids = np.arange(Hp * Wp).reshape(Hp, Wp)
    src, dst, w = [], [], []
    for dr, dc, length in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2))):
        ca = slice(0, Wp - dc) if dc >= 0 else slice(-dc, Wp)  # this cell's columns
        cb = slice(dc, Wp) if dc >= 0 else slice(0, Wp + dc)  # its neighbour's
        ra, rb = slice(0, Hp - dr), slice(dr, Hp)
        both = pooled[ra, ca] & pooled[rb, cb]
        src.append(ids[ra, ca][both])
        dst.append(ids[rb, cb][both])
        w.append(np.full(int(both.sum()), length * step))
    n = Hp * Wp
    graph = sparse.coo_matrix((np.concatenate(w), (np.concatenate(src), np.concatenate(dst))),
                              shape=(n, n)).tocsr()  # fmt: skip
    start, _ = nodes([start_xy])
    dist = dijkstra(graph, directed=False, indices=int(start[0]))
    goal, near_enough = nodes(xy)
    return np.where(near_enough, dist[goal], np.inf)


def visible_unknown(grid, xy: np.ndarray, range_m: float, rays: int) -> np.ndarray:
    """(M,) unknown area (m²) visible from each of ``xy`` (M, 2) on the occupancy grid: ``rays``
    2D rays all around, each sample of a ray before its first occupied cell (≥ 50) and within
    ``range_m`` counted when unknown (< 0), weighted by the area of the ring sector it stands
    for (so far samples count as much as the area they cover)."""
    res = grid.resolution_m
    data = grid.data
    H, W = data.shape
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) == 0:
        return np.zeros(0)
    steps = np.arange(1, max(1, int(range_m / res)) + 1)
    ang = np.linspace(0.0, 2 * math.pi, rays, endpoint=False)
    rc0 = grid.world_to_cell(xy)
    rr = np.rint(rc0[:, 0, None, None] + np.sin(ang)[None, :, None] * steps).astype(np.int64)
    cc = np.rint(rc0[:, 1, None, None] + np.cos(ang)[None, :, None] * steps).astype(np.int64)
    inb = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
    v = np.full(rr.shape, -1, np.int16)
    v[inb] = data[rr[inb], cc[inb]]
    blocked = np.cumsum(v >= 50, axis=2) > 0
    unknown = (v < 0) & ~blocked & inb
    weight = 2 * math.pi * steps * res * res / rays  # the ring sector of each sample
    return (unknown * weight).sum(axis=(1, 2))


def gain_features(
    obs: GlobalObservation, cfg: CandidateConfig, goals: _Goals | None, xy: np.ndarray
) -> np.ndarray:
    """(M, len(GAIN_FEATURES)) for goals ``xy`` (M, 2)."""
    if goals is not None:
        path = path_lengths(goals, obs.pose_xy_yaw[:2], xy)
    else:
        path = np.full(len(xy), np.inf)
    vis = visible_unknown(obs.occupancy, xy, cfg.gain_range_m, cfg.gain_rays)
    reach = np.isfinite(path)
    rate = np.where(reach, np.log1p(vis / (np.where(reach, path, 0.0) + 1.0)) / 4.0, 0.0)
    return np.column_stack([np.minimum(path / cfg.scale_m, 3.0),
                            vis / (math.pi * cfg.gain_range_m**2), rate]).astype(np.float32)  # fmt: skip


def find_candidates(obs: GlobalObservation, cfg: CandidateConfig, visited_xy=()) -> Candidates:
    """The candidate goals of one decision (padded to ``cfg.max_candidates``): frontiers
    (cheapest first) in rows 0.., quality viewpoints from row ``max_frontiers``, coverage
    viewpoints from row ``max_frontiers + max_quality``."""
    fcfg = cfg.frontier
    visited = tuple(visited_xy)
    frontiers, relaxed = ([], False)
    if cfg.max_frontiers:
        frontiers, relaxed = find_frontiers_or_fallback(obs, fcfg, visited)
    frontiers = frontiers[: cfg.max_frontiers]
    goals = _goal_cells(obs, cfg)
    qual_xy, qual_def = quality_viewpoints(obs, cfg, visited, goals)
    cov_xy, cov_away = coverage_viewpoints(obs, cfg, visited, goals)
    K, F = cfg.max_candidates, len(feature_names(cfg))
    xy = np.zeros((K, 2))
    feats = np.zeros((K, F), np.float32)
    mask = np.zeros(K, bool)
    info: list[dict] = [{} for _ in range(K)]
    x, y, yaw = obs.pose_xy_yaw
    s = cfg.scale_m
    cheapest = frontiers[0].cost if frontiers else 0.0
    n_front = len(frontiers) / max(cfg.max_frontiers, 1)

    def away_at(gx, gy) -> float:
        if goals is None:
            return 1.0
        rc = goals.cell((gx, gy))
        a = goals.away[rc] if rc is not None else np.inf
        return min(1.0, float(a) / s) if math.isfinite(a) else 1.0

    def row(k, gx, gy, near_m, size, rank, rel, kind, deficit):
        dx, dy = gx - x, gy - y
        bearing = math.atan2(dy, dx) - yaw
        xy[k] = (gx, gy)
        mask[k] = True
        feats[k, : len(FEATURES)] = (dx / s, dy / s, math.hypot(dx, dy) / s,
                    (math.hypot(dx, dy) if near_m is None else near_m) / s, size / s, rank / K,
                    rel, float(relaxed and kind == 0), math.cos(bearing), math.sin(bearing),
                    float(kind == 1), float(kind == 2), deficit, away_at(gx, gy),
                    n_front)  # fmt: skip

    grid = obs.occupancy
    for k, f in enumerate(frontiers):
        gx, gy = grid.cell_to_world(np.array([f.goal_cell]))[0]
        row(k, gx, gy, f.distance_m, f.size_m, k, (f.cost - cheapest) / (abs(cheapest) + 1.0),
            0, 0.0)  # fmt: skip
        info[k] = {"kind": "frontier", "size_m": f.size_m, "distance_m": f.distance_m,
                   "cost": f.cost}  # fmt: skip
    for j, (p, dfc) in enumerate(zip(qual_xy, qual_def, strict=True)):
        k = cfg.max_frontiers + j
        row(k, float(p[0]), float(p[1]), None, 0.0, j, 0.0, 1, math.log1p(float(dfc)))
        info[k] = {"kind": "quality", "deficit": float(dfc)}
    for j, (p, a) in enumerate(zip(cov_xy, cov_away, strict=True)):
        k = cfg.max_frontiers + cfg.max_quality + j
        row(k, float(p[0]), float(p[1]), None, 0.0, j, 0.0, 2, 0.0)
        info[k] = {"kind": "coverage", "trajectory_distance_m": float(a)}
    if cfg.gain_features and mask.any():
        feats[mask, len(FEATURES) :] = gain_features(obs, cfg, goals, xy[mask])
    return Candidates(xy, feats, mask, tuple(info))
