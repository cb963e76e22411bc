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
        p = self.path
        d = np.hypot(p[:, 0] - x, p[:, 1] - y)
        # Progress only moves forward, within a window, so a path that doubles back near the
        # robot does not make it skip ahead.
        window = d[self._i : self._i + 50]
        self._i += int(np.argmin(window))
        beyond = np.nonzero(d[self._i :] > self.cfg.lookahead_m)[0]
        return p[self._i + beyond[0]] if len(beyond) else p[-1]

    def command(self, x: float, y: float, yaw: float, goal_yaw: float | None = None) -> Command:
        """Velocity towards the path's end; ``goal_yaw`` (rad) to align to after arriving."""
        cfg = self.cfg
        if len(self.path) == 0:
            return Command(0.0, 0.0, "arrived")
        gx, gy = self.path[-1]
        if math.hypot(gx - x, gy - y) <= cfg.arrival_radius_m:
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
