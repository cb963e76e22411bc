"""The recorder node: writes a crash-safe rosbag2 bag of the run.

Subscribes to every configured topic with ``raw=True`` (no deserialisation: the CDR bytes go
straight into the bag) and stamps each message with the node clock (sim time when
``use_sim_time``). ``/tf`` and ``/tf_static`` are recorded as the graph publishes them (the
simulator's odom→base_link and camera mount, slam_fusion's map→odom; on a robot its drivers'),
so RViz and Foxglove place every frame of the bag.

Parameters: ``bag_path`` (directory to create), ``topics`` (``"name:pkg/msg/Type"`` strings,
optionally ``"name:pkg/msg/Type@period_s"``: at most one message per period of node-clock time,
the newest held back one always written at close, so a map's final state is in the bag),
Log times are the node clock minus its jumps (``JumpAwareTime``), monotonic when /clock jumps.
``segment_s`` (durability granularity: a SIGKILL loses at most this much), ``compression``
(``zstd`` MCAP chunk compression, the default, or ``none``). It spins in the executor
``SCANBOT_EXECUTOR`` names, as every node (``scanbot_common.node_utils.run_node``; it takes ~250
messages per second of sim time, so the executor's cost per message is most of its CPU). Started with
``restore_checkpoint`` (the launcher adds it on a respawn) it records into the next free
``<bag_path>.<n>`` instead, leaving the bag of the instance that died as it was. Each topic's ``offered_qos_profiles`` in the
bag's metadata is the profile its publishers offer (``scanbot_common.qos``; tf2's for /tf and
/tf_static), so a replay republishes the latched topics as transient-local.
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from scanbot_bringup.core.bag import TYPESTORE, BagRecorder, make_qos
from scanbot_common import qos
from scanbot_common.node_utils import JumpAwareTime, executor_kind, spin

DEFAULT_TOPICS = [
    "/tf:tf2_msgs/msg/TFMessage",
    "/tf_static:tf2_msgs/msg/TFMessage",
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
    # the whole map and object map every 5 s (MB each; float points compress only ~2.4×): every
    # 30 s in the bag, the final ones always (the depth frames and poses are all in for replay)
    "/scanbot/map_cloud:sensor_msgs/msg/PointCloud2@30.0",
    "/scanbot/object_map:sensor_msgs/msg/PointCloud2@30.0",
    "/scanbot/roi_goal:geometry_msgs/msg/PoseStamped",
    "/scanbot/nbv_goal:geometry_msgs/msg/PoseStamped",
    "/scanbot/path:nav_msgs/msg/Path",
    "/scanbot/navigation_result:std_msgs/msg/String",
    "/scanbot/mission:std_msgs/msg/String",
    "/scanbot/progress:std_msgs/msg/Float64MultiArray",
    "/scanbot/markers:visualization_msgs/msg/MarkerArray",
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


def continuation_path(bag_path) -> str:
    """Where a respawned recorder goes on: ``bag_path`` if it does not exist yet, else the
    first free ``<bag_path>.<n>`` (n = 2, 3, …) beside it."""
    base = Path(bag_path)
    if not base.exists():
        return str(base)
    n = 2
    while base.with_name(f"{base.name}.{n}").exists():
        n += 1
    return str(base.with_name(f"{base.name}.{n}"))


#: message types recorded best-effort on any topic not listed above: sensor streams, which
#: drivers publish best-effort (SensorDataQoS) or reliable — a best-effort subscription
#: matches both (a reliable one refused the Fetch head camera's best-effort stream)
SENSOR_TYPES = {"sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo",
                "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/PointCloud2",
                "sensor_msgs/msg/LaserScan"}  # fmt: skip


def topic_qos(name: str, msgtype: str = ""):
    """The profile a topic's publishers offer (and the recorder subscribes with)."""
    if name == "/tf":
        return qos.TF
    if name == "/tf_static":
        return qos.TF_STATIC
    if name in LATCHED_TOPICS:
        return qos.LATCHED
    return qos.SENSOR if name in SENSOR_TOPICS or msgtype in SENSOR_TYPES else qos.COMMAND


def bag_qos(profile):
    """An rclpy ``QoSProfile`` → the rosbags QoS entry the bag's metadata stores."""
    return make_qos(profile.reliability.name.lower(), profile.durability.name.lower(),
                    int(profile.depth), profile.history.name.lower())  # fmt: skip


def message_class(msgtype: str):
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class RecorderNode(Node):
    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        self.declare_parameter("bag_path", "")
        self.declare_parameter("topics", DEFAULT_TOPICS)
        self.declare_parameter("segment_s", 1.0)
        self.declare_parameter("compression", "zstd")
        # set by the launcher on a respawn: the first bag stays as it is (crash-safe: its
        # complete segments are listed), the recording goes on in the next free one
        self.declare_parameter("restore_checkpoint", False)
        p = {n: self.get_parameter(n).value for n in ("bag_path", "topics", "segment_s",
                                                      "compression", "restore_checkpoint")}  # fmt: skip
        if not p["bag_path"]:
            raise ValueError("parameter bag_path: required (the bag directory to create)")
        path = continuation_path(p["bag_path"]) if p["restore_checkpoint"] else p["bag_path"]
        self.bag = BagRecorder(path, segment_s=float(p["segment_s"]),
                               compression=str(p["compression"]))  # fmt: skip
        self.counts: dict[str, int] = {}
        self.time = JumpAwareTime(self)
        self.periods_ns: dict[str, int] = {}
        self._last_ns: dict[str, int] = {}  # throttled topics: stamp of the last written message
        self._held: dict[str, tuple[int, bytes]] = {}  # ... and the newest one held back
        for spec in p["topics"]:
            name, msgtype, period = parse_topic(spec)
            if period > 0:
                self.periods_ns[name] = round(period * 1e9)
            profile = topic_qos(name, msgtype)
            self.bag.add_topic(name, msgtype, bag_qos(profile))
            self.create_subscription(
                message_class(msgtype), name, lambda raw, n=name: self._on_raw(n, raw),
                profile, raw=True,
            )  # fmt: skip
        self.get_logger().info(f"recording {len(p['topics'])} topics into {path}")

    def _now_ns(self) -> int:
        """The log time of a message: the node clock minus its jumps, so the bag's time stays
        monotonic (and a throttle period stays a period) when /clock jumps; each message
        keeps its own header stamp."""
        return self.time.now_ns()

    def _on_raw(self, topic: str, raw: bytes) -> None:
        stamp = self._now_ns()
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
    kind = executor_kind()
    rclpy.init(args=args)
    node = None
    try:
        node = RecorderNode()
        spin(node, kind)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
