"""Greedy next-best-view: expected information gain per metre over candidate viewpoints.

The rule-based local policy the learned one must beat (evaluation.md "frontier + greedy NBV"):

1. Object selection (the paper's heuristic): objects of the object map near the ROI that are
   still incomplete (mean current quality of their proxy surface, step 4, below
   ``done_quality``), larger and closer first; k = 3.
2. Candidates: n_v = 8 views on a circle around each object, at the best viewing distance
   (d_best = 1.5 m) beyond the object's half extent, facing the object's centre.
3. Feasibility from the map: the view cell must be known free with ``robot_radius_m``
   clearance, connected to the robot through free space, and have an unobstructed 2D line of
   sight to the object (no known obstacle cell on the segment).
4. Gain: the object's surface is approximated by proxy points on its bounding-box sides (the
   object map holds only what was already seen, so its unseen sides must be hypothesised).
   Each proxy point's current quality is the best quality of observed voxels within
   ``match_radius_m``; a candidate that sees the point (facing it, inside the FOV and range)
   would give q(d, ψ) (evaluation.md). Gain = Σ max(0, q_new − q_now) × point area (m²).
5. Score = gain / (distance + ``distance_offset_m``); STOP when the best feasible gain is below
   ``min_gain_m2``. A view within ``revisit_m`` and ``revisit_rad`` of one already taken is not
   taken again: its predicted gain was not realised (the proxy surface overestimates), and
   repeating it would loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from scanbot_common.core.policy_memory import float_rows
from scanbot_local_planner.core.interface import (
    Candidate,
    LocalObservation,
    NbvDecision,
    object_centres_and_sizes,
)
from scanbot_perception.config import ObjectMapConfig
from scanbot_perception.core.object_map import observation_quality


@dataclass(frozen=True)
class GreedyNbvConfig:
    k_objects: int = 3
    """Objects considered per step (paper: k = 3)."""
    n_views: int = 8
    """Candidate viewpoints per object (paper: n_v = 8)."""
    roi_radius_m: float = 4.0
    """Objects whose centroid lies within this distance of the ROI are candidates."""
    done_quality: float = 0.8
    """An object whose voxels' mean best quality reaches this is complete."""
    min_voxels: int = 20
    """Ignore instances with fewer observed voxels (segmentation noise)."""
    view_distance_m: float = 1.5
    """Distance from the object surface to the camera (d_best)."""
    robot_radius_m: float = 0.3
    camera_height_m: float = 1.25
    hfov_rad: float = math.radians(90.0)
    max_range_m: float = 3.0
    proxy_spacing_m: float = 0.1
    """Spacing of the proxy surface points on the object's bounding-box sides."""
    match_radius_m: float = 0.05
    min_object_extent_m: float = 0.3
    """A box seen from one side is thin: extend it away from the robot to at least this."""
    min_gain_m2: float = 0.05
    """STOP when no feasible candidate gains at least this much quality-weighted area."""
    distance_offset_m: float = 0.5
    """Added to the travel distance in gain per metre, so a view at the robot is not ∞."""
    revisit_m: float = 0.4
    revisit_rad: float = math.radians(45.0)

    def __post_init__(self):
        if self.k_objects < 1 or self.n_views < 1 or self.min_voxels < 1:
            raise ValueError("k_objects, n_views and min_voxels must be ≥ 1")
        for name in ("roi_radius_m", "view_distance_m", "robot_radius_m", "max_range_m",
                     "proxy_spacing_m", "match_radius_m", "distance_offset_m"):  # fmt: skip
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name}: must be positive, got {getattr(self, name)}")
        if not 0 < self.hfov_rad < math.pi:
            raise ValueError(f"hfov_rad: must be in (0, π), got {self.hfov_rad}")


@dataclass(frozen=True)
class CandidateSet:
    """The k objects and their k·n_v candidates (object-major order) of one local step.

    ``objects``: [(instance, centre (3,), hypothesised bounds (2, 3), proxy points, normals,
    area per point, current proxy quality)]; per candidate (K,): ``pose`` (K, 3) x, y, yaw in
    the map frame, ``instance``, ``why_infeasible`` ('' = passes the map checks), the proxy
    ``gain_m2`` (computed for every candidate), the straight-line ``travel_m`` from the robot,
    the map's obstacle clearance at the view (``clearance_m``) and its occupancy value
    (``cell``: −1 unknown or outside, 0..100); ``taken``: within the revisit distance and angle
    of a view taken before (whatever the other checks say); ``obstacle_distance_cells``: the
    whole grid's distance (cells) from every cell to the nearest occupied one, as the map
    checks computed it (the learned policy's patches reuse it)."""

    objects: list
    pose: np.ndarray
    instance: np.ndarray
    why_infeasible: tuple[str, ...]
    gain_m2: np.ndarray
    travel_m: np.ndarray
    clearance_m: np.ndarray
    cell: np.ndarray
    taken: np.ndarray
    obstacle_distance_cells: np.ndarray

    @property
    def count(self) -> int:
        return len(self.pose)

    def candidates(self, distance_offset_m: float) -> list[Candidate]:
        """As :class:`Candidate` records; gain and score (gain per metre) only where the map
        checks pass, as the greedy policy ranks them."""
        out = []
        for j in range(self.count):
            xy_yaw = tuple(float(v) for v in self.pose[j])
            why = self.why_infeasible[j]
            if why:
                out.append(Candidate(xy_yaw, int(self.instance[j]), False, why_infeasible=why))
            else:
                g = float(self.gain_m2[j])
                score = g / (float(self.travel_m[j]) + distance_offset_m)
                out.append(Candidate(xy_yaw, int(self.instance[j]), True, g, score))
        return out


def proxy_surface(bounds: np.ndarray, spacing_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Points on the 4 vertical sides and the top of an axis-aligned box.

    ``bounds`` (2, 3) min/max corners. Returns ((P, 3) points, (P, 3) outward normals, area per
    point in m²).
    """
    lo, hi = bounds
    pts, nrm = [], []
    zs = np.arange(lo[2] + spacing_m / 2, hi[2] + 1e-9, spacing_m) if hi[2] > lo[2] else [lo[2]]
    xs = np.arange(lo[0] + spacing_m / 2, hi[0] + 1e-9, spacing_m) if hi[0] > lo[0] else [lo[0]]
    ys = np.arange(lo[1] + spacing_m / 2, hi[1] + 1e-9, spacing_m) if hi[1] > lo[1] else [lo[1]]
    for x in (lo[0], hi[0]):
        yy, zz = np.meshgrid(ys, zs)
        pts.append(np.stack([np.full(yy.size, x), yy.ravel(), zz.ravel()], 1))
        nrm.append(np.tile([-1.0 if x == lo[0] else 1.0, 0, 0], (yy.size, 1)))
    for y in (lo[1], hi[1]):
        xx, zz = np.meshgrid(xs, zs)
        pts.append(np.stack([xx.ravel(), np.full(xx.size, y), zz.ravel()], 1))
        nrm.append(np.tile([0, -1.0 if y == lo[1] else 1.0, 0], (xx.size, 1)))
    xx, yy = np.meshgrid(xs, ys)
    pts.append(np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, hi[2])], 1))
    nrm.append(np.tile([0, 0, 1.0], (xx.size, 1)))
    return np.concatenate(pts), np.concatenate(nrm), spacing_m**2


def line_of_sight(blocked: np.ndarray, a_rc, b_rc) -> bool:
    """True when no blocked cell lies strictly between cells a and b (sampled at ½ cell)."""
    n = int(max(abs(b_rc[0] - a_rc[0]), abs(b_rc[1] - a_rc[1])) * 2) + 1
    if n <= 2:
        return True
    t = np.linspace(0, 1, n)[1:-1]
    r = np.rint(a_rc[0] + t * (b_rc[0] - a_rc[0])).astype(int)
    c = np.rint(a_rc[1] + t * (b_rc[1] - a_rc[1])).astype(int)
    h, w = blocked.shape
    ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    return not blocked[r[ok], c[ok]].any()


class GreedyNbvPolicy:
    name = "greedy"

    def __init__(
        self, cfg: GreedyNbvConfig | None = None, object_cfg: ObjectMapConfig | None = None
    ):
        self.cfg = cfg or GreedyNbvConfig()
        self.qcfg = object_cfg or ObjectMapConfig()
        self.taken: list[tuple[float, float, float]] = []

    def reset(self, seed: int) -> None:  # deterministic: only the memory is cleared
        del seed
        self.taken = []

    def memory(self) -> dict:
        """The policy's whole state between decisions (the views taken so far), JSON-able: what
        a restarted node needs to go on where the dead one stopped (``restore_memory``)."""
        return {"taken": [list(v) for v in self.taken]}

    def restore_memory(self, memory: dict) -> None:
        """Set the state saved by :meth:`memory`; ValueError (naming the field) when it is
        not a list of finite (x, y, yaw) views."""
        self.taken = float_rows(memory, "taken", 3)

    def _taken_before(self, x: float, y: float, yaw: float) -> bool:
        c = self.cfg
        return any(
            math.hypot(x - tx, y - ty) < c.revisit_m
            and abs((yaw - tyaw + math.pi) % (2 * math.pi) - math.pi) < c.revisit_rad
            for tx, ty, tyaw in self.taken
        )

    # -------------------------------------------------------------- steps

    def hypothesised_bounds(self, bounds: np.ndarray, robot_xy) -> np.ndarray:
        """Bounds of the observed voxels, extended away from the robot to the minimum extent."""
        b = np.array(bounds, dtype=np.float64)
        for a in (0, 1):
            short = self.cfg.min_object_extent_m - (b[1, a] - b[0, a])
            if short > 0:
                if robot_xy[a] <= 0.5 * (b[0, a] + b[1, a]):
                    b[1, a] += short
                else:
                    b[0, a] -= short
        return b

    def proxy_quality(self, tree, quality_all, pts) -> np.ndarray:
        """(P,) best observed quality near each proxy point (0 where nothing was seen)."""
        if tree is None:
            return np.zeros(len(pts))
        near = tree.query_ball_point(pts, self.cfg.match_radius_m)
        return np.array([quality_all[n].max() if n else 0.0 for n in near])

    def select_objects(self, obs: LocalObservation, tree=None):
        """[(instance, centre, bounds, proxy points, normals, area, q_now)], best first."""
        cfg, om = self.cfg, obs.object_map
        quality_all = om.quality[: om.size]
        rx, ry = obs.pose_xy_yaw[:2]
        chosen = []
        for i, (centre, count, bounds) in object_centres_and_sizes(om).items():
            if count < cfg.min_voxels:
                continue
            if math.hypot(centre[0] - obs.roi_xy[0], centre[1] - obs.roi_xy[1]) > cfg.roi_radius_m:
                continue
            b = self.hypothesised_bounds(bounds, (rx, ry))
            pts, nrm, area = proxy_surface(b, cfg.proxy_spacing_m)
            q_now = self.proxy_quality(tree, quality_all, pts)
            if float(q_now.mean()) >= cfg.done_quality:
                continue
            c = 0.5 * (b[0] + b[1])
            dist = math.hypot(c[0] - rx, c[1] - ry)
            chosen.append((count / (1.0 + dist), (i, c, b, pts, nrm, area, q_now)))
        chosen.sort(key=lambda t: -t[0])
        return [item for _, item in chosen[: cfg.k_objects]]

    def candidates_for(self, centre: np.ndarray, bounds: np.ndarray) -> np.ndarray:
        """(n_views, 3) x, y, yaw on a circle around the object, facing its centre."""
        half = 0.5 * math.hypot(bounds[1, 0] - bounds[0, 0], bounds[1, 1] - bounds[0, 1])
        r = half + self.cfg.view_distance_m
        a = np.arange(self.cfg.n_views) * 2 * math.pi / self.cfg.n_views
        x, y = centre[0] + r * np.cos(a), centre[1] + r * np.sin(a)
        return np.stack([x, y, np.arctan2(centre[1] - y, centre[0] - x)], axis=1)

    def candidate_set(self, obs: LocalObservation) -> CandidateSet:
        """Objects (step 1), every candidate (step 2) with its map checks (step 3) and proxy
        gain (step 4): the candidate generator the greedy and the learned policies share."""
        cfg, grid = self.cfg, obs.occupancy
        om = obs.object_map
        tree = cKDTree(om.centres()) if om.size else None
        objects = self.select_objects(obs, tree)
        blocked = grid.data >= 50
        free = (grid.data >= 0) & (grid.data < 50)
        edt = ndimage.distance_transform_edt(~blocked)
        navigable = free & (edt > cfg.robot_radius_m / grid.resolution_m)
        labels, _ = ndimage.label(navigable, structure=np.ones((3, 3), bool))
        robot_rc = grid.world_to_cell(np.array(obs.pose_xy_yaw[:2]))[0]
        robot_label = labels[robot_rc[0], robot_rc[1]] if grid.in_bounds(robot_rc[None])[0] else 0
        poses, inst, why_all, gains, clear, cells, taken = [], [], [], [], [], [], []
        for o_inst, centre, bounds, pts, nrm, area, q_now in objects:
            for x, y, yaw in self.candidates_for(centre, bounds):
                rc = grid.world_to_cell(np.array([x, y]))[0]
                inside = bool(grid.in_bounds(rc[None])[0])
                why = ""
                if not inside:
                    why = "outside map"
                elif not navigable[rc[0], rc[1]]:
                    why = "not known free with clearance"
                elif robot_label == 0 or labels[rc[0], rc[1]] != robot_label:
                    why = "not connected to the robot"
                elif self._taken_before(x, y, yaw):
                    why = "taken before"
                else:
                    obj_rc = grid.world_to_cell(centre[None, :2])[0]
                    if not line_of_sight(blocked & ~self._footprint(grid, bounds), rc, obj_rc):
                        why = "line of sight blocked"
                cam = np.array([x, y, cfg.camera_height_m])
                poses.append((float(x), float(y), float(yaw)))
                inst.append(o_inst)
                why_all.append(why)
                gains.append(self._gain(cam, yaw, pts, nrm, q_now, area))
                clear.append(edt[rc[0], rc[1]] * grid.resolution_m if inside else 0.0)
                cells.append(int(grid.data[rc[0], rc[1]]) if inside else -1)
                taken.append(self._taken_before(x, y, yaw))
        pose = np.asarray(poses, np.float64).reshape(-1, 3)
        travel = np.hypot(pose[:, 0] - obs.pose_xy_yaw[0], pose[:, 1] - obs.pose_xy_yaw[1])
        return CandidateSet(objects, pose, np.asarray(inst, np.int64), tuple(why_all),
                            np.asarray(gains, np.float64), travel,
                            np.asarray(clear, np.float64), np.asarray(cells, np.int64),
                            np.asarray(taken, bool), edt)  # fmt: skip

    def select(self, obs: LocalObservation) -> NbvDecision:
        cs = self.candidate_set(obs)
        if not cs.objects:
            return NbvDecision(None, info={"why": "no incomplete object near the ROI"})
        cands = cs.candidates(self.cfg.distance_offset_m)
        feasible = [c for c in cands if c.feasible and c.gain >= self.cfg.min_gain_m2]
        objs = tuple(o[0] for o in cs.objects)
        if not feasible:
            return NbvDecision(None, tuple(cands), objs, {"why": "no feasible view gains enough"})
        best = max(feasible, key=lambda c: c.score)
        self.taken.append(best.xy_yaw)
        return NbvDecision(best.xy_yaw, tuple(cands), objs, {"gain_m2": best.gain})

    # -------------------------------------------------------------- helpers

    @staticmethod
    def _footprint(grid, bounds) -> np.ndarray:
        """Cells of the object's own footprint: they must not block the view of itself."""
        mask = np.zeros(grid.data.shape, bool)
        lo = grid.world_to_cell(bounds[0, :2][None])[0]
        hi = grid.world_to_cell(bounds[1, :2][None])[0]
        r0, r1 = sorted((lo[0], hi[0]))
        c0, c1 = sorted((lo[1], hi[1]))
        mask[max(r0 - 1, 0) : r1 + 2, max(c0 - 1, 0) : c1 + 2] = True
        return mask

    def _gain(self, cam, yaw, pts, nrm, q_now, area) -> float:
        ray = pts - cam
        d = np.linalg.norm(ray, axis=1)
        u = ray / d[:, None]
        facing = np.sum(nrm * -u, axis=1)
        bearing = np.arctan2(ray[:, 1], ray[:, 0]) - yaw
        bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
        in_fov = np.abs(bearing) <= self.cfg.hfov_rad / 2
        seen = (facing > 0) & in_fov & (d <= self.cfg.max_range_m)
        psi = np.arccos(np.clip(facing, 0.0, 1.0))
        q_new = np.where(seen, observation_quality(d, psi, self.qcfg), 0.0)
        return float(np.maximum(q_new - q_now, 0.0).sum() * area)
