"""Real rclpy, in-process: converted messages survive DDS serialization on a private domain."""

import time

import numpy as np
import pytest
import rclpy
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Image, PointCloud2
from std_msgs.msg import UInt8MultiArray

from scanbot_common import conversions as cv
from scanbot_common import dds, qos
from scanbot_common.core import transforms
from scanbot_common.core.grid import GridMap


def _exchange(ctx, msg_type, msg, profile, timeout_s=10.0):
    node = rclpy.create_node("roundtrip", context=ctx)
    got = []
    node.create_subscription(msg_type, "/scanbot_test/topic", got.append, profile)
    pub = node.create_publisher(msg_type, "/scanbot_test/topic", profile)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        deadline = time.monotonic() + timeout_s
        while not got and time.monotonic() < deadline:
            pub.publish(msg)
            ex.spin_once(timeout_sec=0.1)
        return got[0] if got else None
    finally:
        ex.shutdown()
        node.destroy_node()


def test_fixture_sets_private_domain_and_profile(ros_domain):
    import os

    assert 1 <= ros_domain <= dds.MAX_DOMAIN_ID
    assert os.environ["ROS_DOMAIN_ID"] == str(ros_domain)
    assert os.environ[dds.PROFILE_VAR] == str(dds.profile_path())
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


@pytest.mark.parametrize("encoding", ["32FC1", "16UC1"])
def test_depth_image_over_dds(rclpy_context, encoding):
    depth = np.random.default_rng(1).uniform(0.3, 8.0, (480, 640)).astype(np.float32)
    depth[::7, ::5] = np.nan
    msg = cv.metres_to_depth_image(depth, "camera_depth_optical_frame", 42, encoding)
    got = _exchange(rclpy_context, Image, msg, qos.SENSOR)
    assert got is not None, "no image received over DDS within 10 s"
    back = cv.depth_image_to_metres(got)
    tol = 0.0 if encoding == "32FC1" else 5e-4
    np.testing.assert_array_equal(np.isnan(back), np.isnan(depth))
    np.testing.assert_allclose(back[~np.isnan(back)], depth[~np.isnan(depth)], atol=tol)
    assert cv.time_to_ns(got.header.stamp) == 42


def test_cloud_grid_pose_and_multiarray_over_dds(rclpy_context):
    rng = np.random.default_rng(2)
    xyz = rng.normal(size=(50_000, 3)).astype(np.float32)
    inst = rng.integers(0, 40, 50_000)
    got = _exchange(
        rclpy_context, PointCloud2, cv.points_to_cloud(xyz, "map", 1, inst), qos.SENSOR
    )
    assert got is not None
    xyz2, inst2 = cv.cloud_to_points(got)
    np.testing.assert_array_equal(xyz2, xyz)
    np.testing.assert_array_equal(inst2, inst)

    grid = GridMap(rng.choice([-1, 0, 100], (720, 720)).astype(np.int8), 0.05, (-18.0, -18.0))
    got = _exchange(rclpy_context, OccupancyGrid, cv.grid_to_occupancy(grid), qos.LATCHED)
    np.testing.assert_array_equal(cv.occupancy_to_grid(got).data, grid.data)

    T = transforms.se2_to_matrix(1.5, -0.5, 2.0)
    got = _exchange(
        rclpy_context, Odometry, cv.transform_to_odometry(T, "map", "base_link"), qos.COMMAND
    )
    np.testing.assert_allclose(cv.odometry_to_transform(got).T, T, atol=1e-12)

    chw = rng.integers(0, 255, (21, 64, 64), dtype=np.uint8)
    names = [f"c{i}" for i in range(21)]
    got = _exchange(rclpy_context, UInt8MultiArray, cv.chw_to_multiarray(chw, names), qos.LATCHED)
    back, names2 = cv.multiarray_to_chw(got)
    np.testing.assert_array_equal(back, chw)
    assert list(names2) == names


def test_qos_profiles_and_lookup():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    assert qos.SENSOR.reliability == ReliabilityPolicy.BEST_EFFORT and qos.SENSOR.depth == 5
    assert qos.LATCHED.durability == DurabilityPolicy.TRANSIENT_LOCAL and qos.LATCHED.depth == 1
    assert qos.COMMAND.reliability == ReliabilityPolicy.RELIABLE and qos.COMMAND.depth == 10
    assert qos.qos_from_name(" Latched ") is qos.LATCHED
    with pytest.raises(ValueError, match="unknown profile"):
        qos.qos_from_name("fast")
