"""The learned local policy's input tensors, built from a :class:`LocalObservation`.

One builder for the in-process runner, the training environment and the ``local_policy`` node
(whose object map arrives as a PointCloud2: voxel centres are rounded to float32 here in every
path, so the three give equal tensors). Per local step (paper §5.1, constants in
reference-facts §3):

- **objects** (k, 5, L, L, L): a cube around each of the k objects of the shared candidate
  generator (:meth:`GreedyNbvPolicy.candidate_set`: incomplete objects near the ROI, larger and
  closer first). Channels: 0 this object's observed voxels, 1 their best quality (quantised to
  1/255, as stored for training), 2 voxels of other objects, 3 known-free and 4 unknown floor
  under each column (the 2D occupancy grid, broadcast in z). The cube's side
  ``max(xy extent + 2·margin, top + margin, min side)`` starts at the floor. Vacant objects
  (fewer than k near the ROI) are filled with ones and their candidates masked.
- **region** (3, L', L'): the occupancy grid around the ROI (``region_m`` square, nearest
  sample), one-hot free / unknown / occupied — the floor the feasibility predictor reads. The
  paper's region grid is 3D (L'³); reachability of a view is a floor property, and what the
  view sees comes from the object cubes.
- **cand** (k·n_v, F) per-candidate features (:data:`CANDIDATE_FEATURES`), ``cand_uv`` its
  position in the region grid in [−1, 1] (grid_sample's x, y), ``mask`` (k·n_v,) candidates
  that exist and may be chosen (inside the map, not near a view taken before).
- **history**: the last three chosen views enter as each candidate's distance to the nearest of
  them (the paper stacks them as an input; a distance is what makes a repeat visible).
- **patch** (k·n_v, 4, P, P), with ``patch_cells`` = P > 0: each candidate's own floor patch in
  its frame (``patch_m`` square, from ``patch_back_m`` behind the view to the object ahead;
  each patch cell pools 3 × 3 samples of the grid). Channels: free, unknown, occupied, and *optimistically connected* (in the
  robot's connected component of the cells at least a robot radius from any occupied cell,
  unknown ones included). Half the candidates lie outside the ROI's region grid (their region
  code is its border); the patch shows every candidate's footprint, its line of sight to the
  object and whether unknown space could connect it to the robot — what the feasibility label
  depends on. ``patch_cells = 0`` (models before it) builds none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from scanbot_local_planner.core.greedy_nbv import CandidateSet
from scanbot_local_planner.core.interface import LocalObservation

OBJECT_CHANNELS = 5
REGION_CHANNELS = 3
PATCH_CHANNELS = 4
PATCH_SUPERSAMPLE = 3
MAP_CHECKS = (
    "",
    "outside map",
    "not known free with clearance",
    "not connected to the robot",
    "taken before",
    "line of sight blocked",
)
CANDIDATE_FEATURES = (
    "dx_object", "dy_object", "cos_yaw", "sin_yaw", "dx_robot", "dy_robot", "travel",
    "log_proxy_gain", *(f"check_{k}" for k in range(len(MAP_CHECKS))), "clearance",
    "cell_free", "cell_unknown", "log_object_voxels", "object_quality", "history_distance",
)  # fmt: skip


@dataclass(frozen=True)
class TensorConfig:
    grid_cells: int = 32
    """L: cells per side of an object cube."""
    object_margin_m: float = 0.5
    """Free space kept around the object's hypothesised bounds in its cube."""
    min_side_m: float = 1.2
    region_cells: int = 64
    """L': cells per side of the region grid."""
    region_m: float = 5.0
    """Side of the region grid around the ROI (the paper's ROI range)."""
    history: int = 3
    """Chosen views remembered (paper: the last 3)."""
    patch_cells: int = 0
    """P: cells per side of each candidate's floor patch (0 = none, as models before it)."""
    patch_m: float = 3.2
    """Side of the candidate's patch (m)."""
    patch_back_m: float = 0.8
    """How far the patch reaches behind the view (the rest lies ahead, towards the object)."""

    def __post_init__(self):
        if self.grid_cells < 4 or self.grid_cells % 8:
            raise ValueError(f"grid_cells: a multiple of 8, got {self.grid_cells}")
        if self.region_cells < 4 or self.region_cells % 4:
            raise ValueError(f"region_cells: a multiple of 4, got {self.region_cells}")
        for name in ("object_margin_m", "min_side_m", "region_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be finite and > 0, got {v}")
        if self.history < 0:
            raise ValueError(f"history: must be ≥ 0, got {self.history}")
        if self.patch_cells < 0 or self.patch_cells % 8:
            raise ValueError(f"patch_cells: 0 or a multiple of 8, got {self.patch_cells}")
        for name in ("patch_m", "patch_back_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be finite and > 0, got {v}")
        if self.patch_back_m >= self.patch_m:
            raise ValueError(f"patch_back_m must be < patch_m, got {self.patch_back_m}")


@dataclass(frozen=True)
class LocalTensors:
    """Inputs of one local step (float32 arrays; shapes in the module docstring)."""

    objects: np.ndarray
    object_valid: np.ndarray
    region: np.ndarray
    cand: np.ndarray
    cand_uv: np.ndarray
    mask: np.ndarray
    pose: np.ndarray
    """(k·n_v, 3) float64 candidate poses (map frame), row j belongs to object j // n_v."""
    travel_m: np.ndarray
    instances: tuple[int, ...]
    patch: np.ndarray
    """(k·n_v, 4, P, P) float32 candidate floor patches; (k·n_v, 0, 0, 0) when P = 0."""


def _column_states(grid, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(free, unknown, occupied) float32 masks of the grid cells under points (..., 2)."""
    shape = xy.shape[:-1]
    rc = grid.world_to_cell(xy.reshape(-1, 2))
    inside = grid.in_bounds(rc)
    v = np.full(len(rc), -1, np.int64)
    v[inside] = grid.data[rc[inside, 0], rc[inside, 1]]
    free = ((v >= 0) & (v < 50)).reshape(shape)
    unknown = (v < 0).reshape(shape)
    return (
        free.astype(np.float32),
        unknown.astype(np.float32),
        (~free & ~unknown).astype(np.float32),
    )


def optimistic_component(grid, robot_xy, robot_radius_m: float,
                         obstacle_distance_cells: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """Bool grid: cells in the robot's connected component (8-neighbour) of the cells at least
    ``robot_radius_m`` from every occupied cell — unknown ones count as passable, so this is
    where the robot *could* get if the unknown floor is free. Where the robot's own cell is
    not such a cell (noise next to it), the nearest such cell within 0.5 m stands in.
    ``obstacle_distance_cells``: the grid's distance transform to occupied cells when the
    caller has it (:attr:`CandidateSet.obstacle_distance_cells`); else computed here."""
    if obstacle_distance_cells is None:
        obstacle_distance_cells = ndimage.distance_transform_edt(~(grid.data >= 50))
    passable = obstacle_distance_cells > robot_radius_m / grid.resolution_m
    labels, _ = ndimage.label(passable, structure=np.ones((3, 3), bool))
    rc = grid.world_to_cell(np.asarray(robot_xy, np.float64)[None])[0]
    if not grid.in_bounds(rc[None])[0]:
        return np.zeros_like(passable)
    reach = int(math.ceil(0.5 / grid.resolution_m))
    r0, c0 = max(rc[0] - reach, 0), max(rc[1] - reach, 0)
    win = labels[r0 : rc[0] + reach + 1, c0 : rc[1] + reach + 1]
    if labels[rc[0], rc[1]]:
        lab = labels[rc[0], rc[1]]
    elif win.any():
        ii, jj = np.nonzero(win)
        k = int(np.argmin((ii + r0 - rc[0]) ** 2 + (jj + c0 - rc[1]) ** 2))
        lab = win[ii[k], jj[k]]
    else:
        return np.zeros_like(passable)
    return labels == lab


def candidate_patches(grid, pose: np.ndarray, connected: np.ndarray,
                      cfg: TensorConfig) -> np.ndarray:  # fmt: skip
    """(K, 4, P, P) float32 patches of candidates ``pose`` (K, 3) in their own frames (axis 1
    forward along the view's heading, axis 2 to its left): free, unknown, occupied,
    optimistically connected. Each patch cell pools ``PATCH_SUPERSAMPLE``² samples, so a wall
    thinner than a patch cell still shows: occupied if any sample is, else unknown if any is
    (off the map reads unknown), else free; connected if any sample is."""
    P, S = cfg.patch_cells, PATCH_SUPERSAMPLE
    cell = cfg.patch_m / (P * S)
    fwd = (np.arange(P * S) + 0.5) * cell - cfg.patch_back_m  # along the heading
    lat = (np.arange(P * S) + 0.5) * cell - cfg.patch_m / 2  # to the left
    c, s = np.cos(pose[:, 2])[:, None, None], np.sin(pose[:, 2])[:, None, None]
    u, v = fwd[None, :, None], lat[None, None, :]
    x = pose[:, 0, None, None] + u * c - v * s
    y = pose[:, 1, None, None] + u * s + v * c
    rc = grid.world_to_cell(np.stack([x, y], -1).reshape(-1, 2))
    inside = grid.in_bounds(rc)
    val = np.full(len(rc), -1, np.int64)
    conn = np.zeros(len(rc), bool)
    val[inside] = grid.data[rc[inside, 0], rc[inside, 1]]
    conn[inside] = connected[rc[inside, 0], rc[inside, 1]]

    def pool(m):  # (K·P·S·P·S,) → (K, P, P): any sample of each patch cell
        return m.reshape(len(pose), P, S, P, S).any(axis=(2, 4))

    occupied = pool(val >= 50)
    unknown = pool(val < 0) & ~occupied
    free = ~occupied & ~unknown
    return np.stack([free, unknown, occupied, pool(conn)], axis=1).astype(np.float32)


def object_cube(
    centres: np.ndarray,
    instance: np.ndarray,
    quality: np.ndarray,
    grid,
    inst: int,
    bounds: np.ndarray,
    cfg: TensorConfig,
) -> tuple[np.ndarray, np.ndarray, float]:
    """(5, L, L, L) float32 cube of object ``inst`` (axes z, y, x), its origin (3,) and side."""
    L = cfg.grid_cells
    lo, hi = np.asarray(bounds, np.float64)
    ext = float(max(hi[0] - lo[0], hi[1] - lo[1]))
    side = max(ext + 2 * cfg.object_margin_m, hi[2] + cfg.object_margin_m, cfg.min_side_m)
    origin = np.array([(lo[0] + hi[0] - side) / 2, (lo[1] + hi[1] - side) / 2, 0.0])
    cell = side / L
    out = np.zeros((OBJECT_CHANNELS, L, L, L), np.float32)
    ijk = np.floor((centres - origin) / cell).astype(np.int64)
    ok = np.all((ijk >= 0) & (ijk < L), axis=1)
    ijk, own = ijk[ok], instance[ok] == inst
    q = quality[ok]
    o = ijk[own]
    out[0, o[:, 2], o[:, 1], o[:, 0]] = 1.0
    np.maximum.at(out[1], (o[:, 2], o[:, 1], o[:, 0]), q[own])
    t = ijk[~own]
    out[2, t[:, 2], t[:, 1], t[:, 0]] = 1.0
    c = (np.arange(L) + 0.5) * cell
    xy = np.stack(np.meshgrid(origin[0] + c, origin[1] + c, indexing="xy"), axis=-1)  # (y, x, 2)
    free, unknown, _ = _column_states(grid, xy)
    out[3] = free[None]
    out[4] = unknown[None]
    return out, origin, side


def quantise_quality(q: np.ndarray) -> np.ndarray:
    return (np.rint(np.clip(np.asarray(q, np.float32), 0, 1) * 255) / 255).astype(np.float32)


def build_tensors(
    obs: LocalObservation,
    cs: CandidateSet,
    k: int,
    n_views: int,
    history: list[tuple[float, float, float]],
    cfg: TensorConfig | None = None,
    robot_radius_m: float = 0.3,
) -> LocalTensors:
    """The tensors of one local step from the observation and its candidate set
    (``robot_radius_m``: the footprint the patches' connectivity channel clears)."""
    cfg = cfg or TensorConfig()
    L, R = cfg.grid_cells, cfg.region_cells
    om = obs.object_map
    n = om.size
    centres = np.asarray(om.centres(), np.float32).astype(np.float64).reshape(-1, 3)
    instance = np.asarray(om.instance[:n], np.int64)
    quality = quantise_quality(om.quality[:n])
    grid = obs.occupancy
    K = k * n_views
    objects = np.ones((k, OBJECT_CHANNELS, L, L, L), np.float32)
    valid = np.zeros(k, bool)
    cand = np.zeros((K, len(CANDIDATE_FEATURES)), np.float32)
    uv = np.zeros((K, 2), np.float32)
    mask = np.zeros(K, bool)
    pose = np.zeros((K, 3), np.float64)
    travel = np.zeros(K, np.float64)
    rx, ry = obs.pose_xy_yaw[:2]
    hist = np.asarray(history[-cfg.history :] if cfg.history else [], np.float64).reshape(-1, 3)
    insts = []
    if cs.count != len(cs.objects) * n_views or len(cs.objects) > k:
        raise ValueError(
            f"candidate set: {len(cs.objects)} objects × {n_views} views expected, "
            f"got {cs.count} candidates"
        )
    for i, (inst, _centre, bounds, _pts, _nrm, _area, q_now) in enumerate(cs.objects):
        objects[i], origin, side = object_cube(centres, instance, quality, grid, inst, bounds, cfg)
        valid[i] = True
        insts.append(int(inst))
        rows = slice(i * n_views, (i + 1) * n_views)
        p = cs.pose[rows]
        pose[rows] = p
        travel[rows] = cs.travel_m[rows]
        own = int(np.count_nonzero(instance == inst))
        mid = origin[:2] + side / 2
        f = cand[rows]
        f[:, 0] = (p[:, 0] - mid[0]) / side
        f[:, 1] = (p[:, 1] - mid[1]) / side
        f[:, 2], f[:, 3] = np.cos(p[:, 2]), np.sin(p[:, 2])
        f[:, 4] = (p[:, 0] - rx) / cfg.region_m
        f[:, 5] = (p[:, 1] - ry) / cfg.region_m
        f[:, 6] = cs.travel_m[rows] / cfg.region_m
        f[:, 7] = np.log1p(100.0 * np.maximum(cs.gain_m2[rows], 0.0))
        for j, why in enumerate(cs.why_infeasible[rows]):
            f[j, 8 + MAP_CHECKS.index(why if why in MAP_CHECKS else "outside map")] = 1.0
        b = 8 + len(MAP_CHECKS)
        f[:, b] = np.minimum(cs.clearance_m[rows], 1.0)
        cellv = cs.cell[rows]
        f[:, b + 1] = (cellv >= 0) & (cellv < 50)
        f[:, b + 2] = cellv < 0
        f[:, b + 3] = math.log1p(own) / 10.0
        f[:, b + 4] = float(np.mean(q_now)) if len(q_now) else 0.0
        if len(hist):
            dmin = np.min(np.hypot(p[:, None, 0] - hist[None, :, 0],
                                   p[:, None, 1] - hist[None, :, 1]), axis=1)  # fmt: skip
            f[:, b + 5] = np.minimum(dmin / cfg.region_m, 1.0)
        else:
            f[:, b + 5] = 1.0
        mask[rows] = [w != "outside map" for w in cs.why_infeasible[rows]] & ~cs.taken[rows]
        uv[rows, 0] = (p[:, 0] - obs.roi_xy[0]) / (cfg.region_m / 2)
        uv[rows, 1] = (p[:, 1] - obs.roi_xy[1]) / (cfg.region_m / 2)
    c = (np.arange(R) + 0.5) * cfg.region_m / R - cfg.region_m / 2
    xy = np.stack(np.meshgrid(c + obs.roi_xy[0], c + obs.roi_xy[1], indexing="xy"), axis=-1)
    region = np.stack(_column_states(grid, xy)).astype(np.float32)
    P = cfg.patch_cells
    patch = np.ones((K, PATCH_CHANNELS, P, P), np.float32) if P else np.zeros((K, 0, 0, 0),
                                                                               np.float32)  # fmt: skip
    n_real = len(insts) * n_views
    if P and n_real:
        conn = optimistic_component(grid, obs.pose_xy_yaw[:2], robot_radius_m,
                                    cs.obstacle_distance_cells)  # fmt: skip
        patch[:n_real] = candidate_patches(grid, pose[:n_real], conn, cfg)
    return LocalTensors(objects, valid, region, cand, np.clip(uv, -1, 1), mask, pose, travel,
                        tuple(insts), patch)  # fmt: skip
