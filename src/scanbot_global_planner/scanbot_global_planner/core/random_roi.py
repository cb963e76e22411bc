"""Random ROI baseline (the sanity floor): a uniformly random cell in the egocentric window.

The window is the learned policy's action space: an axis-aligned offset of up to
``half_window_m`` per axis from the robot (±6 m in the reference). Cells known to be obstacles
and goals near earlier failures are resampled; unknown cells are allowed (the navigator treats
unknown space as traversable at a cost).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scanbot_global_planner.core.interface import (
    GlobalObservation,
    RoiGoal,
    near_failed,
    obstacle_mask,
)


@dataclass(frozen=True)
class RandomRoiConfig:
    half_window_m: float = 6.0
    """Half side of the egocentric window the goal is drawn from."""
    max_tries: int = 200
    """Draws before giving up (returns None)."""
    blacklist_radius_m: float = 0.5
    min_goal_distance_m: float = 0.5

    def __post_init__(self):
        if not (math.isfinite(self.half_window_m) and self.half_window_m > 0):
            raise ValueError(f"half_window_m: must be positive, got {self.half_window_m}")
        if self.max_tries < 1:
            raise ValueError(f"max_tries: must be ≥ 1, got {self.max_tries}")


class RandomRoiPolicy:
    name = "random"

    def __init__(self, cfg: RandomRoiConfig | None = None, seed: int = 0):
        self.cfg = cfg or RandomRoiConfig()
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def memory(self) -> dict:
        """The generator's state (JSON-able): a respawned node draws on where it stopped."""
        return {"rng": self.rng.bit_generator.state}

    def restore_memory(self, memory: dict) -> None:
        state = memory.get("rng") if isinstance(memory, dict) else None
        if not isinstance(state, dict) or state.get("bit_generator") != "PCG64":
            raise ValueError("policy memory: 'rng' must be a PCG64 generator state")
        rng = np.random.default_rng()
        try:
            rng.bit_generator.state = state
        except (TypeError, KeyError) as exc:
            raise ValueError(f"policy memory: 'rng' is not a usable PCG64 state: {exc}") from exc
        self.rng = rng

    def select(self, obs: GlobalObservation) -> RoiGoal | None:
        grid = obs.occupancy
        x0, y0, _ = obs.pose_xy_yaw
        blocked = obstacle_mask(grid)
        h = self.cfg.half_window_m
        for _ in range(self.cfg.max_tries):
            xy = (x0 + self.rng.uniform(-h, h), y0 + self.rng.uniform(-h, h))
            if math.hypot(xy[0] - x0, xy[1] - y0) < self.cfg.min_goal_distance_m:
                continue
            rc = grid.world_to_cell(np.array(xy))
            if not grid.in_bounds(rc)[0] or blocked[rc[0, 0], rc[0, 1]]:
                continue
            if near_failed(xy, obs.failed_goals_xy, self.cfg.blacklist_radius_m):
                continue
            return RoiGoal((float(xy[0]), float(xy[1])), self.name)
        return None
