"""Fuzzing the running perception nodes over DDS (issue #17, item 1).

For every input topic of ``slam_fusion`` and ``quality_map``, hypothesis generates messages —
malformed (wrong sizes, steps, encodings, field layouts, truncated data, non-unit quaternions,
nanoseconds ≥ 1e9) and valid-but-extreme (NaN / inf, empty, huge values, wrong frames,
repeated and backward stamps) — and publishes each to the node running in this process. Pass:
no callback raises (an exception in a callback fails the test through the executor), the node
still answers its save service, every malformed message is counted in its rejects, and its map
state after the malformed ones equals the state before them.

Examples per topic: ``SCANBOT_FUZZ_EXAMPLES`` (default 40 in ``make test``; ``make fuzz``
runs 1,000)."""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest
import rclpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField
from std_msgs.msg import String
from std_srvs.srv import Trigger

from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.quality_map_node import QualityMapNode
from scanbot_perception.slam_fusion_node import SlamFusionNode

EXAMPLES = int(os.environ.get("SCANBOT_FUZZ_EXAMPLES", "40"))
INTR = CameraIntrinsics.from_fov(32, 24, 60.0)
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
SEC = 1_000_000_000

FRAMES = st.sampled_from(["map", "odom", "base_link", "camera_depth_optical_frame", "", "x" * 300])
FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
NANOSEC_BAD = st.integers(1_000_000_000, 2**32 - 1)


def _stamp(msg, sec: int, nanosec: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    return msg


# ---------------------------------------------------------------- strategies: malformed


@st.composite
def bad_clouds(draw):
    """PointCloud2 whose layout and data disagree, or whose stamp is invalid."""
    m = PointCloud2()
    m.header.frame_id = "map"
    names = draw(st.lists(st.sampled_from(["x", "y", "z", "instance", "rgb", ""]), max_size=5))
    m.fields = [
        PointField(name=n, offset=draw(st.integers(0, 64)), datatype=draw(st.integers(0, 9)),
                   count=draw(st.integers(0, 3)))
        for n in names
    ]  # fmt: skip
    m.height, m.width = draw(st.integers(0, 4)), draw(st.integers(0, 64))
    m.point_step, m.row_step = draw(st.integers(0, 64)), draw(st.integers(0, 4096))
    m.is_bigendian = draw(st.booleans())
    m.data = draw(st.binary(max_size=2048))
    m.is_dense = draw(st.booleans())
    broken_stamp = draw(st.booleans())
    _stamp(m, draw(st.integers(0, 100)), draw(NANOSEC_BAD) if broken_stamp else 0)
    consistent = (
        not broken_stamp and {"x", "y", "z"} <= set(names) and m.point_step >= 12
        and m.row_step == m.point_step * m.width and len(m.data) == m.row_step * m.height
    )  # fmt: skip
    if consistent:  # by chance a valid layout: break it for sure
        m.data = bytes(m.data)[:-1] if len(m.data) else b"\x00"
    return m


@st.composite
def bad_odometry(draw, frame="map"):
    """Odometry with NaN / inf / non-unit orientation or position, or an invalid stamp."""
    m = Odometry()
    m.header.frame_id, m.child_frame_id = frame, "base_link"
    p, q = m.pose.pose.position, m.pose.pose.orientation
    p.x, p.y, p.z = draw(FLOATS), draw(FLOATS), draw(FLOATS)
    q.x, q.y, q.z, q.w = draw(FLOATS), draw(FLOATS), draw(FLOATS), draw(FLOATS)
    nano = draw(st.integers(0, 2**32 - 1))
    _stamp(m, draw(st.integers(0, 100)), nano)
    finite = all(math.isfinite(v) for v in (p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    norm = math.hypot(q.x, q.y, q.z, q.w) if finite else 0.0
    if finite and abs(norm - 1.0) < 1e-3 and nano < 1_000_000_000:
        q.w = 5.0  # by chance valid: make the quaternion non-unit
    return m


@st.composite
def bad_images(draw, encodings=("32FC1", "16UC1", "rgb8", "mono8", "bogus", "")):
    """Images whose encoding, step, size and data disagree."""
    m = Image()
    m.header.frame_id = "camera_depth_optical_frame"
    m.height, m.width = draw(st.integers(0, 40)), draw(st.integers(0, 40))
    m.encoding = draw(st.sampled_from(encodings))
    m.is_bigendian = draw(st.integers(0, 1))
    m.step = draw(st.integers(0, 200))
    m.data = draw(st.binary(max_size=4096))
    _stamp(m, draw(st.integers(1, 100)), 0)
    bpp = {"32FC1": 4, "16UC1": 2}.get(m.encoding)
    if bpp and m.step == m.width * bpp and len(m.data) == m.step * m.height and m.height:
        m.data = bytes(m.data) + b"\x00"  # by chance consistent: break it
    return m


@st.composite
def bad_camera_info(draw):
    m = CameraInfo()
    m.header.frame_id = "camera_depth_optical_frame"
    m.height, m.width = draw(st.integers(0, 2)), draw(st.integers(0, 2))
    m.k = [draw(FLOATS) for _ in range(9)]
    m.distortion_model = draw(st.sampled_from(["plumb_bob", "", "equidistant"]))
    return m


BAD_JSON = st.one_of(
    st.text(max_size=200),
    st.sampled_from(
        [
            '{"a": 1}',
            "[1, 2]",
            '{"1": 5}',
            '{"-1": "chair"}',
            "null",
            "{",
            '{"1": ""}',
            '{"x": "chair"}',
        ]
    ),  # fmt: skip
).filter(lambda s: not _valid_categories(s))


def _valid_categories(text: str) -> bool:
    from scanbot_perception.node_support import parse_categories

    try:
        parse_categories(text)
    except ValueError:
        return False
    return True


# ---------------------------------------------------------------- harness


class Harness:
    def __init__(self, ctx, node):
        self.node = node
        self.driver = rclpy.create_node("fuzzer", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(node)
        self.ex.add_node(self.driver)
        self.seen: dict[str, int] = {}
        for sub in node.subscriptions:  # count what each input callback was handed
            name, cb = sub.topic_name, sub.callback
            self.seen[name] = 0

            def counted(msg, _cb=cb, _name=name):
                self.seen[_name] += 1
                _cb(msg)

            sub.callback = counted

    def deliver(self, pub, msg, topic: str, timeout_s: float = 5.0) -> int:
        """Publish ``msg`` and spin until the node's callback has run; returns how many times
        it ran (a best-effort message the transport dropped is sent again after 1 s, so a late
        first copy may make it 2)."""
        before = self.seen[topic]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            pub.publish(msg)
            end = min(time.monotonic() + 1.0, deadline)
            while time.monotonic() < end and self.seen[topic] == before:
                self.ex.spin_once(timeout_sec=0.01)
            if self.seen[topic] > before:
                self.settle(0.01)
                return self.seen[topic] - before
        return 0

    def settle(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.005)

    def wait_matched(self, pub) -> None:
        end = time.monotonic() + 10
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)

    def answers(self, service: str) -> bool:
        cli = self.driver.create_client(Trigger, service)
        end = time.monotonic() + 10
        while not cli.service_is_ready() and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)
        fut = cli.call_async(Trigger.Request())
        end = time.monotonic() + 30
        while not fut.done() and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)
        self.driver.destroy_client(cli)
        return fut.done() and fut.result() is not None

    def close(self):
        self.ex.shutdown()
        self.driver.destroy_node()
        self.node.destroy_node()


def _fuzz_topic(h, pub, topic, strategy, state, rejects):
    """Every malformed example reaches the node, is counted, and leaves ``state()`` as it
    was."""
    h.wait_matched(pub)
    before = state()
    delivered = []

    @FUZZ
    @given(strategy)
    def one(msg):
        n, seen = sum(rejects().values()), h.seen[topic]
        assert h.deliver(pub, msg, topic), f"{topic}: the node never got the message"
        # every copy the callback was handed (late duplicates included) was refused, counted
        assert sum(rejects().values()) - n == h.seen[topic] - seen, (topic, dict(rejects()), msg)
        delivered.append(1)

    h.settle(0.5)  # late copies of the previous topic's messages land before the baseline
    one()
    # hypothesis may stop early once a small strategy is exhausted, but not before many
    assert len(delivered) >= min(EXAMPLES, 25), (topic, len(delivered))
    print(f"fuzz {topic}: {len(delivered)} malformed messages, all refused and counted")
    assert state() == before, f"{topic}: malformed input changed the map"


# ---------------------------------------------------------------- quality_map


@pytest.fixture
def qmap(rclpy_context, tmp_path):
    node = QualityMapNode(context=rclpy_context, parameter_overrides=[
        Parameter("map.map_size_m", value=9.0),
        Parameter("output_dir", value=str(tmp_path / "run")),
    ])  # fmt: skip
    h = Harness(rclpy_context, node)
    yield h
    h.close()


def _qmap_state(node):
    return None if node.map is None else (node.frames, node.map.raw().tobytes())


def test_quality_map_survives_malformed_input_on_every_topic(qmap):
    node = qmap.node
    pose_pub = qmap.driver.create_publisher(Odometry, "/scanbot/pose", qos.COMMAND)
    cloud_pub = qmap.driver.create_publisher(PointCloud2, "/scanbot/frame_cloud", qos.SENSOR)
    cats_pub = qmap.driver.create_publisher(String, "/camera/instances/categories",
                                            qos.LATCHED)  # fmt: skip
    # a map with something in it first: one good pose and cloud
    T = np.eye(4)
    qmap.wait_matched(pose_pub)
    assert qmap.deliver(pose_pub, cv.transform_to_odometry(T, "map", "base_link", 1 * SEC),
                        "/scanbot/pose")  # fmt: skip
    good = cv.points_to_cloud(np.array([[1.0, 0.0, 0.5], [1.0, 0.1, 0.6]], np.float32), "map",
                              1 * SEC, np.array([3, 3]))  # fmt: skip
    qmap.wait_matched(cloud_pub)
    assert qmap.deliver(cloud_pub, good, "/scanbot/frame_cloud")
    assert node.frames == 1

    def rejects():
        return node.rejects.counts

    def state():
        return _qmap_state(node)

    _fuzz_topic(qmap, cloud_pub, "/scanbot/frame_cloud", bad_clouds(), state, rejects)
    _fuzz_topic(qmap, pose_pub, "/scanbot/pose", bad_odometry(), state, rejects)
    _fuzz_topic(qmap, cats_pub, "/camera/instances/categories", BAD_JSON.map(
        lambda s: String(data=s)), state, rejects)  # fmt: skip
    # valid layouts, extreme coordinates and ids, each with its pose: fused or refused
    stamp = [50 * SEC]

    @FUZZ
    @given(st.lists(st.tuples(st.floats(width=32), st.floats(width=32), st.floats(width=32),
                              st.integers(0, 2**32 - 1)), max_size=200))  # fmt: skip
    def extreme(points):
        stamp[0] += SEC // 10
        xyz = np.array([p[:3] for p in points], np.float32).reshape(-1, 3)
        inst = np.array([p[3] for p in points], np.uint32)
        pose = cv.transform_to_odometry(T, "map", "base_link", stamp[0])
        assert qmap.deliver(pose_pub, pose, "/scanbot/pose")
        cloud = cv.points_to_cloud(xyz, "map", stamp[0], inst if len(points) else None)
        assert qmap.deliver(cloud_pub, cloud, "/scanbot/frame_cloud")

    extreme()
    assert qmap.answers("/scanbot/quality_map/save")
    # still working: the next good frame is fused
    assert qmap.deliver(pose_pub, cv.transform_to_odometry(T, "map", "base_link", 200 * SEC),
                        "/scanbot/pose")  # fmt: skip
    nxt = cv.points_to_cloud(np.array([[-1.0, 0.0, 0.5]], np.float32), "map", 200 * SEC)
    assert qmap.deliver(cloud_pub, nxt, "/scanbot/frame_cloud")
    assert node.frames >= 2


# ---------------------------------------------------------------- slam_fusion


@pytest.fixture
def slam(rclpy_context, tmp_path):
    node = SlamFusionNode(context=rclpy_context, parameter_overrides=[
        Parameter("tsdf.block_count", value=2000),
        Parameter("output_dir", value=str(tmp_path / "run")),
    ])  # fmt: skip
    h = Harness(rclpy_context, node)
    yield h
    h.close()


def _slam_state(node):
    return (node.frames, node.tsdf.blocks_used, len(node.objects),
            None if node.intrinsics is None else node.intrinsics)  # fmt: skip


def test_slam_fusion_survives_malformed_input_on_every_topic(slam):
    node = slam.node

    def rejects():
        return node.rejects.counts

    def state():
        return _slam_state(node)

    info_pub = slam.driver.create_publisher(CameraInfo, "/camera/depth/camera_info", qos.SENSOR)
    _fuzz_topic(slam, info_pub, "/camera/depth/camera_info", bad_camera_info(), state, rejects)
    assert node.intrinsics is None
    # then a valid camera: the image topics are parsed, not refused for want of it
    info = cv.intrinsics_to_camera_info(INTR, "camera_depth_optical_frame")
    assert slam.deliver(info_pub, info, "/camera/depth/camera_info")
    assert node.intrinsics is not None
    pubs = {
        "/camera/depth/image_raw": (Image, qos.SENSOR, bad_images()),
        "/camera/instances/image_raw": (
            Image,
            qos.SENSOR,
            bad_images(("16UC1", "32SC1", "32FC1", "mono8", "bogus")),
        ),  # fmt: skip
        "/odom": (Odometry, qos.COMMAND, bad_odometry("odom")),
        "/camera/instances/categories": (
            String,
            qos.LATCHED,
            BAD_JSON.map(lambda s: String(data=s)),
        ),  # fmt: skip
    }
    for topic, (kind, profile, strategy) in pubs.items():
        pub = slam.driver.create_publisher(kind, topic, profile)
        _fuzz_topic(slam, pub, topic, strategy, state, rejects)
    # valid layouts, extreme values (NaN, ±inf, ≤ 0, huge depths) with their odometry: fused
    # or refused, never a crash
    depth_pub = slam.driver.create_publisher(Image, "/camera/depth/image_raw", qos.SENSOR)
    odom_pub = slam.driver.create_publisher(Odometry, "/odom", qos.COMMAND)
    stamp = [100 * SEC]

    n_px = INTR.width * INTR.height

    @FUZZ
    @given(st.floats(width=32), st.lists(st.tuples(st.integers(0, n_px - 1),
                                                   st.floats(width=32)), max_size=60),
           st.sampled_from(["32FC1", "16UC1"]))  # fmt: skip
    def extreme(base, specials, encoding):
        stamp[0] += SEC // 10
        values = np.full(n_px, base, np.float32)
        for i, v in specials:
            values[i] = v
        depth = values.reshape(INTR.height, INTR.width)
        assert slam.deliver(odom_pub, cv.transform_to_odometry(np.eye(4), "odom", "base_link",
                                                               stamp[0]), "/odom")  # fmt: skip
        if encoding == "16UC1":
            msg = cv.metres_to_depth_image(np.clip(np.nan_to_num(depth), 0, 60), "cam",
                                           stamp[0], "16UC1")  # fmt: skip
        else:
            msg = cv.numpy_to_image(depth, "32FC1", "camera_depth_optical_frame", stamp[0])
        assert slam.deliver(depth_pub, msg, "/camera/depth/image_raw")

    extreme()
    # alive: its save service answers (nothing fused yet, so it says so)
    assert slam.answers("/scanbot/save")
