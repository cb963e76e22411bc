"""The recorder node: writes a crash-safe rosbag2 bag of the run, plus a /tf channel.

Subscribes to every configured topic with ``raw=True`` (no deserialisation: the CDR bytes go
straight into the bag) and stamps each message with the node clock (sim time when
``use_sim_time``). TF: there is no tf2 on PyPI, so the recorder writes ``/tf`` itself from the
pose topics — ``map→odom`` from ``/scanbot/pose`` (map→base_link) and the latest odometry,
``odom→base_link`` from ``/odom`` — and ``/tf_static`` with the camera mount, so Foxglove can
place every frame.

Parameters: ``bag_path`` (directory to create), ``topics`` (``"name:pkg/msg/Type"`` strings,
optionally ``"name:pkg/msg/Type@period_s"``: at most one message per period of node-clock time,
the newest held back one always written at close, so a map's final state is in the bag),
``segment_s`` (durability granularity: a SIGKILL loses at most this much), ``compression``
(``zstd`` MCAP chunk compression, the default, or ``none``), the frame names, and the camera
mount ``camera_height_m``/``camera_tilt_deg``. Each topic's ``offered_qos_profiles`` in the
bag's metadata is the profile its publishers offer (``scanbot_common.qos``; tf2's for /tf and
/tf_static), so a replay republishes the latched topics as transient-local.
"""

from __future__ import annotations

import importlib
import math

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from scanbot_bringup.core.bag import TF_QOS, TF_STATIC_QOS, TYPESTORE, BagRecorder, make_qos
from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core import transforms

DEFAULT_TOPICS = [
    "/camera/depth/image_raw:sensor_msgs/msg/Image",
    "/camera/depth/camera_info:sensor_msgs/msg/CameraInfo",
    "/camera/instances/image_raw:sensor_msgs/msg/Image",
    "/camera/instances/categories:std_msgs/msg/String",
    "/odom:nav_msgs/msg/Odometry",
    "/cmd_vel:geometry_msgs/msg/Twist",
    "/sim/ground_truth/odom:nav_msgs/msg/Odometry",
    "/sim/scene:std_msgs/msg/String",
    "/scanbot/pose:nav_msgs/msg/Odometry",
    # the grid comes with every camera frame (0.5 MB each on a 36 m map): 1 Hz is plenty offline
    "/scanbot/occupancy:nav_msgs/msg/OccupancyGrid@1.0",
    # the whole map every 5 s (MB each, and float points compress only ~2.4×): every 30 s in the
    # bag, the final one always (the depth frames and poses are all there for a replay)
    "/scanbot/map_cloud:sensor_msgs/msg/PointCloud2@30.0",
    "/scanbot/object_map:sensor_msgs/msg/PointCloud2",
    "/scanbot/roi_goal:geometry_msgs/msg/PoseStamped",
    "/scanbot/nbv_goal:geometry_msgs/msg/PoseStamped",
    "/scanbot/path:nav_msgs/msg/Path",
    "/scanbot/navigation_result:std_msgs/msg/String",
    "/scanbot/mission:std_msgs/msg/String",
    "/diagnostics:diagnostic_msgs/msg/DiagnosticArray",
]
#: Topics recorded with the LATCHED profile (their publishers are transient-local).
LATCHED_TOPICS = {"/camera/instances/categories", "/sim/scene", "/scanbot/occupancy",
                  "/scanbot/quality_map", "/scanbot/map_cloud", "/scanbot/object_map"}  # fmt: skip
SENSOR_TOPICS = {"/camera/depth/image_raw", "/camera/depth/camera_info",
                 "/camera/instances/image_raw", "/scanbot/frame_cloud"}  # fmt: skip


def parse_topic(spec: str) -> tuple[str, str, float]:
    """'name:pkg/msg/Type[@period_s]' → (name, type, period_s; 0 = every message); ValueError
    naming the problem."""
    if ":" not in spec:
        raise ValueError(f"topics: {spec!r} is not 'name:pkg/msg/Type[@period_s]'")
    name, msgtype = spec.rsplit(":", 1)
    period = 0.0
    if "@" in msgtype:
        msgtype, p = msgtype.split("@", 1)
        try:
            period = float(p)
        except ValueError:
            period = math.nan
        if not (math.isfinite(period) and period >= 0):
            raise ValueError(f"topics: {spec!r}: period {p!r} must be a number of seconds ≥ 0")
    if not name.startswith("/"):
        raise ValueError(f"topics: {name!r} must be an absolute topic name")
    if msgtype not in TYPESTORE.types:
        raise ValueError(f"topics: {msgtype!r} is not a ROS 2 Jazzy message type")
    return name, msgtype, period


def bag_qos(profile):
    """An rclpy ``QoSProfile`` → the rosbags QoS entry the bag's metadata stores."""
    return make_qos(profile.reliability.name.lower(), profile.durability.name.lower(),
                    int(profile.depth), profile.history.name.lower())  # fmt: skip


def message_class(msgtype: str):
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _tf_msg(stamp_ns: int, parent: str, child: str, T: np.ndarray):
    t = TYPESTORE.types
    q = transforms.matrix_to_quat(T[:3, :3])
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return t["geometry_msgs/msg/TransformStamped"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=parent
        ),
        child_frame_id=child,
        transform=t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            rotation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )


def tf_message(stamp_ns: int, parent: str, child: str, T: np.ndarray):
    return TYPESTORE.types["tf2_msgs/msg/TFMessage"](
        transforms=[_tf_msg(stamp_ns, parent, child, T)]
    )


class RecorderNode(Node):
    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        self.declare_parameter("bag_path", "")
        self.declare_parameter("topics", DEFAULT_TOPICS)
        self.declare_parameter("segment_s", 1.0)
        self.declare_parameter("compression", "zstd")
        self.declare_parameter("map_frame", "map")
        self.declare_parameter("odom_frame", "odom")
        self.declare_parameter("base_frame", "base_link")
        self.declare_parameter("camera_frame", "camera_depth_optical_frame")
        self.declare_parameter("camera_height_m", 1.25)
        self.declare_parameter("camera_tilt_deg", 0.0)
        p = {n: self.get_parameter(n).value for n in (
            "bag_path", "topics", "segment_s", "compression", "map_frame", "odom_frame", "base_frame",
            "camera_frame", "camera_height_m", "camera_tilt_deg")}  # fmt: skip
        if not p["bag_path"]:
            raise ValueError("parameter bag_path: required (the bag directory to create)")
        self.frames = p
        self.bag = BagRecorder(p["bag_path"], segment_s=float(p["segment_s"]),
                               compression=str(p["compression"]))  # fmt: skip
        self.bag.add_topic("/tf", "tf2_msgs/msg/TFMessage", TF_QOS)
        self.bag.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", TF_STATIC_QOS)
        self.counts: dict[str, int] = {}
        self.periods_ns: dict[str, int] = {}
        self._last_ns: dict[str, int] = {}  # throttled topics: stamp of the last written message
        self._held: dict[str, tuple[int, bytes]] = {}  # ... and the newest one held back
        for spec in p["topics"]:
            name, msgtype, period = parse_topic(spec)
            if period > 0:
                self.periods_ns[name] = round(period * 1e9)
            profile = (qos.LATCHED if name in LATCHED_TOPICS
                       else qos.SENSOR if name in SENSOR_TOPICS else qos.COMMAND)  # fmt: skip
            self.bag.add_topic(name, msgtype, bag_qos(profile))
            self.create_subscription(
                message_class(msgtype), name, lambda raw, n=name, t=msgtype: self._on_raw(n, t, raw),
                profile, raw=True,
            )  # fmt: skip
        self._T_odom_base: np.ndarray | None = None
        self._static_written = False
        self.get_logger().info(f"recording {len(p['topics'])} topics into {p['bag_path']}")

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_raw(self, topic: str, msgtype: str, raw: bytes) -> None:
        stamp = self._now_ns()
        if not self._static_written:
            self._write_static(stamp)
        period = self.periods_ns.get(topic)
        if period is not None:
            last = self._last_ns.get(topic)
            if last is not None and stamp - last < period:
                self._held[topic] = (stamp, bytes(raw))
                return
            self._last_ns[topic] = stamp
            self._held.pop(topic, None)
        self.bag.write(topic, stamp, raw)
        self.counts[topic] = self.counts.get(topic, 0) + 1
        if msgtype == "nav_msgs/msg/Odometry" and topic in ("/odom", "/scanbot/pose"):
            self._tf_from_odometry(topic, raw)

    def _tf_from_odometry(self, topic: str, raw: bytes) -> None:
        try:
            odo = cv.odometry_to_transform(deserialize_message(bytes(raw), Odometry))
        except ValueError as exc:
            self.get_logger().warning(
                f"{topic}: no TF from a bad pose: {exc}", throttle_duration_sec=5.0
            )
            return
        f = self.frames
        if topic == "/odom":
            self._T_odom_base = odo.T
            msg = tf_message(odo.stamp_ns, f["odom_frame"], f["base_frame"], odo.T)
        else:
            if self._T_odom_base is None:
                return  # map→odom needs odometry first
            T_map_odom = odo.T @ transforms.invert(self._T_odom_base)
            msg = tf_message(odo.stamp_ns, f["map_frame"], f["odom_frame"], T_map_odom)
        self.bag.write_message("/tf", self._now_ns(), msg)

    def _write_static(self, stamp: int) -> None:
        f = self.frames
        a = math.radians(float(f["camera_tilt_deg"]))
        Ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
        R_base_optical = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        T = np.eye(4)
        T[:3, :3] = Ry @ R_base_optical
        T[2, 3] = float(f["camera_height_m"])
        self.bag.write_message(
            "/tf_static", stamp, tf_message(stamp, f["base_frame"], f["camera_frame"], T)
        )
        self._static_written = True

    def close(self) -> None:
        for topic, (stamp, raw) in sorted(self._held.items(), key=lambda kv: kv[1][0]):
            self.bag.write(topic, stamp, raw)  # the newest state of each throttled topic
            self.counts[topic] = self.counts.get(topic, 0) + 1
        self._held.clear()
        self.bag.close()
        self.get_logger().info(
            f"bag closed: {self.bag.path} ({sum(self.counts.values())} messages)"
        )


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = RecorderNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
