"""The per-frame perception chain: pose → TSDF → object map → frame cloud for the quality map.

One implementation for every use: the ``slam_fusion`` node wraps it (and publishes the pose
and the frame cloud), the in-process episode runner and the offline ``replay`` call it
directly (and feed the frame cloud to their :class:`~.quality_map.QualityMap`). Each stage
takes its own depth range from its config: the pose estimator's ICP cloud
``PoseConfig.min/max_range_m``, the object map ``ObjectMapConfig.min/max_range_m``, the frame
cloud ``CloudConfig.min/max_depth_m`` (and ``pixel_stride``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from scanbot_common.core import transforms
from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.config import CloudConfig, ObjectMapConfig, PoseConfig, TSDFConfig
from scanbot_perception.core.cloud import depth_normals, depth_to_cloud, transform_points
from scanbot_perception.core.loop_closure import KeyframeGraph
from scanbot_perception.core.model_tracking import FrameToModelTracker
from scanbot_perception.core.object_map import ObjectMap
from scanbot_perception.core.pose import CORRECTION_TOO_LARGE, PoseEstimate, PoseEstimator
from scanbot_perception.core.tsdf import TSDFFusion


@dataclass(frozen=True)
class FrameOutput:
    estimate: PoseEstimate
    T_map_camera: np.ndarray
    points_map: np.ndarray
    """(N, 3) float32: the frame cloud in the map frame (what the quality map takes)."""
    instances: np.ndarray
    """(N,) int64 instance id per point (0 = none)."""
    fused: bool = True
    """False when the frame was kept out of every map (its pose disagreed with the model:
    ``PoseConfig.model_skip_gated_frames``); ``points_map`` is then empty."""
    loop_closed: bool = False
    """True when this frame closed a loop: the keyframe poses were corrected and the TSDF and
    the object map re-integrated from the keyframes (``estimate`` is the corrected pose); a
    quality map fed with these frames should be rebuilt from :meth:`PerceptionPipeline.
    stored_clouds`."""


class PerceptionPipeline:
    """Fuses depth frames into the TSDF and the object map with the pose of
    ``pose_cfg.mode``: 'external' trusts the given map→base pose, 'odometry' the odometry,
    'odometry_icp' refines the odometry with KISS-ICP, 'odometry_model' tracks each frame
    against the TSDF (Kalman-fused with the odometry)."""

    def __init__(
        self,
        T_base_camera: np.ndarray,
        pose_cfg: PoseConfig | None = None,
        tsdf_cfg: TSDFConfig | None = None,
        object_cfg: ObjectMapConfig | None = None,
        cloud_cfg: CloudConfig | None = None,
    ):
        self.T_base_camera = np.asarray(T_base_camera, dtype=np.float64)
        self.pose_cfg = pose_cfg or PoseConfig()
        self.cloud_cfg = cloud_cfg or CloudConfig()
        self.estimator = PoseEstimator(self.pose_cfg, self.T_base_camera)
        self.tracker = FrameToModelTracker(self.pose_cfg)
        self.tsdf = TSDFFusion(tsdf_cfg or TSDFConfig())
        self.objects = ObjectMap(object_cfg or ObjectMapConfig())
        self.frames = 0
        self.degraded_frames = 0
        #: keyframes and the pose graph (mode 'odometry_model' with ``loop_closure``)
        self.loop = (KeyframeGraph(self.pose_cfg)
                     if self.pose_cfg.loop_closure and self.pose_cfg.mode == "odometry_model"
                     else None)  # fmt: skip
        self.travel_m = 0.0
        self._last_xy: np.ndarray | None = None
        #: every fused frame, for re-integration after a closure: (keyframe index, its pose in
        #: that keyframe's base frame, depth float16, instance ids, intrinsics) — a frame moves
        #: with the keyframe it is anchored to (only keyframes' with ``loop_keep_frames`` off)
        self._stored: list[tuple] = []

    def object_points(
        self,
        depth_m: np.ndarray,
        intr: CameraIntrinsics,
        instance_ids: np.ndarray | None,
        normal_img: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points (N, 3) camera frame, normals (N, 3), instance (N,)) of a frame's pixels in
        the object map's range: what :meth:`ObjectMap.update` takes."""
        if normal_img is None:
            normal_img = depth_normals(depth_m, intr)
        oc = self.objects.cfg
        obj = depth_to_cloud(depth_m, intr, oc.min_range_m, oc.max_range_m, instance_ids)
        return obj.points, normal_img[obj.pixels[:, 0], obj.pixels[:, 1]], obj.instance

    def process(
        self,
        depth_m: np.ndarray,
        intr: CameraIntrinsics,
        T_pose: np.ndarray,
        instance_ids: np.ndarray | None = None,
        stamp_s: float | None = None,
    ) -> FrameOutput:
        """One (H, W) depth frame (metres, NaN invalid) with its instance ids (or None).

        ``T_pose``: map→base in 'external' mode, odom→base (the odometry at the frame's stamp)
        otherwise; ``stamp_s``: the frame's time (s), for the tracker's yaw-drift state (None: no drift
        taken out).
        Raises ValueError on a frame that does not fit ``intr``."""
        normal_img = depth_normals(depth_m, intr)
        if self.pose_cfg.mode == "external":
            est = self.estimator.update_external(T_pose)
        elif self.pose_cfg.mode == "odometry_model":
            pc = self.pose_cfg
            icp = depth_to_cloud(depth_m, intr, pc.min_range_m, pc.max_range_m)
            Tbc = self.T_base_camera
            est = self.estimator.update_model(
                T_pose,
                lambda pred: self.tracker.register(self.tsdf, depth_m, intr, pred @ Tbc,
                                                   normal_img),  # fmt: skip
                icp.points, normal_img[icp.pixels[:, 0], icp.pixels[:, 1]], stamp_s,
            )  # fmt: skip
        else:
            pc = self.pose_cfg
            icp = depth_to_cloud(depth_m, intr, pc.min_range_m, pc.max_range_m)
            est = self.estimator.update(
                T_pose, icp.points, normal_img[icp.pixels[:, 0], icp.pixels[:, 1]]
            )
        T_map_camera = est.T_map_base @ self.T_base_camera
        xy = est.T_map_base[:2, 3].copy()
        if self._last_xy is not None:
            self.travel_m += float(np.hypot(*(xy - self._last_xy)))
        self._last_xy = xy
        self.frames += 1
        self.degraded_frames += int(est.degraded)
        if self.pose_cfg.mode == "odometry_model" and (est.in_doubt or (
                self.pose_cfg.model_skip_gated_frames and est.reason == CORRECTION_TOO_LARGE)):  # fmt: skip
            # the model disagrees with the predicted pose (a slip?): fusing the frame there
            # would build the error into the model every later registration aligns to
            return FrameOutput(est, T_map_camera, np.zeros((0, 3), np.float32),
                               np.zeros(0, np.int64), fused=False)  # fmt: skip
        self.tsdf.integrate(depth_m, intr, T_map_camera)
        self.objects.update(*self.object_points(depth_m, intr, instance_ids, normal_img),
                            T_map_camera)  # fmt: skip
        if self.loop is not None:
            est, closed = self._loop_step(est, depth_m, intr, instance_ids, normal_img)
            if closed:
                T_map_camera = est.T_map_base @ self.T_base_camera
                pts, inst = self._frame_cloud(depth_m, intr, instance_ids, T_map_camera)
                return FrameOutput(est, T_map_camera, pts, inst, loop_closed=True)
        pts, inst = self._frame_cloud(depth_m, intr, instance_ids, T_map_camera)
        return FrameOutput(est, T_map_camera, pts, inst)

    def _frame_cloud(self, depth_m, intr, instance_ids, T_map_camera):
        cc = self.cloud_cfg
        fc = depth_to_cloud(
            depth_m, intr, cc.min_depth_m, cc.max_depth_m, instance_ids, cc.pixel_stride
        )
        return transform_points(T_map_camera, fc.points), fc.instance

    # ------------------------------------------------------------------ loop closure

    def _loop_step(self, est: PoseEstimate, depth_m, intr, instance_ids, normal_img):
        """A fused frame: stored for re-integration (anchored to the newest keyframe), made
        a keyframe when due; a verified loop worth closing corrects the graph, the current
        pose and the maps. (estimate, closed)."""
        pc = self.pose_cfg
        due = self.loop.due(est.T_map_base)
        if due:
            cloud = depth_to_cloud(depth_m, intr, pc.min_range_m, pc.model_depth_max_m)
            nrm = normal_img[cloud.pixels[:, 0], cloud.pixels[:, 1]]
            R, t = self.T_base_camera[:3, :3], self.T_base_camera[:3, 3]
            self.loop.add(self.frames, est.T_map_base, cloud.points @ R.T + t, nrm @ R.T,
                          self.travel_m)  # fmt: skip
        if due or pc.loop_keep_frames:
            k = len(self.loop.keyframes) - 1
            rel = transforms.invert(self.loop.keyframes[k].T_map_base) @ est.T_map_base
            ids = None if instance_ids is None else np.asarray(instance_ids)
            if ids is not None and ids.size and ids.min() >= 0 and ids.max() < 65536:
                ids = ids.astype(np.uint16)  # half the memory of the usual int32
            self._stored.append((k, rel, np.asarray(depth_m, np.float16), ids, intr))
        if not due:
            return est, False
        lc = self.loop.detect()
        if lc is None or not self.loop.worth_closing(lc):
            return est, False
        before = self.loop.keyframes[-1].T_map_base.copy()
        self.loop.optimise(lc)
        fix = self.loop.keyframes[-1].T_map_base @ transforms.invert(before)
        T = fix @ est.T_map_base
        self.estimator.T_map_base = T
        self._last_xy = T[:2, 3].copy()
        self.reintegrate()
        return replace(est, T_map_base=T), True

    def set_pose_config(self, cfg: PoseConfig) -> None:
        """Use ``cfg`` from the next frame on, in every part that holds the pose configuration
        (the estimator, its filter, the tracker, the keyframe graph) — for ablations that
        change a tracking parameter of a built pipeline; the mode must stay the same."""
        if cfg.mode != self.pose_cfg.mode:
            raise ValueError(f"set_pose_config: mode {cfg.mode!r}, the pipeline's is "
                             f"{self.pose_cfg.mode!r}")  # fmt: skip
        self.pose_cfg = self.estimator.cfg = self.estimator.filter.cfg = self.tracker.cfg = cfg
        if self.loop is not None:
            self.loop.cfg = cfg

    @property
    def loop_closures(self) -> int:
        """Loops closed (maps re-integrated) in this scan; 0 without loop closure."""
        return 0 if self.loop is None else self.loop.closures

    @property
    def stored_count(self) -> int:
        """Frames kept for re-integration."""
        return len(self._stored)

    def stored_frames(self):
        """(depth float32, instance ids, intrinsics, T_map_base) of every stored frame at its
        current pose: its keyframe's (corrected) pose composed with its pose relative to it."""
        for k, rel, depth, ids, intr in self._stored:
            yield depth.astype(np.float32), ids, intr, self.loop.keyframes[k].T_map_base @ rel

    def reintegrate(self) -> None:
        """The TSDF and the object map rebuilt from the stored frames at their corrected
        poses."""
        self.tsdf.clear()
        self.objects.clear()
        for depth, ids, intr, T in self.stored_frames():
            T_map_camera = T @ self.T_base_camera
            self.tsdf.integrate(depth, intr, T_map_camera)
            self.objects.update(*self.object_points(depth, intr, ids), T_map_camera)

    def stored_clouds(self):
        """(points_map, instances, T_map_base) of every stored frame's cloud at its current
        pose: what a quality map is rebuilt from after a loop closure."""
        for depth, ids, intr, T in self.stored_frames():
            pts, inst = self._frame_cloud(depth, intr, ids, T @ self.T_base_camera)
            yield pts, inst, T
