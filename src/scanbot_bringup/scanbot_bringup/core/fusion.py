"""The in-process runner's fusion: :class:`~scanbot_perception.core.fusion.Fusion` (the
perception pipeline plus the quality map, in scanbot_perception so the local policy's training
environment shares it) and the quality-map size of a generated scene."""

from __future__ import annotations

from scanbot_perception.config import map_size_for_extent
from scanbot_perception.core.fusion import PIPELINE_POSE_MODE, Fusion, is_slam
from scanbot_sim_bridge.core.scene import scene_extent_m


def map_size_for_scene(scene, margin_m: float = 1.0) -> float:
    """Quality-map side (metres) for a scene: the smallest 12 m multiple ≥ 36 m whose half
    covers the scene's bounds seen from its start plus ``margin_m``
    (:func:`~scanbot_perception.config.map_size_for_extent`). Generated seeds 100000–100009:
    36 m for the small houses, up to 48 m medium, 60 m large, 96 m extra-large."""
    return map_size_for_extent(scene_extent_m(scene), margin_m)


__all__ = ["PIPELINE_POSE_MODE", "Fusion", "is_slam", "map_size_for_scene", "scene_extent_m"]
