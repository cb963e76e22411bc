"""The 2D quality map of the paper (§4.1) as the reference code defines it, minus its bugs.

Channels (C = 3 + bins + categories + 1): obstacle (band point count), exploration (0/1),
``num_direction_bins`` quality channels, one semantic channel per category plus "others", and
the trajectory (linear decay over 200 primitive steps: 0.5 m of travel or 20° of turn each,
as the reference's steps, whatever the camera rate). Differences from the reference (reference-facts §1, §8), on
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

import json
import math
from dataclasses import asdict, dataclass, field

import numba as nb
import numpy as np

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_common.core.grid import FREE, OCCUPIED, UNKNOWN, GridMap
from scanbot_perception.config import QualityMapConfig
from scanbot_perception.core.cloud import depth_to_cloud, transform_points

OBSTACLE, EXPLORATION = 0, 1
QUALITY0 = 2  # the first of the num_direction_bins quality channels (channel_names)
NEVER = -1e18  # trajectory clock of a cell never visited


@nb.njit(cache=True, nogil=True)
def _max_flat(out, flat, value, n, k):  # pragma: no cover - compiled
    """out[pooled index of flat[i]] = max(out, value[i]) for the k×k max-pool of (C, n, n)."""
    m = n // k
    nn = n * n
    for i in range(len(flat)):
        f = flat[i]
        ch = f // nn
        rc = f - ch * nn
        r = rc // n
        c = rc - r * n
        j = (ch * m + r // k) * m + c // k
        if value[i] > out[j]:
            out[j] = value[i]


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


_NO_CELLS = np.zeros(0, np.int64)


@dataclass(frozen=True)
class FrameUpdate:
    """One frame's contribution to a :class:`QualityMap` (see :meth:`QualityMap.contributions`).

    ``flat``: (K,) int64 unique indices into the (C−1, n, n) layers, (channel·n + row)·n + col;
    ``value``: (K,) float32 the frame's max there (obstacle: the band point count).
    ``agent_cell``: the scanner's cell (may lie outside the map); ``agent_cell_in_map`` the
    same or None outside."""

    agent_cell_in_map: tuple[int, int] | None
    agent_cell: tuple[int, int]
    flat: np.ndarray
    value: np.ndarray
    stats: FrameStats
    agent_pose: tuple[float, float, float | None] = (0.0, 0.0, None)
    """The scanner's (x, y, yaw or None) in the map frame: advances the trajectory clock."""
    hit_cells: np.ndarray = field(default_factory=lambda: _NO_CELLS)
    """(H,) int64 unique row·n + col: cells with ≥ ``occupied_min_count`` band points."""
    clear_cells: np.ndarray = field(default_factory=lambda: _NO_CELLS)
    """(F,) int64 unique row·n + col: cells where the frame saw the floor and no band point
    (see ``QualityMapConfig.clear_min_frames``). Both empty for a contribution that carries
    no clearing evidence (the training environment's view tables): occupancy as without."""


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
        n, c = self.n, self.num_channels - 1  # the trajectory is kept as last-visit clocks
        self.layers = np.zeros((c, n, n), dtype=np.float32)
        self.last_visit = np.full((n, n), NEVER, dtype=np.float64)
        #: occupancy evidence per cell, in frames: hit (band points) and cleared (floor seen,
        #: no band point); see :meth:`occupancy`
        self.hit_frames = np.zeros((n, n), dtype=np.int32)
        self.clear_frames = np.zeros((n, n), dtype=np.int32)
        self.pools = {
            k: (np.zeros((c, n // k, n // k), np.float32), np.full((n // k, n // k), NEVER))
            for k in sorted({cfg.crop_pool, cfg.global_pool})
        }
        self.updates = 0
        #: [r0, r1, c0, c1): rows and columns holding every cell a frame or a visit has
        #: touched (None: none yet) — outside it every layer is 0 and no cell was visited, so
        #: the read-outs compute only inside it (a small house is ~5 % of the 36 m map)
        self._extent: list[int] | None = None
        #: trajectory clock in primitive steps (0.5 m of travel or 20° of turn each)
        self.clock = 0.0
        self._last_pose: tuple[float, float, float | None] | None = None
        self.agent_cell: tuple[int, int] | None = None
        self._lookup = np.zeros(1, dtype=np.int64)  # instance id → channel, −1 none
        self.set_categories({})

    def clear(self) -> None:
        """Back to the empty map in place — same size, origin and categories (re-integration
        after a loop closure)."""
        lut, half = self._lookup, self.cfg.map_size_m / 2.0
        self.__init__(self.cfg, (self.origin_xy_m[0] + half, self.origin_xy_m[1] + half))
        self._lookup = lut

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

    def contributions(
        self,
        points_map: np.ndarray,
        instance: np.ndarray | None,
        agent_xy_m: tuple[float, float],
        unique: bool = False,
        agent_yaw_rad: float | None = None,
    ) -> FrameUpdate:
        """What one frame would add, without adding it (see :meth:`update`).

        ``unique``: one entry per (channel, cell), the frame's max (costs a sort; for storing
        contributions); otherwise entries may repeat and applying them max-merges them anyway.

        Pure in the map's state: it depends only on the map geometry, the config and the
        category table, so a frame's contribution can be computed once and applied to many maps
        (the training environment's view table does).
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
        n = self.n
        ar, ac, a_in = self.world_to_cell(np.asarray(agent_xy_m, dtype=np.float64)[:2])
        ar, ac = int(ar[0]), int(ac[0])

        row, col, inside = self.world_to_cell(pts[:, :2])
        row, col, z, inst = row[inside], col[inside], pts[inside, 2], inst[inside]
        flat_parts, value_parts = [], []
        # exploration: every point, before the height band (floor and ceiling count)
        flat_parts.append(EXPLORATION * n * n + row * n + col)
        value_parts.append(np.ones(len(row), np.float32))

        # obstacle: number of points per cell in this frame in the obstacle band (up to the
        # robot's height), max over frames
        ob = (z > cfg.min_height_m) & (z < cfg.obstacle_max_height_m)
        cells = _NO_CELLS
        hit = _NO_CELLS
        if ob.any():
            cells, counts = np.unique(row[ob] * n + col[ob], return_counts=True)
            flat_parts.append(OBSTACLE * n * n + cells)
            value_parts.append(counts.astype(np.float32))
            hit = cells[counts >= cfg.occupied_min_count]
        clear = _NO_CELLS
        if cfg.clear_min_frames > 0:
            fl = z < cfg.clear_floor_max_height_m
            if fl.any():  # the floor seen, and no band point in the same cell of this frame
                clear = np.setdiff1d(np.unique(row[fl] * n + col[fl]), cells, assume_unique=True)
        band = (z > cfg.min_height_m) & (z < cfg.max_height_m)
        row, col, inst = row[band], col[band], inst[band]
        sem = self._semantic_channel(inst)
        lab = sem >= 0
        row, col, sem = row[lab], col[lab], sem[lab]
        if len(row):
            flat_parts.append((sem * n + row) * n + col)
            value_parts.append(np.ones(len(row), np.float32))
            d_row, d_col = ar - row, ac - col  # point → agent, in cells
            dist = np.hypot(d_row, d_col) * cfg.cell_size_m
            q = quality_score(dist, cfg)
            k = direction_bin(d_row, d_col, cfg.num_direction_bins)
            keep = q > 0
            flat_parts.append(((self.quality0 + k[keep]) * n + row[keep]) * n + col[keep])
            value_parts.append(q[keep])
        flat = np.concatenate(flat_parts).astype(np.int64)
        value = np.concatenate(value_parts).astype(np.float32)
        if unique:  # one entry per (channel, cell): the frame's max
            order = np.lexsort((-value, flat))
            flat, value = flat[order], value[order]
            first = np.ones(len(flat), bool)
            first[1:] = flat[1:] != flat[:-1]
            flat, value = flat[first], value[first]
        stats = FrameStats(len(pts), int(inside.sum()), int(band.sum()), int(lab.sum()))
        pose = (float(agent_xy_m[0]), float(agent_xy_m[1]),
                None if agent_yaw_rad is None else float(agent_yaw_rad))  # fmt: skip
        return FrameUpdate((ar, ac) if a_in[0] else None, (ar, ac), flat, value, stats, pose,
                           hit, clear)  # fmt: skip

    def advance_clock(self, pose: tuple[float, float, float | None]) -> float:
        """Advance the trajectory clock to the scanner pose (x, y, yaw or None): by the
        primitive steps of the motion since the last pose (travel / ``trajectory_step_m`` +
        turn / ``trajectory_step_rad``), or by 1 when ``trajectory_step_m`` is 0."""
        cfg = self.cfg
        if cfg.trajectory_step_m == 0:
            self.clock += 1.0
        elif self._last_pose is not None:
            x0, y0, th0 = self._last_pose
            steps = math.hypot(pose[0] - x0, pose[1] - y0) / cfg.trajectory_step_m
            if th0 is not None and pose[2] is not None:
                turn = abs((pose[2] - th0 + math.pi) % (2 * math.pi) - math.pi)
                steps += turn / cfg.trajectory_step_rad
            self.clock += steps
        self._last_pose = pose
        return self.clock

    def apply(self, up: FrameUpdate) -> FrameStats:
        """Max-merge a frame's :meth:`contributions` into the map and advance the trajectory
        clock (:meth:`advance_clock`)."""
        self.updates += 1
        clock = self.advance_clock(up.agent_pose)
        self.agent_cell = up.agent_cell
        if up.agent_cell_in_map is not None:
            ar, ac = up.agent_cell_in_map
            self._grow(ar, ar, ac, ac)
            self.last_visit[ar, ac] = clock
            for k, (_, lv) in self.pools.items():
                lv[ar // k, ac // k] = clock
        self.max_flat(up.flat, up.value)
        # unique cells: a plain fancy-index increment counts each once
        self.hit_frames.reshape(-1)[up.hit_cells] += 1
        self.clear_frames.reshape(-1)[up.clear_cells] += 1
        return up.stats

    def _grow(self, r0: int, r1: int, c0: int, c1: int) -> None:
        """Widen the touched extent to hold rows r0..r1 and columns c0..c1 (inclusive)."""
        e = self._extent
        if e is None:
            self._extent = [r0, r1 + 1, c0, c1 + 1]
        else:
            e[0], e[1] = min(e[0], r0), max(e[1], r1 + 1)
            e[2], e[3] = min(e[2], c0), max(e[3], c1 + 1)

    def max_flat(self, flat: np.ndarray, value: np.ndarray) -> None:
        """layers.flat[flat] = max(old, value) (flat = (channel·n + row)·n + col), and the same
        in every pooled map."""
        if len(flat) == 0:
            return
        flat = np.ascontiguousarray(flat, dtype=np.int64)
        value = np.ascontiguousarray(value, dtype=np.float32)
        n = self.n
        cell = flat % (n * n)
        rows, cols = cell // n, cell % n
        self._grow(int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max()))
        _max_flat(self.layers.reshape(-1), flat, value, self.n, 1)
        for k, (pool, _) in self.pools.items():
            _max_flat(pool.reshape(-1), flat, value, self.n, k)

    def update(
        self,
        points_map: np.ndarray,
        instance: np.ndarray | None,
        agent_xy_m: tuple[float, float],
        agent_yaw_rad: float | None = None,
    ) -> FrameStats:
        """Add one frame.

        ``points_map``: (N, 3) metres in the map frame (z up, floor z = 0), already limited to
        the depth range along the optical axis (see :func:`project_depth`). ``instance``: (N,)
        instance ids (0 = none) or None. ``agent_xy_m``: the scanner's position (metres);
        ``agent_yaw_rad`` its heading, so turns count on the trajectory clock. Non-finite points
        are dropped.
        """
        return self.apply(
            self.contributions(points_map, instance, agent_xy_m, agent_yaw_rad=agent_yaw_rad)
        )

    # ------------------------------------------------------------------ checkpoint

    def state(self) -> dict[str, np.ndarray]:
        """Everything the map knows, as arrays (``from_state`` rebuilds it; the pooled maps and
        the category lookup are derived and not stored)."""
        lp = self._last_pose
        return {
            "layers": self.layers,
            "last_visit": self.last_visit,
            "hit_frames": self.hit_frames,
            "clear_frames": self.clear_frames,
            "origin_xy_m": np.asarray(self.origin_xy_m, np.float64),
            "updates": np.int64(self.updates),
            "clock": np.float64(self.clock),
            "last_pose": np.array(
                [np.nan] * 3 if lp is None else [lp[0], lp[1], np.nan if lp[2] is None else lp[2]]
            ),  # fmt: skip
            "agent_cell": np.array([-1, -1] if self.agent_cell is None else self.agent_cell),
            "config": np.array(json.dumps(asdict(self.cfg), sort_keys=True)),
        }

    @classmethod
    def from_state(cls, cfg: QualityMapConfig, state) -> QualityMap:
        """The map of a :meth:`state` (e.g. a checkpoint's arrays); ValueError if it was made
        with another configuration or its arrays do not fit it."""
        if str(state["config"]) != json.dumps(asdict(cfg), sort_keys=True):
            raise ValueError("quality map state: made with another QualityMapConfig")
        origin = np.asarray(state["origin_xy_m"], np.float64)
        half = cfg.map_size_m / 2.0
        m = cls(cfg, (float(origin[0]) + half, float(origin[1]) + half))
        layers = np.asarray(state["layers"], np.float32)
        last_visit = np.asarray(state["last_visit"], np.float64)
        if layers.shape != m.layers.shape or last_visit.shape != m.last_visit.shape:
            raise ValueError(f"quality map state: layers {layers.shape} / last visits "
                             f"{last_visit.shape} do not fit the map {m.layers.shape}")  # fmt: skip
        m.origin_xy_m = (float(origin[0]), float(origin[1]))
        m.layers[:] = layers
        m.last_visit[:] = last_visit
        rows, cols = np.nonzero((layers != 0).any(axis=0) | (last_visit != NEVER))
        if len(rows):
            m._grow(int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max()))
        for name in ("hit_frames", "clear_frames"):  # absent from states saved before clearing
            if name in state:
                arr = np.asarray(state[name])
                if arr.shape != (m.n, m.n):
                    raise ValueError(f"quality map state: {name} {arr.shape} does not fit "
                                     f"the map ({m.n}, {m.n})")  # fmt: skip
                getattr(m, name)[:] = arr
        n, c = m.n, m.layers.shape[0]
        for k, (pool, lv) in m.pools.items():
            q = n // k
            pool[:] = layers[:, : q * k, : q * k].reshape(c, q, k, q, k).max(axis=(2, 4))
            lv[:] = last_visit[: q * k, : q * k].reshape(q, k, q, k).max(axis=(1, 3))
        m.updates = int(state["updates"])
        m.clock = float(state["clock"])
        lp = np.asarray(state["last_pose"], np.float64)
        m._last_pose = None if np.isnan(lp[0]) else (
            float(lp[0]), float(lp[1]), None if np.isnan(lp[2]) else float(lp[2]))  # fmt: skip
        ac = np.asarray(state["agent_cell"]).astype(int)
        m.agent_cell = None if ac[0] < 0 else (int(ac[0]), int(ac[1]))
        return m

    # ------------------------------------------------------------------ read-out

    def _trajectory(self, last_visit: np.ndarray) -> np.ndarray:
        age = self.clock - last_visit
        return np.clip(1.0 - age / self.cfg.trajectory_length_steps, 0.0, 1.0).astype(np.float32)

    def _normalised(self, layers: np.ndarray, last_visit: np.ndarray) -> np.ndarray:
        """Raw layers (C−1, h, w) + last visits (h, w) → (C, h, w) float32 in [0, 1].

        Only the obstacle counts and the trajectory need mapping: every other layer holds
        values in [0, 1] by construction (flags of 1, quality scores clipped to [0, 1])."""
        out = np.empty((self.num_channels, *layers.shape[1:]), dtype=np.float32)
        out[:-1] = layers
        np.multiply(layers[OBSTACLE], 1.0 / self.cfg.obstacle_count_threshold, out=out[OBSTACLE])
        np.square(out[OBSTACLE], out=out[OBSTACLE])
        np.minimum(out[OBSTACLE], 1.0, out=out[OBSTACLE])
        out[-1] = self._trajectory(last_visit)
        return out

    def _read_out(self, dtype, fn) -> np.ndarray:
        """(C, H, W) ``dtype``: ``fn(layers, last_visit)`` inside the touched extent, 0 outside
        (where it is 0 for every read-out: empty layers, never-visited cells)."""
        out = np.zeros((self.num_channels, self.n, self.n), dtype=dtype)
        if self._extent is not None:
            r0, r1, c0, c1 = self._extent
            out[:, r0:r1, c0:c1] = fn(self.layers[:, r0:r1, c0:c1], self.last_visit[r0:r1, c0:c1])
        return out

    def channels(self) -> np.ndarray:
        """(C, H, W) float32 in [0, 1]: obstacle normalised min(1, (count/threshold)²)."""
        return self._read_out(np.float32, self._normalised)

    def raw(self) -> np.ndarray:
        """(C, H, W) float32: obstacle as the raw count, trajectory decayed."""

        def raw(layers, last_visit):
            return np.concatenate([layers, self._trajectory(last_visit)[None]])

        return self._read_out(np.float32, raw)

    def to_uint8(self) -> np.ndarray:
        """(C, H, W) uint8 = round(255 × :meth:`channels`) for UInt8MultiArray."""
        return self._read_out(
            np.uint8, lambda lay, lv: np.rint(self._normalised(lay, lv) * 255.0).astype(np.uint8)
        )

    def pooled(self, k: int) -> np.ndarray:
        """(C, H/k, W/k) float32 in [0, 1]: the k×k max-pooled map (k in crop/global pool)."""
        layers, lv = self.pools[k]
        return self._normalised(layers, lv)

    def pooled_uint8(self, k: int | None = None) -> np.ndarray:
        """(C, H/k, W/k) uint8 = round(255 × :meth:`pooled`), k = ``crop_pool`` by default —
        equal to max-pooling :meth:`to_uint8` by k (rounding is monotonic)."""
        return np.rint(self.pooled(k or self.cfg.crop_pool) * 255.0).astype(np.uint8)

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
        crop_lv = np.full((s, s), NEVER, np.float64)
        rs, re = max(r0, 0), min(r0 + s, m)
        cs, ce = max(c0, 0), min(c0 + s, m)
        if rs < re and cs < ce:
            crop_layers[:, rs - r0 : re - r0, cs - c0 : ce - c0] = layers[:, rs:re, cs:ce]
            crop_lv[rs - r0 : re - r0, cs - c0 : ce - c0] = lv[rs:re, cs:ce]
        return np.concatenate(
            [self.pooled(cfg.global_pool), self._normalised(crop_layers, crop_lv)], axis=0
        )

    def cleared(self) -> np.ndarray:
        """(H, W) bool: cells whose obstacle evidence later frames outweighed — cleared (floor
        seen, no band point) in ≥ ``clear_min_frames`` frames and in more than ``clear_ratio``
        × the frames that hit them. All False when clearing is off."""
        cfg = self.cfg
        if cfg.clear_min_frames <= 0:
            return np.zeros((self.n, self.n), bool)
        c = self.clear_frames
        return (c >= cfg.clear_min_frames) & (c > cfg.clear_ratio * self.hit_frames)

    def occupancy(self) -> GridMap:
        """Occupancy grid: occupied where a frame had ≥ occupied_min_count points in the
        obstacle band (min_height_m .. obstacle_max_height_m) unless later frames
        :meth:`cleared` it, free where explored, unknown elsewhere."""
        data = np.full((self.n, self.n), UNKNOWN, dtype=np.int8)
        data[self.layers[EXPLORATION] > 0] = FREE
        occupied = self.layers[OBSTACLE] >= self.cfg.occupied_min_count
        if self.cfg.clear_min_frames > 0:
            occupied &= ~self.cleared()
        data[occupied] = OCCUPIED
        return GridMap(data, self.cfg.cell_size_m, self.origin_xy_m)


def max_pool(a: np.ndarray, k: int) -> np.ndarray:
    """(C, H, W) → (C, H/k, W/k): k × k max-pooling (any dtype)."""
    c, h, w = a.shape
    return a.reshape(c, h // k, k, w // k, k).max(axis=(2, 4))


def observation_from_channels(
    channels: np.ndarray, agent_cell: tuple[int, int], crop_pool: int, global_pool: int,
    cells: int,
) -> np.ndarray:  # fmt: skip
    """:meth:`QualityMap.observation` rebuilt from the published map: ``channels`` (C, n, n)
    uint8 (:meth:`QualityMap.to_uint8`) or float in [0, 1], ``agent_cell`` (row, col) of the
    full map. Equal to the map's own observation up to the uint8 rounding, because every
    channel's normalisation is monotonic and so commutes with max-pooling."""
    ch = np.asarray(channels)
    scale = 255.0 if ch.dtype == np.uint8 else 1.0
    C, n, _ = ch.shape
    if n % global_pool or n % crop_pool or n // global_pool != cells:
        raise ValueError(f"observation: map of {n} cells, pools {crop_pool}/{global_pool} and "
                         f"{cells} observation cells do not fit")  # fmt: skip
    glob = max_pool(ch, global_pool).astype(np.float32) / scale
    pooled = max_pool(ch, crop_pool)
    m = n // crop_pool
    s = cells
    r0, c0 = agent_cell[0] // crop_pool - s // 2, agent_cell[1] // crop_pool - s // 2
    crop = np.zeros((C, s, s), np.float32)
    rs, re = max(r0, 0), min(r0 + s, m)
    cs, ce = max(c0, 0), min(c0 + s, m)
    if rs < re and cs < ce:
        crop[:, rs - r0 : re - r0, cs - c0 : ce - c0] = pooled[:, rs:re, cs:ce] / scale
    return np.concatenate([glob, crop], axis=0)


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
