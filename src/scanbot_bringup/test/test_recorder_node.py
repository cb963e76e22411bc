"""The recorder node with real rclpy, in-process: raw messages into the bag, plus /tf."""

import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader

from scanbot_bringup.core.bag import TYPESTORE
from scanbot_bringup.recorder_node import RecorderNode, parse_topic
from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.transforms import se2_to_matrix
from scanbot_common.node_utils import EXECUTORS, make_executor


def _spin_then_close(ex, rec, pub_node, done, limit_s=2.0) -> None:
    """Spin until ``done()`` (or ``limit_s``), then close the bag and tear the nodes down."""
    end = time.monotonic() + limit_s
    while not done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    rec.close()
    ex.shutdown()
    rec.destroy_node()
    pub_node.destroy_node()


@pytest.mark.parametrize("executor", EXECUTORS)
def test_records_topics_and_the_live_tf_with_their_qos(rclpy_context, tmp_path, executor):
    """/odom and the graph's own /tf and /tf_static go into the bag as published; the static
    transform, latched before the recorder started, still arrives (transient local) — in
    either executor the node can spin in."""
    from nav_msgs.msg import Odometry
    from tf2_msgs.msg import TFMessage

    pub_node = rclpy.create_node("pub", context=rclpy_context)
    static_pub = pub_node.create_publisher(TFMessage, "/tf_static", qos.TF_STATIC)
    T_cam = se2_to_matrix(0.0, 0.0, 0.0)
    T_cam[2, 3] = 1.25
    static_pub.publish(cv.tf_message(cv.transform_to_tf(T_cam, "base_link", "camera")))
    bag = tmp_path / "bag"
    topics = ["/odom:nav_msgs/msg/Odometry", "/tf:tf2_msgs/msg/TFMessage",
              "/tf_static:tf2_msgs/msg/TFMessage"]  # fmt: skip
    rec = RecorderNode(
        context=rclpy_context,
        parameter_overrides=[
            Parameter("bag_path", value=str(bag)),
            Parameter("topics", value=topics),
            Parameter("segment_s", value=0.2),
        ],
    )
    odom_pub = pub_node.create_publisher(Odometry, "/odom", qos.COMMAND)
    tf_pub = pub_node.create_publisher(TFMessage, "/tf", qos.TF)
    ex = make_executor(executor, rclpy_context)
    ex.add_node(rec)
    ex.add_node(pub_node)
    deadline = time.monotonic() + 10
    while (odom_pub.get_subscription_count() == 0 or tf_pub.get_subscription_count() == 0) and (
        time.monotonic() < deadline
    ):
        ex.spin_once(timeout_sec=0.05)
    T_odom = se2_to_matrix(1.0, 0.0, 0.0)
    for i in range(20):
        odom_pub.publish(cv.transform_to_odometry(T_odom, "odom", "base_link", i))
        tf_pub.publish(cv.tf_message(cv.transform_to_tf(T_odom, "odom", "base_link", i)))
        for _ in range(3):
            ex.spin_once(timeout_sec=0.02)
    _spin_then_close(
        ex, rec, pub_node, lambda: sum(rec.counts.values()) >= 41 and "/tf_static" in rec.counts
    )

    with Reader(bag) as r:
        offered = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
        counts = {c.topic: 0 for c in r.connections}
        edges = set()
        for c, _, raw in r.messages():
            counts[c.topic] += 1
            if c.topic in ("/tf", "/tf_static"):
                for t in TYPESTORE.deserialize_cdr(raw, c.msgtype).transforms:
                    edges.add((c.topic, t.header.frame_id, t.child_frame_id))
    assert counts["/odom"] == 20 and counts["/tf"] == 20
    assert counts["/tf_static"] == 1, "the latched camera mount published before recording"
    assert edges == {("/tf", "odom", "base_link"), ("/tf_static", "base_link", "camera")}
    # the bag states what the publishers offer (replay must re-latch /tf_static)
    assert offered["/tf_static"][0].durability == QosDurability.TRANSIENT_LOCAL
    assert offered["/tf"][0].depth == 100
    (o,) = offered["/odom"]
    assert (o.reliability, o.durability, o.depth) == (
        QosReliability.RELIABLE, QosDurability.VOLATILE, qos.COMMAND.depth)  # fmt: skip


def test_parse_topic_rejects_bad_specs():
    import pytest

    assert parse_topic("/odom:nav_msgs/msg/Odometry") == ("/odom", "nav_msgs/msg/Odometry", 0.0)
    assert parse_topic("/m:nav_msgs/msg/OccupancyGrid@1.5") == (
        "/m", "nav_msgs/msg/OccupancyGrid", 1.5)  # fmt: skip
    for bad in ("odom:nav_msgs/msg/Odometry", "/odom", "/x:nope/msg/Nope",
                "/m:nav_msgs/msg/OccupancyGrid@-1", "/m:nav_msgs/msg/OccupancyGrid@soon"):  # fmt: skip
        with pytest.raises(ValueError, match="topics"):
            parse_topic(bad)


def test_a_throttled_topic_keeps_its_first_and_its_newest_message(rclpy_context, tmp_path):
    from std_msgs.msg import String

    bag = tmp_path / "bag"
    rec = RecorderNode(
        context=rclpy_context,
        parameter_overrides=[
            Parameter("bag_path", value=str(bag)),
            Parameter("topics", value=["/scanbot/mission:std_msgs/msg/String@60.0"]),
        ],
    )
    pub_node = rclpy.create_node("pub", context=rclpy_context)
    pub = pub_node.create_publisher(String, "/scanbot/mission", qos.COMMAND)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(rec)
    ex.add_node(pub_node)
    deadline = time.monotonic() + 10
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    for i in range(5):
        pub.publish(String(data=f"m{i}"))
        for _ in range(3):
            ex.spin_once(timeout_sec=0.02)
    _spin_then_close(ex, rec, pub_node, lambda: "/scanbot/mission" in rec._held)
    with Reader(bag) as r:
        got = [TYPESTORE.deserialize_cdr(raw, c.msgtype).data for c, _, raw in r.messages()
               if c.topic == "/scanbot/mission"]  # fmt: skip
    assert got[0] == "m0" and got[-1] == "m4" and len(got) == 2, got


def test_a_respawned_recorder_goes_on_in_the_next_bag(rclpy_context, tmp_path):
    """Respawned (restore_checkpoint:=true), the recorder leaves the first bag as it is and
    records into bag.2, then bag.3; a fresh start on an existing bag is refused."""
    import pytest

    from scanbot_bringup.recorder_node import continuation_path

    bag = tmp_path / "bag"
    topics = ["/odom:nav_msgs/msg/Odometry"]
    first = RecorderNode(context=rclpy_context, parameter_overrides=[
        Parameter("bag_path", value=str(bag)), Parameter("topics", value=topics)])  # fmt: skip
    first.close()
    first.destroy_node()
    listed = sorted(p.name for p in bag.iterdir())
    for k in (2, 3):
        again = RecorderNode(context=rclpy_context, parameter_overrides=[
            Parameter("bag_path", value=str(bag)), Parameter("topics", value=topics),
            Parameter("restore_checkpoint", value=True)])  # fmt: skip
        assert again.bag.path == tmp_path / f"bag.{k}"
        again.close()
        again.destroy_node()
        with Reader(tmp_path / f"bag.{k}") as r:
            assert [c.topic for c in r.connections] == ["/odom"]
    assert sorted(p.name for p in bag.iterdir()) == listed, "the first bag was not touched"
    assert continuation_path(tmp_path / "new") == str(tmp_path / "new")
    with pytest.raises(FileExistsError):
        RecorderNode(context=rclpy_context, parameter_overrides=[
            Parameter("bag_path", value=str(bag)), Parameter("topics", value=topics)])  # fmt: skip


def test_the_bags_log_time_stays_monotonic_when_the_clock_jumps_back(rclpy_context, tmp_path):
    """/clock 30 s back mid-recording: the log times go on from where they were (the jump is
    not elapsed time), the messages keep their own stamps; before, the bag's time went back
    and a reader in time order interleaved the two halves of the run."""
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock

    pub_node = rclpy.create_node("pub", context=rclpy_context)
    rec = RecorderNode(context=rclpy_context, parameter_overrides=[
        Parameter("bag_path", value=str(tmp_path / "bag")),
        Parameter("topics", value=["/odom:nav_msgs/msg/Odometry"]),
        Parameter("use_sim_time", value=True)])  # fmt: skip
    clock = pub_node.create_publisher(Clock, "/clock", 10)
    odom_pub = pub_node.create_publisher(Odometry, "/odom", qos.COMMAND)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(rec)
    ex.add_node(pub_node)
    deadline = time.monotonic() + 10
    while odom_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    stamps = [40 + 0.1 * i for i in range(10)] + [10 + 0.1 * i for i in range(10)]
    for t in stamps:
        ns = round(t * 1e9)
        clock.publish(Clock(clock=cv.ns_to_time(ns)))
        end = time.monotonic() + 2
        while rec.get_clock().now().nanoseconds != ns and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        odom_pub.publish(cv.transform_to_odometry(se2_to_matrix(t, 0.0, 0.0), "odom",
                                                  "base_link", ns))  # fmt: skip
        for _ in range(3):
            ex.spin_once(timeout_sec=0.01)
    _spin_then_close(ex, rec, pub_node, lambda: rec.counts.get("/odom", 0) >= 20)
    with Reader(tmp_path / "bag") as r:
        rows = [(ts, TYPESTORE.deserialize_cdr(raw, c.msgtype).header.stamp.sec)
                for c, ts, raw in r.messages()]  # fmt: skip
    assert len(rows) == 20
    log = [ts for ts, _ in rows]
    assert log == sorted(log) and log[-1] - log[0] < 3e9, "no jump in the bag's time"
    assert [sec for _, sec in rows][10:] == [10] * 10, "the messages keep their own stamps"


def test_sensor_streams_of_any_name_are_recorded_best_effort():
    """A best-effort subscription matches best-effort and reliable publishers: the Fetch head
    camera's stream (best-effort, its own topic name) was refused by a reliable one."""
    from rclpy.qos import ReliabilityPolicy

    from scanbot_bringup.recorder_node import topic_qos

    for name, msgtype in (("/head_camera/depth_registered/image_raw", "sensor_msgs/msg/Image"),
                          ("/head_camera/depth_registered/camera_info",
                           "sensor_msgs/msg/CameraInfo"),
                          ("/scanbot/frame_cloud", "sensor_msgs/msg/PointCloud2")):  # fmt: skip
        assert topic_qos(name, msgtype).reliability == ReliabilityPolicy.BEST_EFFORT, name
    assert topic_qos("/odom", "nav_msgs/msg/Odometry") == qos.COMMAND
    assert topic_qos("/scanbot/map_cloud", "sensor_msgs/msg/PointCloud2") == qos.LATCHED
