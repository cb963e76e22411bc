"""The interface every local (next-best-view) policy implements: greedy and learned.

At each local step a policy sees a :class:`LocalObservation` (the instance object map, the
occupancy grid, the robot pose and the current ROI) and returns an :class:`NbvDecision`: a view
pose to drive to, or STOP (``view is None``) when no view is worth the travel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from scanbot_common.core.grid import GridMap


@dataclass(frozen=True)
class Candidate:
    """One candidate viewpoint: pose in the map frame, target object, feasibility, score."""

    xy_yaw: tuple[float, float, float]
    instance: int
    feasible: bool
    gain: float = 0.0
    score: float = 0.0
    why_infeasible: str = ""


@dataclass(frozen=True)
class NbvDecision:
    view: tuple[float, float, float] | None
    candidates: tuple[Candidate, ...] = ()
    selected_objects: tuple[int, ...] = ()
    info: dict = field(default_factory=dict)

    @property
    def stop(self) -> bool:
        return self.view is None


@dataclass(frozen=True)
class LocalObservation:
    """``object_map``: a ``scanbot_perception.core.object_map.ObjectMap``;
    ``occupancy``: −1 unknown, 0..100 (≥ 50 obstacle); ``pose_xy_yaw``: robot in the map frame;
    ``roi_xy``: the current region of interest (map frame, metres)."""

    object_map: object
    occupancy: GridMap
    pose_xy_yaw: tuple[float, float, float]
    roi_xy: tuple[float, float]


@dataclass(frozen=True)
class ObjectMapView:
    """The object map as received over ROS (``/scanbot/object_map``): voxel ``centres_m``
    (N, 3) metres, ``instance`` (N,) ids and best ``quality`` (N,) in [0, 1]. It offers the
    read-only interface of ``scanbot_perception.core.object_map.ObjectMap`` the policies use."""

    centres_m: np.ndarray
    instance: np.ndarray
    quality: np.ndarray

    def __post_init__(self):
        n = len(self.centres_m)
        if np.shape(self.centres_m) != (n, 3) or len(self.instance) != n or len(self.quality) != n:
            raise ValueError("ObjectMapView: centres (N, 3), instance (N,), quality (N,) needed")

    @property
    def size(self) -> int:
        return len(self.centres_m)

    def centres(self) -> np.ndarray:
        return np.asarray(self.centres_m, dtype=np.float64)


class LocalPolicy(Protocol):
    name: str

    def reset(self, seed: int) -> None: ...

    def select(self, obs: LocalObservation) -> NbvDecision: ...


def object_centres_and_sizes(object_map) -> dict[int, tuple[np.ndarray, int, np.ndarray]]:
    """Per instance: (centroid (3,), voxel count, (2, 3) axis-aligned bounds) of its voxels."""
    n = object_map.size
    if n == 0:
        return {}
    centres = object_map.centres()
    inst = object_map.instance[:n]
    out = {}
    for i in np.unique(inst).tolist():
        c = centres[inst == i]
        out[int(i)] = (c.mean(axis=0), len(c), np.stack([c.min(axis=0), c.max(axis=0)]))
    return out
