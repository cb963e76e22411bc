"""A 2D occupancy grid with its geometry, the numpy twin of nav_msgs/OccupancyGrid."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

FREE, OCCUPIED, UNKNOWN = 0, 100, -1


@dataclass
class GridMap:
    """Row-major int8 grid: ``data[row, col]``, row = y index, col = x index.

    Values: −1 unknown, 0..100 occupancy probability in percent. ``origin_xy_m`` is the map-frame
    position of the corner of cell (0, 0) and ``origin_yaw_rad`` its rotation about +z.
    """

    data: np.ndarray
    resolution_m: float
    origin_xy_m: tuple[float, float] = (0.0, 0.0)
    origin_yaw_rad: float = 0.0
    frame_id: str = "map"
    _checked: bool = field(default=False, repr=False)

    def __post_init__(self):
        data = np.asarray(self.data)
        if data.ndim != 2:
            raise ValueError(f"OccupancyGrid.data: expected a 2-D grid, got shape {data.shape}")
        if data.shape[0] == 0 or data.shape[1] == 0:
            raise ValueError(f"OccupancyGrid.info: zero size grid {data.shape}")
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(
                f"OccupancyGrid.info.resolution: must be positive, got {self.resolution_m}"
            )
        if not all(math.isfinite(v) for v in (*self.origin_xy_m, self.origin_yaw_rad)):
            raise ValueError("OccupancyGrid.info.origin: contains NaN or inf")
        if data.dtype != np.int8:
            if data.size and (data.min() < -128 or data.max() > 127):
                raise ValueError("OccupancyGrid.data: values outside int8")
            data = data.astype(np.int8)
        bad = (data < -1) | (data > 100)
        if bad.any():
            raise ValueError(
                f"OccupancyGrid.data: {int(bad.sum())} values outside −1..100 "
                f"(e.g. {int(data[bad][0])})"
            )
        self.data = data
        self.origin_xy_m = (float(self.origin_xy_m[0]), float(self.origin_xy_m[1]))

    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) map-frame metres → (N, 2) int (row, col); may lie outside the grid."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2) - self.origin_xy_m
        c, s = math.cos(self.origin_yaw_rad), math.sin(self.origin_yaw_rad)
        gx = c * xy[:, 0] + s * xy[:, 1]
        gy = -s * xy[:, 0] + c * xy[:, 1]
        return np.stack(
            [np.floor(gy / self.resolution_m), np.floor(gx / self.resolution_m)], axis=1
        ).astype(np.int64)

    def cell_to_world(self, rc: np.ndarray) -> np.ndarray:
        """(N, 2) (row, col) → (N, 2) map-frame metres of the cell centres."""
        rc = np.asarray(rc, dtype=np.float64).reshape(-1, 2)
        gx = (rc[:, 1] + 0.5) * self.resolution_m
        gy = (rc[:, 0] + 0.5) * self.resolution_m
        c, s = math.cos(self.origin_yaw_rad), math.sin(self.origin_yaw_rad)
        return np.stack(
            [c * gx - s * gy + self.origin_xy_m[0], s * gx + c * gy + self.origin_xy_m[1]], axis=1
        )

    def in_bounds(self, rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(rc).reshape(-1, 2)
        return (
            (rc[:, 0] >= 0) & (rc[:, 0] < self.height) & (rc[:, 1] >= 0) & (rc[:, 1] < self.width)
        )
