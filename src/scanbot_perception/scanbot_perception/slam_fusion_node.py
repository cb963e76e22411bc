"""slam_fusion: depth + odometry → pose (KISS-ICP on odometry), TSDF, object map, frame cloud.

Subscribes depth, camera_info, instances, categories and /odom (or an external pose);
publishes /scanbot/pose, /scanbot/frame_cloud, the latched /scanbot/map_cloud and
/diagnostics; serves /scanbot/save and ~/reset (a new scan in the same graph). Bad input is logged, counted and skipped.
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import asdict
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.camera import decimate_image
from scanbot_common.core.cloud_codec import FLOAT32, UINT32, fields_to_dtype
from scanbot_common.core.safe_files import output_file
from scanbot_common.core.transforms import invert, se2_to_matrix
from scanbot_common.node_utils import (
    JumpAwareTime,
    ManagedNode,
    RejectCounter,
    add_reset_service,
    declare_config,
    run_node,
    scan_output_dir,
    start_checkpointing,
)
from scanbot_perception.config import (
    CloudConfig,
    ObjectMapConfig,
    PoseConfig,
    SlamFusionConfig,
    TSDFConfig,
)
from scanbot_perception.core import pose as pose_core
from scanbot_perception.core.cloud import (
    mount_transform,
    voxel_downsample,
)
from scanbot_perception.core.object_map import ObjectMap
from scanbot_perception.core.pipeline import PerceptionPipeline
from scanbot_perception.core.tsdf import TSDFFusion, export_ply
from scanbot_perception.node_support import (
    StampedBuffer,
    diagnostics,
    parse_categories,
    reject_runtime_changes,
)

#: How long a depth frame waits for its odometry and instance image (steady time).
PENDING_TIMEOUT_NS = 300_000_000
OBJECT_FIELDS = (("x", 0, FLOAT32, 1), ("y", 4, FLOAT32, 1), ("z", 8, FLOAT32, 1),
                 ("instance", 12, UINT32, 1), ("quality", 16, FLOAT32, 1))  # fmt: skip


def object_map_cloud(objects, frame_id: str, stamp_ns: int) -> PointCloud2:
    """The object map as a PointCloud2: voxel centres, instance id, best observation quality."""
    n = len(objects)
    arr = np.zeros(n, fields_to_dtype(OBJECT_FIELDS, 20, False))
    c = objects.centres()
    arr["x"], arr["y"], arr["z"] = c[:, 0], c[:, 1], c[:, 2]
    arr["instance"] = objects.instance[:n]
    arr["quality"] = objects.quality[:n]
    return cv.structured_to_cloud(arr, frame_id, stamp_ns)


class SlamFusionNode(ManagedNode):
    def __init__(self, **kwargs):
        super().__init__("slam_fusion", **kwargs)
        self.cfg = declare_config(self, SlamFusionConfig)
        self.pose_cfg = declare_config(self, PoseConfig, "pose.")
        self.tsdf_cfg = declare_config(self, TSDFConfig, "tsdf.")
        self.object_cfg = declare_config(self, ObjectMapConfig, "object_map.")
        self.cloud_cfg = declare_config(self, CloudConfig, "cloud.")
        reject_runtime_changes(self)
        cfg = self.cfg
        self.T_base_camera = mount_transform(cfg.camera_xyz_m, cfg.camera_rpy_rad)
        #: odometry → map in the odometry modes (None: identity, or external poses)
        self._T_map_odom = (
            None
            if self.pose_cfg.mode == "external" or not any(cfg.odom_origin_xyyaw)
            else se2_to_matrix(*(float(v) for v in cfg.odom_origin_xyyaw))
        )
        self.rejects = RejectCounter(self)
        self.intrinsics = None
        self.categories: dict[int, str] = {}
        self.last_depth_ns: int | None = None
        self.scan = 1  # scans of this run so far (each ~/reset starts the next)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)  # a paused /clock must not hold it
        self._new_map()
        self.time = JumpAwareTime(self, on_jump=self._on_clock_jump)
        self.create_timer(0.05, self._flush_stale, clock=self._steady)

        self.create_subscription(Image, cfg.depth_topic, self._on_depth, qos.SENSOR)
        self.create_subscription(
            CameraInfo, cfg.camera_info_topic, self._on_camera_info, qos.SENSOR
        )
        self.create_subscription(Image, cfg.instances_topic, self._on_instances, qos.SENSOR)
        self.create_subscription(String, cfg.categories_topic, self._on_categories, qos.LATCHED)
        odom_topic = (
            cfg.external_pose_topic if self.pose_cfg.mode == "external" else cfg.odom_topic
        )
        self.create_subscription(Odometry, odom_topic, self._on_odom, qos.COMMAND)
        self.tf_pub = None
        if cfg.publish_tf:
            self.tf_pub = self.create_publisher(TFMessage, "/tf", qos.TF)
            if self.pose_cfg.mode == "external":  # the pose comes from elsewhere: odom too
                self.create_subscription(Odometry, cfg.odom_topic, self._on_raw_odom, qos.COMMAND)
        self.pose_pub = self.create_publisher(Odometry, cfg.pose_topic, qos.COMMAND)
        self.cloud_pub = self.create_publisher(PointCloud2, cfg.frame_cloud_topic, qos.SENSOR)
        self.map_pub = self.create_publisher(PointCloud2, cfg.map_cloud_topic, qos.LATCHED)
        self.object_pub = self.create_publisher(PointCloud2, cfg.object_map_topic, qos.LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.COMMAND)
        self.create_service(Trigger, cfg.save_service, self._on_save)
        self.create_timer(cfg.map_cloud_period_s, self._publish_map_cloud)
        self.create_timer(cfg.object_map_period_s, self._publish_object_map)
        self.create_timer(cfg.diagnostics_period_s, self._publish_diagnostics)
        add_reset_service(self, self.reset_scan)
        self.checkpoint_dir = Path(cfg.output_dir) / "checkpoint"
        start_checkpointing(self, cfg.restore_checkpoint, self._restore,
                            cfg.checkpoint_period_s, self.checkpoint,
                            cfg.checkpoint_max_share)  # fmt: skip
        self.get_logger().info(
            f"pose mode {self.pose_cfg.mode}, TSDF voxel {self.tsdf_cfg.voxel_size_m} m, "
            f"{self.tsdf_cfg.block_count} blocks preallocated; odometry from {odom_topic}"
        )
        self.start_lifecycle()

    def on_inactive(self) -> None:
        """Deactivated: the frame held for its odometry is fused now (it came while active);
        later depth frames are dropped until activated, the map and pose kept."""
        self._flush_pending()

    def _new_map(self) -> None:
        """The state of a scan's start: an empty TSDF and object map, no pose, no trajectory,
        no buffered odometry or frames (camera intrinsics and categories are kept)."""
        self.pipeline = PerceptionPipeline(self.T_base_camera, self.pose_cfg, self.tsdf_cfg,
                                           self.object_cfg, self.cloud_cfg)  # fmt: skip
        self.estimator = self.pipeline.estimator
        self.tsdf, self.objects = self.pipeline.tsdf, self.pipeline.objects
        self._clear_buffers()
        self._pending_since_ns = 0
        self.frames = 0
        self.degraded = 0
        self.last_reason = ""
        self.trajectory: list[tuple[int, np.ndarray]] = []
        self._published_frames = self._published_object_frames = -1
        self._checkpointed_frames = -1
        #: the last fused frame's (stamp, pose message, frame cloud message)
        self._last_outputs: tuple | None = None

    def _clear_buffers(self) -> None:
        """Forget the buffered odometry, instance images and held frame."""
        self.odom = StampedBuffer()
        #: the raw odometry (odom→base_link) for map→odom on /tf
        self.raw_odom = StampedBuffer()
        self._tf_pending: tuple[int, np.ndarray] | None = None  # a pose waiting for its odometry
        self.instances: deque[tuple[int, np.ndarray]] = deque(maxlen=10)
        #: a depth frame waiting for its odometry / instance image: (stamp_ns, depth)
        self._pending: tuple[int, np.ndarray] | None = None

    def _clear_time_order(self) -> None:
        """The buffers and the last frame's stamp."""
        self._clear_buffers()
        self.last_depth_ns = None

    def _on_clock_jump(self, delta_ns: int) -> None:
        """A clock that jumped back: the new stamps are older than the buffered ones, which
        would refuse every frame from now on as out of order — clear the time-ordered buffers
        (as tf2 does on a jump back); the map stays."""
        if delta_ns < 0:
            self._clear_time_order()

    def reset_scan(self) -> str:
        """``~/reset``: start the next scan of this run with an empty map. The last depth stamp
        is kept (older frames still in flight are refused) and the buffered odometry dropped, so
        no frame of the previous scan reaches the new map; the checkpoint is removed (a respawn
        must not bring the old map back); outputs of scan n ≥ 2 go to ``scan_<n>/``."""
        frames = self.frames
        self._new_map()
        self.scan += 1
        for old in (
            *self.checkpoint_dir.glob("tsdf_*.npz"),
            self.checkpoint_dir / "slam_fusion.npz",
        ):
            old.unlink(missing_ok=True)
        self._publish_map_cloud()  # the latched maps: empty again
        self._publish_object_map()
        return f"scan {self.scan}: map of {frames} frames dropped"

    # ------------------------------------------------------------------ checkpoint

    def _config_fingerprint(self) -> str:
        return json.dumps({"tsdf": asdict(self.tsdf_cfg), "objects": asdict(self.object_cfg),
                           "pose_mode": self.pose_cfg.mode}, sort_keys=True)  # fmt: skip

    def checkpoint(self) -> bool:
        """Write the TSDF (``tsdf_<frames>.npz``) and then the rest (``slam_fusion.npz``, which
        names its TSDF file) if a frame was fused since the last one; older TSDF files go.
        Each file is written aside and renamed in, so a crash leaves the previous checkpoint."""
        if self.frames == 0 or self.frames == self._checkpointed_frames:
            return False
        est = self.estimator
        stamps = np.array([s for s, _ in self.trajectory], np.int64)
        poses = np.array([T for _, T in self.trajectory]).reshape(-1, 4, 4)
        tsdf_name = f"tsdf_{self.frames}.npz"
        try:
            with output_file(self.checkpoint_dir, tsdf_name) as tmp:
                self.tsdf.save(tmp)
            with output_file(self.checkpoint_dir, "slam_fusion.npz") as tmp:
                np.savez(
                    tmp, tsdf_file=np.array(tsdf_name), tsdf_frames=np.int64(self.tsdf.frames),
                    config=np.array(self._config_fingerprint()), frames=np.int64(self.frames),
                    scan=np.int64(self.scan),
                    degraded=np.int64(self.degraded), last_depth_ns=np.int64(
                        -1 if self.last_depth_ns is None else self.last_depth_ns),
                    traj_stamps=stamps, traj_poses=poses,
                    T_map_base=np.eye(4) if est.T_map_base is None else est.T_map_base,
                    has_pose=np.bool_(est.T_map_base is not None),
                    T_odom_prev=(np.eye(4) if est._T_odom_base_prev is None
                                 else est._T_odom_base_prev),
                    has_odom_prev=np.bool_(est._T_odom_base_prev is not None),
                    categories=np.array(json.dumps({str(k): v for k, v in self.categories.items()})),
                    **self.objects.state(),
                )  # fmt: skip
        except (OSError, ValueError, RuntimeError) as exc:
            self.get_logger().error(f"checkpoint failed: {exc}", throttle_duration_sec=30.0)
            return False
        for old in self.checkpoint_dir.glob("tsdf_*.npz"):
            if old.name != tsdf_name:
                old.unlink(missing_ok=True)
        self._checkpointed_frames = self.frames
        return True

    def _restore(self) -> None:
        """Resume from the run directory's checkpoint, if there is a usable one: the TSDF,
        object map, pose and trajectory. KISS-ICP's local map starts empty from the restored
        pose (it is rebuilt from the next frames)."""
        state_path = self.checkpoint_dir / "slam_fusion.npz"
        if not state_path.is_file():
            return
        try:
            with np.load(state_path, allow_pickle=False) as z:
                if str(z["config"]) != self._config_fingerprint():
                    raise ValueError("made with another TSDF / object map / pose configuration")
                tsdf = TSDFFusion.load(self.tsdf_cfg, self.checkpoint_dir / str(z["tsdf_file"]),
                                       int(z["tsdf_frames"]))  # fmt: skip
                objects = ObjectMap.from_state(self.object_cfg, z)
                frames, degraded = int(z["frames"]), int(z["degraded"])
                scan = int(z["scan"]) if "scan" in z.files else 1
                last = int(z["last_depth_ns"])
                traj = list(zip(z["traj_stamps"].tolist(), list(z["traj_poses"]), strict=True))
                T_map_base = np.array(z["T_map_base"]) if bool(z["has_pose"]) else None
                T_odom_prev = np.array(z["T_odom_prev"]) if bool(z["has_odom_prev"]) else None
                categories = parse_categories(str(z["categories"]))
        except (OSError, ValueError, KeyError) as exc:
            self.get_logger().warning(f"checkpoint {state_path} not restored: {exc}; starting "
                                      "with an empty map")  # fmt: skip
            return
        self.pipeline.tsdf = self.tsdf = tsdf
        self.pipeline.objects = self.objects = objects
        if self.pipeline.loop is not None:
            # the keyframes of the restored map are not in the checkpoint: a closure would
            # re-integrate only what came after the restart, so none is tried this scan
            self.pipeline.loop = None
            self.get_logger().warning("loop closure off for the rest of this scan: the "
                                      "restored map has no keyframes")  # fmt: skip
        self.frames, self.degraded, self.trajectory = frames, degraded, traj
        self.scan = scan
        self.last_depth_ns = None if last < 0 else last
        self.categories = categories
        est = self.estimator
        est.T_map_base, est._T_odom_base_prev = T_map_base, T_odom_prev
        self._checkpointed_frames = frames
        self.get_logger().info(f"restored the TSDF, object map and pose from {state_path} "
                               f"({frames} frames)")  # fmt: skip

    # ------------------------------------------------------------------ inputs

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            self.intrinsics = cv.camera_info_to_intrinsics(msg).decimated(
                self.cfg.depth_decimation
            )
        except ValueError as exc:
            self.rejects("bad_camera_info", str(exc))

    def _on_categories(self, msg: String) -> None:
        try:
            self.categories = parse_categories(msg.data)
        except ValueError as exc:
            self.rejects("bad_categories", str(exc))

    def _on_odom(self, msg: Odometry) -> None:
        try:
            st = cv.odometry_to_transform(msg)
        except ValueError as exc:
            self.rejects("bad_odometry", str(exc))
            return
        T = st.T if self._T_map_odom is None else self._T_map_odom @ st.T
        if self.pose_cfg.mode != "external":
            self.raw_odom.push(st.stamp_ns, st.T)
            if self._tf_pending is not None and st.stamp_ns >= self._tf_pending[0]:
                self._publish_map_odom(*self._tf_pending)
        if not self.odom.push(st.stamp_ns, T):
            self.rejects(
                "odometry_stamp_not_newer",
                f"stamp {st.stamp_ns} ns ≤ last {self.odom.last_stamp} ns",
            )
            return
        self._try_pending()

    def _on_raw_odom(self, msg: Odometry) -> None:
        try:
            st = cv.odometry_to_transform(msg)
        except ValueError as exc:
            self.rejects("bad_odometry", str(exc))
            return
        self.raw_odom.push(st.stamp_ns, st.T)  # an older stamp is dropped (TF only)
        if self._tf_pending is not None and st.stamp_ns >= self._tf_pending[0]:
            self._publish_map_odom(*self._tf_pending)

    def _on_instances(self, msg: Image) -> None:
        try:
            ids = decimate_image(cv.instance_image_to_ids(msg), self.cfg.depth_decimation)
            stamp = cv.time_to_ns(msg.header.stamp)
        except ValueError as exc:
            self.rejects("bad_instances", str(exc))
            return
        self.instances.append((stamp, ids))
        self._try_pending()

    def _instances_at(self, stamp_ns: int, shape) -> np.ndarray | None:
        tol = int(self.cfg.instance_sync_tol_s * 1e9)
        for s, ids in reversed(self.instances):
            if abs(s - stamp_ns) <= tol and ids.shape == shape:
                return ids
        return None

    def _on_depth(self, msg: Image) -> None:
        if not self.active:  # a lifecycle manager paused the mapping: the map stays
            self.drop_inactive("depth")
            return
        if self.intrinsics is None:
            self.rejects("no_camera_info", "depth frame before any valid camera_info")
            return
        try:
            stamp = cv.time_to_ns(msg.header.stamp)
            depth = decimate_image(cv.depth_image_to_metres(msg), self.cfg.depth_decimation)
        except ValueError as exc:
            self.rejects("bad_depth", str(exc))
            return
        newest = max(self.last_depth_ns or -1, self._pending[0] if self._pending else -1)
        if newest >= 0 and stamp <= newest:
            if self._republish_last(stamp):
                self.rejects("depth_frame_repeated", f"{stamp} ns: its outputs published again")
            else:
                self.rejects("depth_stamp_not_newer", f"{stamp} ns ≤ last {newest} ns")
            return
        intr = self.intrinsics
        if depth.shape != (intr.height, intr.width):
            self.rejects(
                "size_mismatch",
                f"depth {depth.shape} vs camera_info {(intr.height, intr.width)}",
            )
            return
        # REP-118: NaN = no reading, ±inf = out of range; the converter makes both NaN
        if not (np.isfinite(depth) & (depth > 0)).any():
            self.rejects("empty_frame", "no valid depth pixel (all NaN, ±inf or ≤ 0)")
            return
        # hold the frame until the odometry of its stamp and (when a segmenter is running) its
        # instance image are in: topics arrive in any order, and a node busy for a moment (a map
        # cloud export) finds the depth image ahead of the odometry queued behind it. The next
        # depth frame, or PENDING_TIMEOUT_NS, sends a held frame on with what it has.
        self._flush_pending()
        self._pending = (stamp, depth)
        self._pending_since_ns = self._steady.now().nanoseconds
        self._try_pending()

    def _try_pending(self) -> None:
        """Process the held frame once its odometry and instance image are in."""
        if self._pending is None:
            return
        stamp, depth = self._pending
        last = self.odom.last_stamp
        if last is None or last < stamp:
            return
        if self.instances and self._instances_at(stamp, depth.shape) is None:
            return
        self._flush_pending()

    def _run(self, stamp: int, depth: np.ndarray, T_odom: np.ndarray) -> None:
        try:
            self._process(stamp, depth, T_odom)
        except ValueError as exc:
            self.rejects("bad_frame", str(exc))

    def _flush_stale(self) -> None:
        """A frame held longer than PENDING_TIMEOUT_NS goes on with what it has."""
        if self._pending is not None and (
            self._steady.now().nanoseconds - self._pending_since_ns > PENDING_TIMEOUT_NS
        ):
            self._flush_pending()

    def _flush_pending(self) -> None:
        """Process the held frame now: with the odometry interpolated (or the nearest sample
        within ``max_odom_age_s``) and without instance ids if its image never came."""
        if self._pending is None:
            return
        (stamp, depth), self._pending = self._pending, None
        T_odom = self.odom.at(stamp, int(self.cfg.max_odom_age_s * 1e9))
        if T_odom is None:
            self.rejects("no_pose", f"no odometry/pose within {self.cfg.max_odom_age_s} s")
            return
        self.last_depth_ns = stamp
        self._run(stamp, depth, T_odom)

    # ------------------------------------------------------------------ processing

    def _process(self, stamp: int, depth: np.ndarray, T_odom_base: np.ndarray) -> None:
        ids = self._instances_at(stamp, depth.shape)
        if ids is None:
            ids = np.zeros(depth.shape, np.int32)
        out = self.pipeline.process(depth, self.intrinsics, T_odom_base, ids, stamp * 1e-9)
        est = out.estimate
        pts, inst = voxel_downsample(out.points_map, self.cfg.frame_cloud_voxel_m, out.instances)
        self.frames += 1
        self.degraded += int(est.degraded)
        self.last_reason = est.reason
        if out.loop_closed:
            self.get_logger().info(
                f"loop closed ({self.pipeline.loop_closures}): the TSDF and object map "
                f"re-integrated from {self.pipeline.stored_count} frames (the quality map node "
                "is not corrected)")  # fmt: skip
        self.trajectory.append((stamp, est.T_map_base))
        pose = cv.transform_to_odometry(est.T_map_base, self.cfg.map_frame, self.cfg.base_frame,
                                        stamp)  # fmt: skip
        cloud = cv.points_to_cloud(pts, self.cfg.map_frame, stamp, inst)
        self._last_outputs = (stamp, pose, cloud)
        self.pose_pub.publish(pose)
        self.cloud_pub.publish(cloud)
        self._publish_map_odom(stamp, est.T_map_base)

    def _republish_last(self, stamp: int) -> bool:
        """The frame of ``stamp`` again (a lockstep simulator re-sends a frame whose
        acknowledgement never came, e.g. when the quality map's subscription was not yet
        matched as the first frame's cloud went out): publish that frame's pose and cloud again,
        without fusing anything. True when ``stamp`` is the last fused frame's."""
        last = self._last_outputs
        if last is None or last[0] != stamp:
            return False
        self.pose_pub.publish(last[1])
        self.cloud_pub.publish(last[2])
        return True

    def _publish_map_odom(self, stamp: int, T_map_base: np.ndarray) -> None:
        """REP-105: map→odom = T_map_base · T_odom_base⁻¹ with the odometry of this stamp. When
        that odometry is not in yet (external poses arrive on their own topic), the edge waits
        for it (a newer pose supersedes a waiting one)."""
        if self.tf_pub is None:
            return
        last = self.raw_odom.last_stamp
        if last is None or last < stamp:
            self._tf_pending = (stamp, T_map_base)
            return
        self._tf_pending = None
        T_odom_base = self.raw_odom.at(stamp, int(self.cfg.max_odom_age_s * 1e9))
        if T_odom_base is None:
            self.rejects("no_odometry_for_tf", f"no {self.cfg.odom_topic} near stamp {stamp}")
            return
        c = self.cfg
        self.tf_pub.publish(cv.tf_message(cv.transform_to_tf(
            T_map_base @ invert(T_odom_base), c.map_frame, c.odom_frame, stamp)))  # fmt: skip

    # ------------------------------------------------------------------ outputs

    def _publish_map_cloud(self) -> None:
        """The TSDF surface on /scanbot/map_cloud, if a frame was fused since the last one."""
        if self.frames == self._published_frames:
            return
        self._published_frames = self.frames
        pts = self.tsdf.surface_points()
        stamp = self.get_clock().now().nanoseconds
        self.map_pub.publish(cv.points_to_cloud(pts, self.cfg.map_frame, stamp))

    def _publish_object_map(self) -> None:
        """The object voxels on /scanbot/object_map, if a frame was fused since the last."""
        if self.frames == self._published_object_frames:
            return
        self._published_object_frames = self.frames
        stamp = self.get_clock().now().nanoseconds
        self.object_pub.publish(object_map_cloud(self.objects, self.cfg.map_frame, stamp))

    def _publish_diagnostics(self) -> None:
        values = {
            "frames": self.frames,
            "degraded_frames": self.degraded,
            "last_pose_reason": self.last_reason or "ok",
            "pose_mode": self.pose_cfg.mode,
            "tsdf_blocks": self.tsdf.blocks_used,
            "tsdf_capacity_used": f"{self.tsdf.capacity_used:.3f}",
            "object_voxels": len(self.objects),
            "camera_info": self.intrinsics is not None,
            "loop_closures": self.pipeline.loop_closures,
            # model_doubt_search_steps: the pose in doubt now (frames not fused), doubts begun,
            # settled by a relocalisation, given up after model_doubt_max_frames
            "pose_in_doubt": self.pipeline.estimator.doubt_frames > 0,
            "pose_doubts": self.pipeline.estimator.doubts,
            "relocalisations": self.pipeline.estimator.relocalisations,
            "doubt_timeouts": self.pipeline.estimator.doubt_timeouts,
        }
        warn = self.tsdf.capacity_used > 0.9 or self.intrinsics is None
        msg = "running" if self.frames else "waiting for depth, camera_info and odometry"
        self.diag_pub.publish(diagnostics(self, msg, values, self.rejects, warn))

    def save(self, directory: Path) -> list[Path]:
        """Write the mesh (by instance and by category), the object summary and trajectory:
        fixed names in ``directory``, each written aside and renamed in (never through a
        symlink planted there: ``scanbot_common.core.safe_files``)."""
        centres, inst = self.objects.centres(), self.objects.instance[: len(self.objects)]
        paths = []
        for name, colour_by in (("mesh_instances.ply", "instance"),
                                ("mesh_categories.ply", "category")):  # fmt: skip
            with output_file(directory, name) as tmp:
                export_ply(tmp, self.tsdf, centres, inst,
                           self.categories if colour_by == "category" else None,
                           colour_by=colour_by)  # fmt: skip
            paths.append(directory / name)
        summary = {
            str(k): {**v, "category": self.categories.get(k, "")}
            for k, v in self.objects.summary().items()
        }
        with output_file(directory, "objects.json") as tmp:
            tmp.write_text(json.dumps(summary, indent=1) + "\n")
        paths.append(directory / "objects.json")
        rows = ["stamp_ns,x_m,y_m,z_m,yaw_rad"] + [
            f"{s},{T[0, 3]:.4f},{T[1, 3]:.4f},{T[2, 3]:.4f},{pose_core.yaw_of(T):.5f}"
            for s, T in self.trajectory
        ]
        with output_file(directory, "trajectory.csv") as tmp:
            tmp.write_text("\n".join(rows) + "\n")
        paths.append(directory / "trajectory.csv")
        return paths

    def _on_save(self, request, response):
        if self.frames == 0:
            response.success, response.message = False, "nothing to save: no frame fused yet"
            return response
        directory = scan_output_dir(self.cfg.output_dir, self.scan)
        # the latched maps as of now: the bag's last map cloud is what the scan is judged on
        self._publish_map_cloud()
        self._publish_object_map()
        try:
            paths = self.save(directory)
        except (OSError, ValueError) as exc:
            response.success, response.message = False, f"save failed: {exc}"
            return response
        response.success = True
        response.message = ", ".join(str(p) for p in paths)
        return response


def main(args=None):
    run_node(SlamFusionNode, args)


if __name__ == "__main__":
    main()
