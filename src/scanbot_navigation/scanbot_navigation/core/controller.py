"""Path following: turn in place towards the look-ahead point, then drive while steering.

Reference thresholds (§4.4): rotate while the heading error exceeds 30°, arrive within 0.3 m.
Pure function of the pose and the path; stuck detection and replanning live in the navigator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scanbot_common.core.transforms import wrap_angle
from scanbot_navigation.config import ControllerConfig


@dataclass(frozen=True)
class Command:
    """Velocity command (m/s forward, rad/s CCW) and the follower's phase."""

    linear_mps: float
    angular_radps: float
    #: 'turn' (in place), 'drive', 'align' (final yaw), 'arrived'
    phase: str


class PathFollower:
    """Follows an (M, 2) map-frame path (metres). Keeps the progress index along the path."""

    def __init__(self, cfg: ControllerConfig | None = None):
        self.cfg = cfg or ControllerConfig()
        self.path = np.zeros((0, 2))
        self._i = 0

    def set_path(self, path_xy: np.ndarray) -> None:
        """A new path (e.g. after a replan); progress restarts at the point nearest the robot."""
        path_xy = np.asarray(path_xy, np.float64).reshape(-1, 2)
        if not np.isfinite(path_xy).all():
            raise ValueError("path: contains NaN or inf")
        self.path = path_xy
        self._i = 0

    def _lookahead(self, x: float, y: float) -> np.ndarray:
        """The point ``lookahead_m`` along the path past the robot's projection onto it."""
        p = self.path
        if len(p) == 1:
            return p[0]
        # Project onto the segments near the current progress only (forward window), so a
        # path that doubles back near the robot does not make it skip ahead.
        j0 = self._i
        j1 = min(len(p) - 1, j0 + 60)
        a, b = p[j0:j1], p[j0 + 1 : j1 + 1]
        ab = b - a
        L2 = np.maximum((ab**2).sum(axis=1), 1e-12)
        t = np.clip(((x - a[:, 0]) * ab[:, 0] + (y - a[:, 1]) * ab[:, 1]) / L2, 0.0, 1.0)
        q = a + t[:, None] * ab
        k = int(np.argmin(np.hypot(q[:, 0] - x, q[:, 1] - y)))
        self._i = j0 + k
        point, left, i = q[k], self.cfg.lookahead_m, self._i
        while i < len(p) - 1:
            seg = p[i + 1] - point
            d = float(np.hypot(*seg))
            if d >= left:
                return point + seg * (left / d)
            left -= d
            point = p[i + 1]
            i += 1
        return p[-1]

    def command(
        self,
        x: float,
        y: float,
        yaw: float,
        goal_yaw: float | None = None,
        goal_xy=None,
        aligning: bool = False,
    ) -> Command:
        """Velocity towards the path's end; ``goal_yaw`` (rad) to align to after arriving.

        Arrival: within ``arrival_radius_m`` of ``goal_xy`` (default: the path's end; the
        navigator passes the true goal when the path ends at a nearby substitute cell), or at
        the path's end itself. ``aligning``: the previous command was ``align``; the robot then
        stays arrived within ``arrival_radius_m + arrival_hysteresis_m``.
        """
        cfg = self.cfg
        if len(self.path) == 0:
            return Command(0.0, 0.0, "arrived")
        ex, ey = self.path[-1]
        gx, gy = (ex, ey) if goal_xy is None else goal_xy
        radius = cfg.arrival_radius_m + (cfg.arrival_hysteresis_m if aligning else 0.0)
        at_end = math.hypot(ex - x, ey - y) <= min(0.05, cfg.arrival_radius_m)
        if at_end or math.hypot(gx - x, gy - y) <= radius:
            if goal_yaw is None or not cfg.align_goal_yaw:
                return Command(0.0, 0.0, "arrived")
            err = wrap_angle(goal_yaw - yaw)
            if abs(err) <= cfg.goal_yaw_tolerance_rad:
                return Command(0.0, 0.0, "arrived")
            return Command(0.0, self._turn_rate(err), "align")
        tx, ty = self._lookahead(x, y)
        err = wrap_angle(math.atan2(ty - y, tx - x) - yaw)
        if abs(err) > cfg.heading_tolerance_rad:
            return Command(0.0, self._turn_rate(err), "turn")
        # Slow down with the heading error so the robot stays on the path around bends.
        v = cfg.max_linear_mps * max(0.2, math.cos(err))
        w = float(np.clip(cfg.k_heading * err, -cfg.max_angular_radps, cfg.max_angular_radps))
        return Command(v, w, "drive")

    def _turn_rate(self, err: float) -> float:
        cfg = self.cfg
        w = float(np.clip(cfg.k_heading * err, -cfg.max_angular_radps, cfg.max_angular_radps))
        # A floor on the in-place rate, or the last degrees take forever.
        return math.copysign(max(abs(w), 0.3 * cfg.max_angular_radps), err)
