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

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import String

from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.camera import CameraIntrinsics
from scanbot_common.fuzzing import (
    FUZZ,
    Harness,
    bad_camera_info,
    bad_clouds,
    bad_images,
    bad_odometry,
    fuzz_topic,
)
from scanbot_perception.quality_map_node import QualityMapNode
from scanbot_perception.slam_fusion_node import SlamFusionNode

INTR = CameraIntrinsics.from_fov(32, 24, 60.0)
SEC = 1_000_000_000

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

    fuzz_topic(qmap, cloud_pub, "/scanbot/frame_cloud", bad_clouds(), state, rejects)
    fuzz_topic(qmap, pose_pub, "/scanbot/pose", bad_odometry(), state, rejects)
    fuzz_topic(qmap, cats_pub, "/camera/instances/categories", BAD_JSON.map(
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
    fuzz_topic(slam, info_pub, "/camera/depth/camera_info", bad_camera_info(), state, rejects)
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
        fuzz_topic(slam, pub, topic, strategy, state, rejects)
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
