"""The 2D quality map of the paper (§4.1) as the reference code defines it, minus its bugs.

Channels (C = 3 + bins + categories + 1): obstacle (band point count), exploration (0/1),
``num_direction_bins`` quality channels, one semantic channel per category plus "others", and
the trajectory (linear decay). Differences from the reference (reference-facts §1, §8), on
purpose: the obstacle band reaches above the camera to the robot's height plus a margin
(``obstacle_max_height_m``: under the reference's camera-height top, a lamp shade the robot hits
is no obstacle); values are max-accumulated within a frame as well as over time (the
reference's last-writer-wins is a race); points outside the map are dropped, not clamped onto
the border; building structure (walls, floors, ...) gets no semantic or quality value; the score
is continuous unless ``quality_levels`` asks for the reference's 5 levels; the map is
axis-aligned with the map frame (z up), centred on the start position.

Cost: :meth:`QualityMap.update` is O(points in the frame): the decaying trajectory is stored as
the update index of the last visit, and the max-pooled maps of the policy observation are
maintained incrementally (max commutes with max-pooling).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_common.core.grid import FREE, OCCUPIED, UNKNOWN, GridMap
from scanbot_perception.config import QualityMapConfig
from scanbot_perception.core.cloud import depth_to_cloud, transform_points

OBSTACLE, EXPLORATION = 0, 1
NEVER = np.iinfo(np.int64).min // 4


def channel_names(cfg: QualityMapConfig) -> tuple[str, ...]:
    """Channel names in map order (the labels of the published UInt8MultiArray)."""
    return (
        "obstacle",
        "exploration",
        *(f"quality_{k}" for k in range(cfg.num_direction_bins)),
        *(f"semantic_{c}" for c in cfg.categories),
        "semantic_others",
        "trajectory",
    )


def quality_score(distance_m: np.ndarray, cfg: QualityMapConfig) -> np.ndarray:
    """q = (d_max − |d − d_best|)/d_max clipped to [0, 1] (paper eq. 1), optionally quantised.

    ``distance_m``: planar agent→point distance (metres), any shape.
    """
    d_max = cfg.max_quality_distance_m
    q = (d_max - np.abs(np.asarray(distance_m, dtype=np.float64) - cfg.best_distance_m)) / d_max
    if cfg.quality_levels:
        # reference: ceil((d_max − |d − d_best|) / (d_max / levels)) / levels
        q = np.ceil(np.round(q * cfg.quality_levels, 9)) / cfg.quality_levels
    return np.clip(q, 0.0, 1.0).astype(np.float32)


def direction_bin(d_row: np.ndarray, d_col: np.ndarray, num_bins: int) -> np.ndarray:
    """Bin of the direction point → agent, (d_row, d_col) in cells (row = +y, col = +x).

    The angle is counter-clockwise from +x; bin 0 is centred on 0 (i.e. [−180°/n, 180°/n)).
    """
    width = 2.0 * math.pi / num_bins
    angle = np.arctan2(np.asarray(d_row, dtype=np.float64), np.asarray(d_col, dtype=np.float64))
    return (np.floor(np.mod(angle + width / 2.0, 2.0 * math.pi) / width) % num_bins).astype(
        np.int64
    )


@dataclass(frozen=True)
class FrameStats:
    """What one update added: points kept, points in the map, points in the height band."""

    points: int
    in_map: int
    in_band: int
    labelled: int


class QualityMap:
    """The accumulated map: (C, H, W) float32 layers, row = +y, col = +x of the map frame."""

    def __init__(self, cfg: QualityMapConfig, start_xy_m: tuple[float, float] = (0.0, 0.0)):
        self.cfg = cfg
        self.names = channel_names(cfg)
        self.num_channels = len(self.names)
        self.n = cfg.map_cells
        half = cfg.map_size_m / 2.0
        self.origin_xy_m = (float(start_xy_m[0]) - half, float(start_xy_m[1]) - half)
        self.quality0 = 2
        self.semantic0 = 2 + cfg.num_direction_bins
        self.others = self.semantic0 + len(cfg.categories)
        self.trajectory = self.num_channels - 1
        n, c = self.n, self.num_channels - 1  # the trajectory is kept as last-visit indices
        self.layers = np.zeros((c, n, n), dtype=np.float32)
        self.last_visit = np.full((n, n), NEVER, dtype=np.int64)
        self.pools = {
            k: (np.zeros((c, n // k, n // k), np.float32), np.full((n // k, n // k), NEVER))
            for k in sorted({cfg.crop_pool, cfg.global_pool})
        }
        self.updates = 0
        self.agent_cell: tuple[int, int] | None = None
        self._lookup = np.zeros(1, dtype=np.int64)  # instance id → channel, −1 none
        self.set_categories({})

    # ------------------------------------------------------------------ geometry

    def grid(self) -> GridMap:
        return GridMap(np.zeros((self.n, self.n), np.int8), self.cfg.cell_size_m, self.origin_xy_m)

    def world_to_cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 2) metres → (row, col, inside) with floor division; ``inside`` marks in-map."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        col = np.floor((xy[:, 0] - self.origin_xy_m[0]) / self.cfg.cell_size_m)
        row = np.floor((xy[:, 1] - self.origin_xy_m[1]) / self.cfg.cell_size_m)
        inside = (row >= 0) & (row < self.n) & (col >= 0) & (col < self.n)
        return row.astype(np.int64), col.astype(np.int64), inside

    # ------------------------------------------------------------------ categories

    def set_categories(self, categories: dict[int, str]) -> None:
        """Instance id → category name (the /camera/instances/categories table).

        Ids not in the table, and every id when the table is empty, count as "others";
        structural categories (walls, floors) get no semantic or quality value.
        """
        ids = [int(i) for i in categories]
        if any(i < 0 for i in ids):
            raise ValueError("categories: negative instance id")
        size = (max(ids) + 1) if ids else 1
        lut = np.full(size, self.others, dtype=np.int64)
        lut[0] = -1
        index = {c: self.semantic0 + k for k, c in enumerate(self.cfg.categories)}
        structural = set(self.cfg.structural_categories)
        for i, name in categories.items():
            i = int(i)
            if i == 0:
                continue
            lut[i] = -1 if name in structural else index.get(name, self.others)
        self._lookup = lut

    def _semantic_channel(self, instance: np.ndarray) -> np.ndarray:
        inst = np.asarray(instance, dtype=np.int64)
        out = np.full(inst.shape, self.others, dtype=np.int64)
        out[inst <= 0] = -1
        known = (inst > 0) & (inst < len(self._lookup))
        out[known] = self._lookup[inst[known]]
        return out

    # ------------------------------------------------------------------ update

    def _max_into(self, channel: np.ndarray, row: np.ndarray, col: np.ndarray, value) -> None:
        """layers[channel, row, col] = max(old, value), and the same in every pooled map."""
        if len(row) == 0:
            return
        value = np.broadcast_to(np.asarray(value, dtype=np.float32), row.shape)
        n = self.n
        np.maximum.at(self.layers.reshape(-1), (channel * n + row) * n + col, value)
        for k, (pool, _) in self.pools.items():
            m = n // k
            np.maximum.at(pool.reshape(-1), (channel * m + row // k) * m + col // k, value)

    def update(
        self,
        points_map: np.ndarray,
        instance: np.ndarray | None,
        agent_xy_m: tuple[float, float],
    ) -> FrameStats:
        """Add one frame.

        ``points_map``: (N, 3) metres in the map frame (z up, floor z = 0), already limited to
        the depth range along the optical axis (see :func:`project_depth`). ``instance``: (N,)
        instance ids (0 = none) or None. ``agent_xy_m``: the scanner's position (metres).
        Non-finite points are dropped. The trajectory advances one step per call.
        """
        pts = np.asarray(points_map, dtype=np.float64).reshape(-1, 3)
        inst = (
            np.zeros(len(pts), np.int64)
            if instance is None
            else np.asarray(instance, dtype=np.int64).reshape(-1)
        )
        if len(inst) != len(pts):
            raise ValueError(f"instance: {len(inst)} ids for {len(pts)} points")
        finite = np.isfinite(pts).all(axis=1)
        pts, inst = pts[finite], inst[finite]
        cfg = self.cfg
        self.updates += 1
        ar, ac, a_in = self.world_to_cell(np.asarray(agent_xy_m, dtype=np.float64)[:2])
        ar, ac = int(ar[0]), int(ac[0])
        self.agent_cell = (ar, ac)
        if a_in[0]:
            self.last_visit[ar, ac] = self.updates
            for k, (_, lv) in self.pools.items():
                lv[ar // k, ac // k] = self.updates

        row, col, inside = self.world_to_cell(pts[:, :2])
        row, col, z, inst = row[inside], col[inside], pts[inside, 2], inst[inside]
        # exploration: every point, before the height band (floor and ceiling count)
        self._max_into(np.full(len(row), EXPLORATION), row, col, 1.0)

        # obstacle: number of points per cell in this frame in the obstacle band (up to the
        # robot's height), max over frames
        ob = (z > cfg.min_height_m) & (z < cfg.obstacle_max_height_m)
        if ob.any():
            flat = row[ob] * self.n + col[ob]
            cells, counts = np.unique(flat, return_counts=True)
            self._max_into(np.full(len(cells), OBSTACLE), cells // self.n, cells % self.n, counts)
        band = (z > cfg.min_height_m) & (z < cfg.max_height_m)
        row, col, inst = row[band], col[band], inst[band]
        sem = self._semantic_channel(inst)
        lab = sem >= 0
        row, col, sem = row[lab], col[lab], sem[lab]
        if len(row):
            self._max_into(sem, row, col, 1.0)
            d_row, d_col = ar - row, ac - col  # point → agent, in cells
            dist = np.hypot(d_row, d_col) * cfg.cell_size_m
            q = quality_score(dist, cfg)
            k = direction_bin(d_row, d_col, cfg.num_direction_bins)
            keep = q > 0
            self._max_into(self.quality0 + k[keep], row[keep], col[keep], q[keep])
        return FrameStats(len(pts), int(inside.sum()), int(band.sum()), int(lab.sum()))

    # ------------------------------------------------------------------ read-out

    def _trajectory(self, last_visit: np.ndarray) -> np.ndarray:
        age = (self.updates - last_visit).astype(np.float64)
        return np.clip(1.0 - age / self.cfg.trajectory_length_updates, 0.0, 1.0).astype(np.float32)

    def _normalised(self, layers: np.ndarray, last_visit: np.ndarray) -> np.ndarray:
        """Raw layers (C−1, h, w) + last visits (h, w) → (C, h, w) float32 in [0, 1]."""
        out = np.empty((self.num_channels, *layers.shape[1:]), dtype=np.float32)
        out[:-1] = layers
        out[OBSTACLE] = np.minimum(
            1.0, (layers[OBSTACLE] / self.cfg.obstacle_count_threshold) ** 2
        )
        out[-1] = self._trajectory(last_visit)
        return np.clip(out, 0.0, 1.0, out=out)

    def channels(self) -> np.ndarray:
        """(C, H, W) float32 in [0, 1]: obstacle normalised min(1, (count/threshold)²)."""
        return self._normalised(self.layers, self.last_visit)

    def raw(self) -> np.ndarray:
        """(C, H, W) float32: obstacle as the raw count, trajectory decayed."""
        out = np.empty((self.num_channels, self.n, self.n), dtype=np.float32)
        out[:-1] = self.layers
        out[-1] = self._trajectory(self.last_visit)
        return out

    def to_uint8(self) -> np.ndarray:
        """(C, H, W) uint8 = round(255 × :meth:`channels`) for UInt8MultiArray."""
        return np.rint(self.channels() * 255.0).astype(np.uint8)

    def pooled(self, k: int) -> np.ndarray:
        """(C, H/k, W/k) float32 in [0, 1]: the k×k max-pooled map (k in crop/global pool)."""
        layers, lv = self.pools[k]
        return self._normalised(layers, lv)

    def observation(self, agent_xy_m: tuple[float, float] | None = None) -> np.ndarray:
        """Policy input (2C, S, S) float32 in [0, 1], S = cells / global_pool.

        Channels 0..C−1: the whole map max-pooled by ``global_pool``; C..2C−1: an axis-aligned
        S × S crop of the map max-pooled by ``crop_pool``, centred on the agent (at index
        S // 2), zero outside the map. Defaults: 80 × 80 × 42 at 0.45 m (36 m) and 0.15 m (12 m).
        """
        cfg = self.cfg
        s = cfg.observation_cells
        if agent_xy_m is None:
            if self.agent_cell is None:
                raise ValueError("observation: no agent position yet (no update)")
            ar, ac = self.agent_cell
        else:
            r, c, _ = self.world_to_cell(np.asarray(agent_xy_m, dtype=np.float64)[:2])
            ar, ac = int(r[0]), int(c[0])
        k = cfg.crop_pool
        layers, lv = self.pools[k]
        m = self.n // k
        cr, cc = ar // k, ac // k  # floor division keeps cells left of the map negative
        r0, c0 = cr - s // 2, cc - s // 2
        crop_layers = np.zeros((layers.shape[0], s, s), np.float32)
        crop_lv = np.full((s, s), NEVER, np.int64)
        rs, re = max(r0, 0), min(r0 + s, m)
        cs, ce = max(c0, 0), min(c0 + s, m)
        if rs < re and cs < ce:
            crop_layers[:, rs - r0 : re - r0, cs - c0 : ce - c0] = layers[:, rs:re, cs:ce]
            crop_lv[rs - r0 : re - r0, cs - c0 : ce - c0] = lv[rs:re, cs:ce]
        return np.concatenate(
            [self.pooled(cfg.global_pool), self._normalised(crop_layers, crop_lv)], axis=0
        )

    def occupancy(self) -> GridMap:
        """Occupancy grid: occupied where a frame had ≥ occupied_min_count points in the
        obstacle band (min_height_m .. obstacle_max_height_m), free where explored, unknown
        elsewhere."""
        data = np.full((self.n, self.n), UNKNOWN, dtype=np.int8)
        data[self.layers[EXPLORATION] > 0] = FREE
        data[self.layers[OBSTACLE] >= self.cfg.occupied_min_count] = OCCUPIED
        return GridMap(data, self.cfg.cell_size_m, self.origin_xy_m)


def project_depth(
    depth_m: np.ndarray,
    intr: CameraIntrinsics,
    T_map_camera: np.ndarray,
    cfg: QualityMapConfig,
    instance_ids: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Depth frame → ((N, 3) map-frame points, (N,) ids) within the map's depth limits.

    The depth limit is along the optical axis, as in the reference (not Euclidean range).
    """
    cloud = depth_to_cloud(depth_m, intr, cfg.min_depth_m, cfg.max_depth_m, instance_ids)
    return transform_points(T_map_camera, cloud.points), cloud.instance
