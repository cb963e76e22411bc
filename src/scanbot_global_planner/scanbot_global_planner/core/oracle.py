"""The oracle tour: with the ground truth known, a viewpoint set covering the GT surface and a
short tour through it — the distance an online method could at best approach.

1. Candidates: robot-reachable cells (GT, for the robot radius) on a ``spacing_m`` lattice.
2. Coverage: from each candidate, a 360° panorama (``n_views`` renders of the scene's exact ray
   caster at the camera height) marks the GT surface samples it sees within ``max_range_m``
   (a sample counts when a depth return lands within ``match_m`` of it).
3. Viewpoints: greedy weighted set cover (sample area weights) until the covered area reaches
   ``target_fraction`` of what all candidates together can see, or a viewpoint adds less than
   ``min_gain_fraction``.
4. Tour: geodesic (8-connected grid) distances between the start and the viewpoints, a
   nearest-neighbour tour improved by 2-opt (open path from the start).

It is a heuristic (set cover and TSP are NP-hard), so it is an approximate lower bound: a
tight reference, not a proof. The policy returns the tour's viewpoints in order; the runner
looks around (360°) at each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_common.core.transforms import se2_to_matrix
from scanbot_global_planner.core.interface import GlobalObservation, RoiGoal

# optical frame (x right, y down, z forward) in base_link (x forward, y left, z up)
_R_BASE_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class OracleConfig:
    spacing_m: float = 0.75
    n_views: int = 4
    view_px: int = 64
    camera_height_m: float = 1.25
    max_range_m: float = 3.0
    match_m: float = 0.05
    target_fraction: float = 0.97
    min_gain_fraction: float = 0.002
    robot_radius_m: float = 0.3

    def __post_init__(self):
        if not (self.spacing_m > 0 and self.max_range_m > 0 and self.match_m > 0):
            raise ValueError("spacing_m, max_range_m and match_m must be positive")
        if self.n_views < 3 or self.view_px < 8:
            raise ValueError("n_views ≥ 3 and view_px ≥ 8 (a full panorama)")
        if not 0 < self.target_fraction <= 1:
            raise ValueError(f"target_fraction: must be in (0, 1], got {self.target_fraction}")


def panorama_poses(x: float, y: float, cfg: OracleConfig) -> np.ndarray:
    """(n_views, 4, 4) T_world_camera of a level panorama at (x, y, camera height)."""
    poses = []
    for k in range(cfg.n_views):
        T = se2_to_matrix(x, y, 2 * math.pi * k / cfg.n_views)
        C = np.eye(4)
        C[:3, :3] = _R_BASE_OPTICAL
        C[2, 3] = cfg.camera_height_m
        poses.append(T @ C)
    return np.stack(poses)


def coverage_sets(caster, candidates_xy, samples_xyz, cfg: OracleConfig) -> list[np.ndarray]:
    """Indices of the GT samples each candidate's panorama sees."""
    hfov = 360.0 / cfg.n_views * 1.05  # a little overlap so no column falls between views
    intr = CameraIntrinsics.from_fov(cfg.view_px, cfg.view_px, hfov)
    rays = intr.rays().reshape(-1, 3)
    tree = cKDTree(samples_xyz)
    out = []
    for x, y in candidates_xy:
        poses = panorama_poses(x, y, cfg)
        depth, _ = caster.render(poses, intr, 0.05, cfg.max_range_m)
        hit_sets = []
        for T, d in zip(poses, depth, strict=True):
            d = d.reshape(-1)
            ok = np.isfinite(d)
            pts = (rays[ok] * d[ok, None]) @ T[:3, :3].T + T[:3, 3]
            near = tree.query_ball_point(pts, cfg.match_m)
            hit_sets.append(np.fromiter((i for lst in near for i in lst), dtype=np.int64))
        out.append(np.unique(np.concatenate(hit_sets)) if hit_sets else np.zeros(0, np.int64))
    return out


def greedy_cover(sets: list[np.ndarray], weights: np.ndarray, cfg: OracleConfig) -> list[int]:
    """Weighted greedy set cover; returns the chosen candidate indices in pick order."""
    reachable = np.zeros(len(weights), bool)
    for s in sets:
        reachable[s] = True
    total = float(weights[reachable].sum())
    covered = np.zeros(len(weights), bool)
    chosen: list[int] = []
    got = 0.0
    while total > 0 and got < cfg.target_fraction * total:
        gains = [float(weights[s[~covered[s]]].sum()) for s in sets]
        best = int(np.argmax(gains))
        if gains[best] < cfg.min_gain_fraction * total:
            break
        chosen.append(best)
        covered[sets[best]] = True
        got += gains[best]
    return chosen


def grid_distances(free: np.ndarray, res_m: float, sources_rc: np.ndarray) -> np.ndarray:
    """(S, H·W) geodesic distances (m) from each source cell over 8-connected free cells."""
    h, w = free.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = free[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)]
        b = free[max(0, dr) : h + min(0, dr) or h, max(0, dc) : w + min(0, dc) or w]
        ia = idx[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)]
        ib = idx[max(0, dr) : h + min(0, dr) or h, max(0, dc) : w + min(0, dc) or w]
        m = a & b
        rows.append(ia[m])
        cols.append(ib[m])
        vals.append(np.full(int(m.sum()), math.hypot(dr, dc) * res_m))
    g = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(h * w, h * w)).tocsr()  # fmt: skip
    src = sources_rc[:, 0] * w + sources_rc[:, 1]
    return dijkstra(g, directed=False, indices=src)


def two_opt_path(D: np.ndarray, order: list[int]) -> list[int]:
    """Improve an open path that starts at order[0] (fixed) with 2-opt moves."""
    best = list(order)
    improved = True
    while improved:
        improved = False
        for i in range(1, len(best) - 1):
            for j in range(i + 1, len(best)):
                a, b = best[i - 1], best[i]
                c = best[j]
                d = best[j + 1] if j + 1 < len(best) else None
                old = D[a, b] + (D[c, d] if d is not None else 0.0)
                new = D[a, c] + (D[b, d] if d is not None else 0.0)
                if new < old - 1e-9:
                    best[i : j + 1] = reversed(best[i : j + 1])
                    improved = True
    return best


def plan_tour(scene, cfg: OracleConfig | None = None, sample_density_per_m2: float = 50.0):
    """(tour viewpoints (K, 2) in visiting order, tour length m, covered share of visible area)."""
    from scanbot_sim_bridge.core import ground_truth as gt
    from scanbot_sim_bridge.core.raycast import RayCaster

    cfg = cfg or OracleConfig()
    reach = gt.reachable_grid(scene, cfg.robot_radius_m)
    free = reach.data == 0
    step = max(1, int(round(cfg.spacing_m / reach.resolution_m)))
    rr, cc = np.nonzero(free)
    lattice = (rr % step == 0) & (cc % step == 0)
    cand_rc = np.stack([rr[lattice], cc[lattice]], axis=1)
    cand_xy = reach.cell_to_world(cand_rc)
    samples = gt.surface_samples(scene, sample_density_per_m2, seed=1)
    sets = coverage_sets(RayCaster(scene), cand_xy, samples.points, cfg)
    chosen = greedy_cover(sets, samples.weights_m2, cfg)
    visible = np.zeros(len(samples.weights_m2), bool)
    for s in sets:
        visible[s] = True
    covered = np.zeros_like(visible)
    for k in chosen:
        covered[sets[k]] = True
    share = float(
        samples.weights_m2[covered].sum() / max(samples.weights_m2[visible].sum(), 1e-12)
    )
    start_rc = reach.world_to_cell(np.array([scene.start.x_m, scene.start.y_m]))[0]
    nodes = np.vstack([start_rc[None], cand_rc[chosen]])
    dist = grid_distances(free, reach.resolution_m, nodes)
    h, w = free.shape
    D = dist[:, nodes[:, 0] * w + nodes[:, 1]]
    # nearest-neighbour from the start, then 2-opt
    order, left = [0], set(range(1, len(nodes)))
    while left:
        nxt = min(left, key=lambda j: D[order[-1], j])
        order.append(nxt)
        left.remove(nxt)
    order = two_opt_path(D, order)
    length = float(sum(D[a, b] for a, b in zip(order[:-1], order[1:], strict=True)))
    tour_xy = reach.cell_to_world(nodes[order[1:]])
    return tour_xy, length, share


class OracleTourPolicy:
    """Global policy that visits the oracle tour's viewpoints in order (needs the GT scene)."""

    name = "oracle"

    def __init__(self, scene, cfg: OracleConfig | None = None):
        self.cfg = cfg or OracleConfig()
        self.tour_xy, self.tour_length_m, self.coverable_share = plan_tour(scene, self.cfg)
        self._next = 0

    def reset(self, seed: int) -> None:
        del seed
        self._next = 0

    def select(self, obs: GlobalObservation) -> RoiGoal | None:
        if self._next >= len(self.tour_xy):
            return None
        xy = self.tour_xy[self._next]
        self._next += 1
        return RoiGoal((float(xy[0]), float(xy[1])), self.name, 0.0,
                       {"index": self._next - 1, "of": len(self.tour_xy)})  # fmt: skip
