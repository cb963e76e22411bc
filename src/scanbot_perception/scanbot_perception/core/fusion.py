"""One frame into every map: the perception pipeline (pose → TSDF, object map) plus the
quality map — what the in-process runner, the offline ``replay`` and the local policy's
training environment use. The ROS graph runs the same
:class:`~scanbot_perception.core.pipeline.PerceptionPipeline` inside the ``slam_fusion`` node
and the same :class:`~scanbot_perception.core.quality_map.QualityMap` inside the
``quality_map`` node."""

from __future__ import annotations

import math

import numpy as np

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.config import PoseConfig, QualityMapConfig, TSDFConfig
from scanbot_perception.core.pipeline import PerceptionPipeline
from scanbot_perception.core.pose import PoseEstimate
from scanbot_perception.core.quality_map import QualityMap

__all__ = ["PIPELINE_POSE_MODE", "Fusion", "is_slam"]

#: The evaluation's pose modes and the perception pipeline's: ground truth, KISS-ICP on
#: odometry, frame-to-model tracking against the TSDF fused with odometry, and the same with
#: loop closure over keyframes (``PoseConfig.loop_closure``).
PIPELINE_POSE_MODE = {"gt": "external", "slam": "odometry_icp", "slam_model": "odometry_model",
                      "slam_loop": "odometry_model"}  # fmt: skip


def is_slam(pose_mode: str) -> bool:
    """True for the estimated-pose modes (noisy odometry, a tracker)."""
    return pose_mode != "gt"


class Fusion:
    """``pose_mode``: 'gt' (trust the given T_map_base), 'slam' (KISS-ICP on odometry),
    'slam_model' (frame-to-model tracking, Kalman-fused with odometry) or 'slam_loop' (that
    with loop closure; ``loop_closure`` turns it on in 'slam_model' too).

    ``map_size_m``: the quality map's side (a 12 m multiple, e.g. ``map_size_for_scene(scene)``);
    None = the default 36 m."""

    def __init__(
        self,
        pose_mode: str,
        T_base_camera: np.ndarray,
        start_xy_m: tuple[float, float],
        categories: dict[int, str],
        tsdf_voxel_m: float = 0.03,
        tsdf_block_count: int = 30000,
        map_size_m: float | None = None,
        loop_closure: bool = False,
    ):
        if pose_mode not in PIPELINE_POSE_MODE:
            raise ValueError(f"pose_mode: one of {tuple(PIPELINE_POSE_MODE)}, got {pose_mode!r}")
        self.pose_mode = pose_mode
        self.pipeline = PerceptionPipeline(
            T_base_camera,
            PoseConfig(
                mode=PIPELINE_POSE_MODE[pose_mode],
                loop_closure=loop_closure or pose_mode == "slam_loop",
            ),
            TSDFConfig(voxel_size_m=tsdf_voxel_m, block_count=tsdf_block_count),
        )
        self.tsdf, self.objects = self.pipeline.tsdf, self.pipeline.objects
        qcfg = QualityMapConfig() if map_size_m is None else QualityMapConfig().sized(map_size_m)
        self.qmap = QualityMap(qcfg, start_xy_m)
        self.qmap.set_categories(categories)
        self.T_map_base = None

    @property
    def loop_closures(self) -> int:
        return self.pipeline.loop_closures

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
        stamp_s: float | None = None,
    ) -> PoseEstimate:
        """Fuse one (H, W) depth frame (metres, NaN invalid) with its instance ids.

        'gt' mode needs ``T_map_base``; 'slam' mode needs ``T_odom_base`` (the odometry at the
        frame's stamp); ``stamp_s`` the frame's time (s).
        """
        if self.pose_mode == "gt" and T_map_base is None:
            raise ValueError("T_map_base: required in 'gt' pose mode")
        if is_slam(self.pose_mode) and T_odom_base is None:
            raise ValueError("T_odom_base: required in 'slam' pose mode")
        T = T_map_base if self.pose_mode == "gt" else T_odom_base
        out = self.pipeline.process(depth_m, intr, T, instance_ids, stamp_s)
        self.T_map_base = out.estimate.T_map_base
        if out.loop_closed:  # the keyframes moved: the quality map is rebuilt from the frames
            self.qmap.clear()
            for pts, inst, Tk in self.pipeline.stored_clouds():
                self.qmap.update(pts, inst, tuple(Tk[:2, 3]), math.atan2(Tk[1, 0], Tk[0, 0]))
            return out.estimate  # (this frame is the newest stored one: already in)
        T = self.T_map_base
        self.qmap.update(
            out.points_map, out.instances, tuple(T[:2, 3]), math.atan2(T[1, 0], T[0, 0])
        )
        return out.estimate
