"""Differential-drive base with a disc footprint that slides along, never through, obstacles.

Collision geometry: the xy rectangles of every scene box the body can reach (z below the robot
height). A move is integrated along its arc in substeps ≤ ``max_substep_m``; after each substep
penetrations are resolved by pushing the disc out along the contact normal (sliding), and a
substep that still penetrates is undone. Rotation never collides (the footprint is a disc).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scanbot_common.core.transforms import wrap_angle

#: Resolved positions keep at least this gap to every rectangle (metres).
SKIN_M = 1e-4


@dataclass(frozen=True)
class MoveResult:
    x_m: float
    y_m: float
    yaw_rad: float
    #: distance actually travelled and yaw actually turned in this move
    distance_m: float
    turn_rad: float
    collided: bool


def penetration_m(rects: np.ndarray, x: float, y: float, radius_m: float) -> float:
    """Largest depth (metres, ≥ 0) by which a disc at (x, y) overlaps any rectangle."""
    if len(rects) == 0:
        return 0.0
    qx = np.clip(x, rects[:, 0], rects[:, 2])
    qy = np.clip(y, rects[:, 1], rects[:, 3])
    d = np.hypot(qx - x, qy - y)
    inside = (x > rects[:, 0]) & (x < rects[:, 2]) & (y > rects[:, 1]) & (y < rects[:, 3])
    pen = np.where(inside, radius_m + 1.0, radius_m - d)
    return float(max(0.0, pen.max()))


class DiffDriveBase:
    """Kinematic diff-drive base over a fixed set of (N, 4) obstacle rectangles [x0, y0, x1, y1]."""

    def __init__(self, rects: np.ndarray, radius_m: float, max_substep_m: float = 0.02):
        self.rects = np.ascontiguousarray(np.asarray(rects, dtype=np.float64).reshape(-1, 4))
        self.radius_m = float(radius_m)
        self.max_substep_m = float(max_substep_m)

    def _resolve(self, rects, x, y):
        """Push (x, y) out of the rectangles; (x, y, ok, pushed)."""
        r = self.radius_m
        pushed = False
        for _ in range(4):
            if len(rects) == 0:
                return x, y, True, pushed
            qx = np.clip(x, rects[:, 0], rects[:, 2])
            qy = np.clip(y, rects[:, 1], rects[:, 3])
            dx, dy = x - qx, y - qy
            d = np.hypot(dx, dy)
            hit = d < r + SKIN_M * 0.5
            if not hit.any():
                return x, y, True, pushed
            if (d[hit] < 1e-9).any():
                return x, y, False, True  # centre inside a box: cannot resolve
            k = int(np.argmin(np.where(hit, d, np.inf)))
            push = r + SKIN_M - d[k]
            x += dx[k] / d[k] * push
            y += dy[k] / d[k] * push
            pushed = True
        ok = penetration_m(rects, x, y, r) == 0.0
        return x, y, ok, pushed

    def move(
        self, x: float, y: float, yaw: float, v_mps: float, w_radps: float, dt_s: float
    ) -> MoveResult:
        """Integrate (v, ω) for ``dt_s`` from (x, y, yaw) with collisions resolved."""
        dist = abs(v_mps) * dt_s
        n = max(1, int(math.ceil(dist / self.max_substep_m)))
        reach = dist + self.radius_m + 0.05
        R = self.rects
        near = R[
            (R[:, 0] < x + reach)
            & (R[:, 2] > x - reach)
            & (R[:, 1] < y + reach)
            & (R[:, 3] > y - reach)
        ]
        ds = v_mps * dt_s / n
        dth = w_radps * dt_s / n
        collided = False
        travelled = 0.0
        for _ in range(n):
            mid = yaw + 0.5 * dth
            nx, ny = x + ds * math.cos(mid), y + ds * math.sin(mid)
            if ds != 0.0:
                nx, ny, ok, pushed = self._resolve(near, nx, ny)
                collided |= pushed or not ok
                if ok:
                    travelled += math.hypot(nx - x, ny - y)
                    x, y = nx, ny
            yaw += dth
        return MoveResult(x, y, wrap_angle(yaw), travelled, w_radps * dt_s, collided)
