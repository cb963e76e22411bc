"""Costmap: occupancy grid → per-cell traversal penalties, updated locally as the map changes.

Penalty per cell (float64, the ``pen`` of :mod:`.grid_graph`):
  * ``inf`` — an obstacle (occupancy ≥ threshold, or marked by recovery), or a cell whose centre
    is within ``robot_radius_m + safety_margin_m`` of an obstacle cell's edge (hard inflation:
    the robot's centre may not go there);
  * ``inflation_cost · (1 − x)`` across the soft band beyond that, x = 0…1 over
    ``inflation_band_m`` (keeps paths off walls without forbidding narrow doors);
  * plus ``unknown_cost`` on unknown (−1) cells, so exploration can plan through unknown space
    and the path is re-costed as the space becomes known;
  * plus ``unknown_footprint_cost`` on known cells within ``robot_radius_m + safety_margin_m``
    of an unknown cell (the footprint would sweep space never seen: the camera's blind zone).

With ``map_edge_is_obstacle`` the ring of cells just outside the grid counts as obstacle cells
(inflated like any other): nothing beyond the edge can ever be mapped.

A map update recomputes only a window around the cells whose class (free / unknown / obstacle)
changed and returns the cells whose penalty changed, which is what D* Lite consumes.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import distance_transform_edt

from scanbot_common.core.grid import GridMap
from scanbot_navigation.config import CostmapConfig

#: Above this fraction of the grid in the changed bounding box, recompute everything.
FULL_RECOMPUTE_FRACTION = 0.25


class Costmap:
    """Penalties for one grid geometry. ``pen``: (H, W) float64; ``blocked``: pen == inf."""

    def __init__(self, cfg: CostmapConfig, grid: GridMap):
        self.cfg = cfg
        self.resolution_m = grid.resolution_m
        self.origin_xy_m = grid.origin_xy_m
        self.origin_yaw_rad = grid.origin_yaw_rad
        self.frame_id = grid.frame_id
        self.shape = grid.data.shape
        self.grid = grid
        self.extra_obstacles = np.zeros(self.shape, bool)
        self._blocked_m = cfg.robot_radius_m + cfg.safety_margin_m + 0.5 * grid.resolution_m
        #: Reach of an obstacle's influence, in cells (hard zone + soft band, rounded up).
        self.reach_cells = (
            int(math.ceil((self._blocked_m + cfg.inflation_band_m) / grid.resolution_m)) + 1
        )
        self._cls = self._classes(grid.data)
        self.pen = self._penalties(self._cls, (True, True, True, True))

    # ---------------------------------------------------------------- geometry
    def matches(self, grid: GridMap) -> bool:
        """Same size, resolution, origin and frame (else a new Costmap and a new search)."""
        return (
            grid.data.shape == self.shape
            and grid.resolution_m == self.resolution_m
            and grid.origin_xy_m == self.origin_xy_m
            and grid.origin_yaw_rad == self.origin_yaw_rad
            and grid.frame_id == self.frame_id
        )

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        rc = self.grid.world_to_cell(np.array([[x, y]]))[0]
        return int(rc[0]), int(rc[1])

    def cell_to_world(self, rc: np.ndarray) -> np.ndarray:
        """(N, 2) (row, col) → (N, 2) metres (cell centres)."""
        return self.grid.cell_to_world(rc)

    def is_obstacle(self, rc) -> bool:
        """The cell itself is an obstacle (not merely inflated)."""
        return bool(self._cls[rc[0], rc[1]] == 2)

    def in_bounds(self, rc) -> bool:
        return 0 <= rc[0] < self.shape[0] and 0 <= rc[1] < self.shape[1]

    # ---------------------------------------------------------------- costs
    def _classes(self, data: np.ndarray) -> np.ndarray:
        """(H, W) int8: 0 free, 1 unknown, 2 obstacle."""
        cls = np.zeros(data.shape, np.int8)
        cls[data < 0] = 1
        cls[data >= self.cfg.occupied_threshold] = 2
        cls[self.extra_obstacles] = 2
        return cls

    def _penalties(self, cls: np.ndarray, edges: tuple[bool, bool, bool, bool]) -> np.ndarray:
        """Penalties of a window of the grid; ``edges``: whether its (top, bottom, left, right)
        side is the grid's edge (with ``map_edge_is_obstacle``, an obstacle lies beyond it)."""
        cfg = self.cfg
        occ = cls == 2
        pad = [int(e and cfg.map_edge_is_obstacle) for e in edges]
        if any(pad):
            t, b, left, right = pad
            occ_p = np.pad(occ, ((t, b), (left, right)), constant_values=True)
            H, W = occ_p.shape
            dist = distance_transform_edt(~occ_p)[t : H - b, left : W - right] * self.resolution_m
        elif occ.any():
            dist = distance_transform_edt(~occ) * self.resolution_m
        else:
            dist = np.full(cls.shape, np.inf)
        pen = np.zeros(cls.shape, np.float64)
        if cfg.inflation_band_m > 0 and cfg.inflation_cost > 0:
            x = (dist - self._blocked_m) / cfg.inflation_band_m
            band = (x >= 0) & (x < 1)
            pen[band] = cfg.inflation_cost * (1.0 - x[band])
        unknown = cls == 1
        if cfg.unknown_is_blocked:
            pen[unknown] = np.inf
        else:
            pen[unknown] += cfg.unknown_cost
            if cfg.unknown_footprint_cost > 0 and unknown.any():
                near = distance_transform_edt(~unknown) * self.resolution_m <= self._blocked_m
                pen[near & ~unknown] += cfg.unknown_footprint_cost
        pen[occ | (dist <= self._blocked_m)] = np.inf
        return pen

    def update(self, grid: GridMap) -> tuple[np.ndarray, np.ndarray]:
        """Take a new grid of the same geometry; returns (rows, cols) of cells whose pen changed."""
        if not self.matches(grid):
            raise ValueError("Costmap.update: grid geometry changed; build a new Costmap")
        self.grid = grid
        return self._refresh(self._classes(grid.data))

    def add_obstacles(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mark cells as obstacles (recovery after a collision); returns the changed cells."""
        rows = np.asarray(rows, np.int64)
        cols = np.asarray(cols, np.int64)
        ok = (rows >= 0) & (rows < self.shape[0]) & (cols >= 0) & (cols < self.shape[1])
        self.extra_obstacles[rows[ok], cols[ok]] = True
        return self._refresh(self._classes(self.grid.data))

    def clear_obstacles(self) -> tuple[np.ndarray, np.ndarray]:
        """Forget the recovery obstacles; returns the changed cells."""
        if not self.extra_obstacles.any():
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        self.extra_obstacles[:] = False
        return self._refresh(self._classes(self.grid.data))

    def _refresh(self, cls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = np.nonzero(cls != self._cls)
        if len(rows) == 0:
            return rows, cols
        H, W = self.shape
        R = self.reach_cells
        r0, r1 = max(0, rows.min() - R), min(H, rows.max() + R + 1)
        c0, c1 = max(0, cols.min() - R), min(W, cols.max() + R + 1)
        self._cls = cls
        if (r1 - r0) * (c1 - c0) > FULL_RECOMPUTE_FRACTION * H * W:
            new = self._penalties(cls, (True, True, True, True))
            rows, cols = np.nonzero(new != self.pen)
            self.pen = new
            return rows, cols
        # Obstacles further than R from the output window cannot change it: pad the input by R.
        i0, i1 = max(0, r0 - R), min(H, r1 + R)
        j0, j1 = max(0, c0 - R), min(W, c1 + R)
        edges = (i0 == 0, i1 == H, j0 == 0, j1 == W)
        win = self._penalties(cls[i0:i1, j0:j1], edges)[r0 - i0 : r1 - i0, c0 - j0 : c1 - j0]
        old = self.pen[r0:r1, c0:c1]
        dr, dc = np.nonzero(win != old)
        old[dr, dc] = win[dr, dc]
        return dr + r0, dc + c0
