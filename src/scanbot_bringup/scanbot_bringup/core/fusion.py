"""One frame into every map: the perception pipeline (pose → TSDF, object map) plus the
quality map — what the in-process runner and the offline ``replay`` use. The ROS graph runs the
same :class:`~scanbot_perception.core.pipeline.PerceptionPipeline` inside the ``slam_fusion``
node and the same :class:`~scanbot_perception.core.quality_map.QualityMap` inside the
``quality_map`` node."""

from __future__ import annotations

import numpy as np

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.config import PoseConfig, QualityMapConfig, TSDFConfig
from scanbot_perception.core.pipeline import PerceptionPipeline
from scanbot_perception.core.pose import PoseEstimate
from scanbot_perception.core.quality_map import QualityMap


class Fusion:
    """``pose_mode``: 'gt' (trust the given T_map_base) or 'slam' (KISS-ICP on odometry)."""

    def __init__(
        self,
        pose_mode: str,
        T_base_camera: np.ndarray,
        start_xy_m: tuple[float, float],
        categories: dict[int, str],
        tsdf_voxel_m: float = 0.03,
        tsdf_block_count: int = 30000,
    ):
        if pose_mode not in ("gt", "slam"):
            raise ValueError(f"pose_mode: 'gt' or 'slam', got {pose_mode!r}")
        self.pose_mode = pose_mode
        self.pipeline = PerceptionPipeline(
            T_base_camera,
            PoseConfig(mode="external" if pose_mode == "gt" else "odometry_icp"),
            TSDFConfig(voxel_size_m=tsdf_voxel_m, block_count=tsdf_block_count),
        )
        self.tsdf, self.objects = self.pipeline.tsdf, self.pipeline.objects
        self.qmap = QualityMap(QualityMapConfig(), start_xy_m)
        self.qmap.set_categories(categories)
        self.T_map_base = None

    @property
    def frames(self) -> int:
        return self.pipeline.frames

    @property
    def degraded_frames(self) -> int:
        return self.pipeline.degraded_frames

    def add_frame(
        self,
        depth_m: np.ndarray,
        instance_ids: np.ndarray | None,
        intr: CameraIntrinsics,
        T_odom_base: np.ndarray | None = None,
        T_map_base: np.ndarray | None = None,
    ) -> PoseEstimate:
        """Fuse one (H, W) depth frame (metres, NaN invalid) with its instance ids.

        'gt' mode needs ``T_map_base``; 'slam' mode needs ``T_odom_base`` (the odometry at the
        frame's stamp).
        """
        if self.pose_mode == "gt" and T_map_base is None:
            raise ValueError("T_map_base: required in 'gt' pose mode")
        if self.pose_mode == "slam" and T_odom_base is None:
            raise ValueError("T_odom_base: required in 'slam' pose mode")
        T = T_map_base if self.pose_mode == "gt" else T_odom_base
        out = self.pipeline.process(depth_m, intr, T, instance_ids)
        self.T_map_base = out.estimate.T_map_base
        self.qmap.update(out.points_map, out.instances, tuple(self.T_map_base[:2, 3]))
        return out.estimate
