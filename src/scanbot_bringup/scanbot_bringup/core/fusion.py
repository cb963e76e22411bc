"""One frame into every map: pose → TSDF, object map, quality map — the perception chain the
in-process runner and the offline ``replay`` share (the ROS graph runs the same cores as the
``slam_fusion`` and ``quality_map`` nodes)."""

from __future__ import annotations

import numpy as np

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.config import ObjectMapConfig, PoseConfig, QualityMapConfig, TSDFConfig
from scanbot_perception.core.cloud import depth_normals, depth_to_cloud, transform_points
from scanbot_perception.core.object_map import ObjectMap
from scanbot_perception.core.pose import PoseEstimate, PoseEstimator
from scanbot_perception.core.quality_map import QualityMap
from scanbot_perception.core.tsdf import TSDFFusion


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
        self.T_base_camera = np.asarray(T_base_camera, dtype=np.float64)
        self.pose = PoseEstimator(
            PoseConfig(mode="external" if pose_mode == "gt" else "odometry_icp"),
            self.T_base_camera,
        )
        self.tsdf = TSDFFusion(TSDFConfig(voxel_size_m=tsdf_voxel_m, block_count=tsdf_block_count))
        self.objects = ObjectMap(ObjectMapConfig())
        self.qcfg = QualityMapConfig()
        self.qmap = QualityMap(self.qcfg, start_xy_m)
        self.qmap.set_categories(categories)
        self.frames = 0
        self.degraded_frames = 0
        self.T_map_base = None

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
        cloud = depth_to_cloud(depth_m, intr, 0.1, 10.0, instance_ids)
        pix = cloud.pixels
        normals = depth_normals(depth_m, intr)[pix[:, 0], pix[:, 1]]
        if self.pose_mode == "gt":
            if T_map_base is None:
                raise ValueError("T_map_base: required in 'gt' pose mode")
            est = self.pose.update_external(T_map_base)
        else:
            if T_odom_base is None:
                raise ValueError("T_odom_base: required in 'slam' pose mode")
            est = self.pose.update(T_odom_base, cloud.points, normals)
        self.degraded_frames += int(est.degraded)
        self.T_map_base = est.T_map_base
        T_map_cam = est.T_map_base @ self.T_base_camera
        self.tsdf.integrate(depth_m, intr, T_map_cam)
        self.objects.update(cloud.points, normals, cloud.instance, T_map_cam)
        q = self.qcfg
        keep = (cloud.points[:, 2] > q.min_depth_m) & (cloud.points[:, 2] < q.max_depth_m)
        pts_map = transform_points(T_map_cam, cloud.points[keep])
        self.qmap.update(pts_map, cloud.instance[keep], tuple(est.T_map_base[:2, 3]))
        self.frames += 1
        return est
