"""The interface every global (region-of-interest) policy implements: classical and learned.

A policy sees a :class:`GlobalObservation` (the occupancy grid, the robot pose, optionally the
2D quality map) and returns a :class:`RoiGoal` in the map frame, or None when it has nothing
left to propose. The mission, the in-process runner and the ``global_policy`` node call only
this interface.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from scanbot_common.core.grid import GridMap


@dataclass(frozen=True)
class GlobalObservation:
    """What a global policy sees at one decision.

    ``occupancy``: −1 unknown, 0..100 occupancy (≥ 50 counts as an obstacle).
    ``pose_xy_yaw``: robot pose in the map frame (m, m, rad).
    ``quality_map``: (C, H, W) uint8 quality-map channels or None; ``channel_names`` its layout.
    ``failed_goals_xy``: goals the navigator could not reach this episode (map frame, m).
    ``policy_input``: (2C, S, S) float32 in [0, 1], the quality map's policy observation
    (:meth:`~scanbot_perception.core.quality_map.QualityMap.observation`) when the caller holds
    the map itself; a learned policy otherwise builds it from ``quality_map``.
    ``quality_origin_xy_m``, ``quality_cell_m``: the geometry of ``quality_map`` (the quality
    map's grid; None = the occupancy grid's).
    """

    occupancy: GridMap
    pose_xy_yaw: tuple[float, float, float]
    quality_map: np.ndarray | None = None
    channel_names: tuple[str, ...] = ()
    failed_goals_xy: tuple[tuple[float, float], ...] = ()
    policy_input: np.ndarray | None = None
    quality_origin_xy_m: tuple[float, float] | None = None
    quality_cell_m: float | None = None


@dataclass(frozen=True)
class RoiGoal:
    """A region of interest: its centre in the map frame and why it was chosen."""

    xy_m: tuple[float, float]
    source: str
    score: float = 0.0
    info: dict = field(default_factory=dict)


def observation_of_map(qmap, pose_xy_yaw, failed_goals_xy=()) -> GlobalObservation:
    """What a caller holding the :class:`~scanbot_perception.core.quality_map.QualityMap`
    itself (the in-process runner, both decision environments) gives a policy: its occupancy
    grid, its policy input at the pose, and the map max-pooled by ``crop_pool`` with its
    geometry (what the candidate search reads)."""
    k = qmap.cfg.crop_pool
    return GlobalObservation(
        qmap.occupancy(), tuple(pose_xy_yaw), qmap.pooled_uint8(k), qmap.names,
        tuple(failed_goals_xy), policy_input=qmap.observation(tuple(pose_xy_yaw[:2])),
        quality_origin_xy_m=qmap.origin_xy_m, quality_cell_m=qmap.cfg.cell_size_m * k,
    )  # fmt: skip


class GlobalPolicy(Protocol):
    name: str

    def reset(self, seed: int) -> None:
        """Start a new episode (clears memory, reseeds any randomness)."""

    def select(self, obs: GlobalObservation) -> RoiGoal | None:
        """The next ROI, or None when the policy has nothing left to propose."""


def obstacle_mask(grid: GridMap, occupied_threshold: int = 50) -> np.ndarray:
    """(H, W) bool: known cells with occupancy ≥ ``occupied_threshold``."""
    return grid.data >= occupied_threshold


def free_mask(grid: GridMap, occupied_threshold: int = 50) -> np.ndarray:
    """(H, W) bool: known cells below the occupancy threshold."""
    return (grid.data >= 0) & (grid.data < occupied_threshold)


def near_failed(xy, failed, radius_m: float) -> bool:
    """True when ``xy`` lies within ``radius_m`` of a goal that already failed."""
    if not failed:
        return False
    f = np.asarray(failed, dtype=np.float64).reshape(-1, 2)
    return bool(np.min(np.hypot(f[:, 0] - xy[0], f[:, 1] - xy[1])) < radius_m)
