"""The two nodes in-process with real rclpy on a private domain: every bad-input case is sent
over DDS; the node logs, counts and skips it, keeps running and keeps its map."""

import json
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import String, UInt8MultiArray
from std_srvs.srv import Trigger
from synthetic import MOUNT, base_pose, render

from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.quality_map_node import QualityMapNode
from scanbot_perception.slam_fusion_node import SlamFusionNode

INTR = CameraIntrinsics.from_fov(80, 60, 60.0)
ROOM = ((-3.0, -2.5, 0.0), (3.0, 2.5, 2.5))
BOXES = [((1.5, -2.5, 0), (2.5, -1.8, 0.9)), ((0.2, 0.8, 0), (0.8, 1.4, 0.75))]
SEC = 1_000_000_000


class Harness:
    """A driver node and the node under test on one executor."""

    def __init__(self, ctx, node):
        self.ctx, self.node = ctx, node
        self.driver = rclpy.create_node("driver", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(node)
        self.ex.add_node(self.driver)
        self.got: dict[str, list] = {}

    def pub(self, msg_type, topic, profile):
        return self.driver.create_publisher(msg_type, topic, profile)

    def listen(self, msg_type, topic, profile):
        self.got[topic] = []
        self.driver.create_subscription(msg_type, topic, self.got[topic].append, profile)

    def spin_until(self, cond, timeout_s=10.0, resend=None):
        """Spin until ``cond()``; call ``resend()`` every 0.5 s meanwhile (best effort)."""
        deadline = time.monotonic() + timeout_s
        next_send = 0.0
        while time.monotonic() < deadline:
            if resend is not None and time.monotonic() >= next_send:
                resend()
                next_send = time.monotonic() + 0.5
            self.ex.spin_once(timeout_sec=0.05)
            if cond():
                return True
        return False

    def close(self):
        self.ex.shutdown()
        self.driver.destroy_node()
        self.node.destroy_node()


def _depth_msg(stamp_ns, T_map_base=None):
    T = base_pose(-1.0, -1.0, 0.4) if T_map_base is None else T_map_base
    depth, ids = render(INTR, T @ MOUNT, ROOM, BOXES, 6.0)
    return (
        cv.metres_to_depth_image(depth, "camera_depth_optical_frame", stamp_ns),
        cv.ids_to_instance_image(ids, "camera_depth_optical_frame", stamp_ns),
    )


def _odom(stamp_ns, T):
    return cv.transform_to_odometry(T, "odom", "base_link", stamp_ns)


@pytest.fixture
def slam(rclpy_context, tmp_path):
    node = SlamFusionNode(
        context=rclpy_context,
        parameter_overrides=[
            Parameter("tsdf.block_count", value=2000),
            Parameter("camera_xyz_m", value=[0.0, 0.0, 1.0]),
            Parameter("map_cloud_period_s", value=0.3),
            Parameter("object_map_period_s", value=0.3),
            Parameter("diagnostics_period_s", value=0.3),
            Parameter("output_dir", value=str(tmp_path / "run")),
        ],
    )
    h = Harness(rclpy_context, node)
    yield h
    h.close()


def _map_state(node):
    return (
        node.frames,
        node.tsdf.blocks_used,
        len(node.objects),
        node.objects.hits[: len(node.objects)].sum(),
    )


def _camera_up(h):
    """Depth and odometry publishers to the slam_fusion node of ``h``, a listener on its pose,
    and its camera_info delivered: (depth_pub, odom_pub)."""
    depth_pub = h.pub(Image, "/camera/depth/image_raw", qos.SENSOR)
    info_pub = h.pub(CameraInfo, "/camera/depth/camera_info", qos.SENSOR)
    odom_pub = h.pub(Odometry, "/odom", qos.COMMAND)
    h.listen(Odometry, "/scanbot/pose", qos.COMMAND)
    info = cv.intrinsics_to_camera_info(INTR, "camera_depth_optical_frame")
    assert h.spin_until(
        lambda: h.node.intrinsics is not None, resend=lambda: info_pub.publish(info)
    )
    return depth_pub, odom_pub


def test_a_depth_frame_ahead_of_its_odometry_waits_for_it(slam):
    """A node busy for a moment finds the depth image before the odometry queued behind it;
    the frame is held (not rejected for want of a pose) and fused when the odometry comes.
    The graph lost a frame this way every 30 s of sim time, stalling the simulator's lockstep."""
    node = slam.node
    depth_pub, odom_pub = _camera_up(slam)
    T0 = base_pose(-1.0, -1.0, 0.4)
    odom_pub.publish(_odom(1 * SEC, T0))  # odometry up to 1 s ...
    depth, _ = _depth_msg(2 * SEC)  # ... and the frame of 2 s (> max_odom_age_s ahead)
    assert slam.spin_until(
        lambda: node._pending is not None, resend=lambda: depth_pub.publish(depth)
    )
    assert node.frames == 0 and node.rejects.counts["no_pose"] == 0
    odom_pub.publish(_odom(2 * SEC, T0))
    assert slam.spin_until(lambda: node.frames == 1, timeout_s=5.0)
    assert node.rejects.counts["no_pose"] == 0
    assert slam.spin_until(lambda: slam.got["/scanbot/pose"])
    assert cv.time_to_ns(slam.got["/scanbot/pose"][-1].header.stamp) == 2 * SEC


def test_slam_fusion_skips_bad_input_and_keeps_its_map(slam):
    node = slam.node
    depth_pub = slam.pub(Image, "/camera/depth/image_raw", qos.SENSOR)
    info_pub = slam.pub(CameraInfo, "/camera/depth/camera_info", qos.SENSOR)
    inst_pub = slam.pub(Image, "/camera/instances/image_raw", qos.SENSOR)
    cat_pub = slam.pub(String, "/camera/instances/categories", qos.LATCHED)
    odom_pub = slam.pub(Odometry, "/odom", qos.COMMAND)
    for topic, t in [
        ("/scanbot/pose", Odometry),
        ("/scanbot/frame_cloud", PointCloud2),
        ("/diagnostics", DiagnosticArray),
    ]:
        slam.listen(t, topic, qos.SENSOR if t is PointCloud2 else qos.COMMAND)
    slam.listen(PointCloud2, "/scanbot/map_cloud", qos.LATCHED)
    slam.listen(PointCloud2, "/scanbot/object_map", qos.LATCHED)
    counts = node.rejects.counts

    def expect(reason, send, n=1):
        before = counts[reason]
        ok = slam.spin_until(lambda: counts[reason] >= before + n, resend=send)
        assert ok, f"the node never counted {reason!r}; counts: {dict(counts)}"

    # no camera_info yet: depth is skipped
    depth, inst = _depth_msg(1 * SEC)
    expect("no_camera_info", lambda: depth_pub.publish(depth))

    info = cv.intrinsics_to_camera_info(INTR, "camera_depth_optical_frame")
    assert slam.spin_until(
        lambda: node.intrinsics is not None, resend=lambda: info_pub.publish(info)
    )
    cat_pub.publish(String(data=json.dumps({"1": "table", "2": "chair"})))
    T0 = base_pose(-1.0, -1.0, 0.4)
    odom_pub.publish(_odom(1 * SEC, T0))
    inst_pub.publish(inst)
    ok = slam.spin_until(lambda: node.frames >= 1, resend=lambda: depth_pub.publish(depth))
    assert ok and slam.spin_until(
        lambda: slam.got["/scanbot/pose"] and slam.got["/scanbot/frame_cloud"]
    )
    assert slam.spin_until(lambda: node.categories == {1: "table", 2: "chair"})
    cloud = slam.got["/scanbot/frame_cloud"][-1]
    xyz, ids = cv.cloud_to_points(cloud)
    assert len(xyz) > 300 and cloud.header.frame_id == "map"
    assert set(np.unique(ids)) <= {0, 1, 2} and (ids > 0).any()
    state = _map_state(node)
    assert state[2] > 0, "the object map took the labelled boxes"

    bad = []
    # wrong encoding
    m, _ = _depth_msg(2 * SEC)
    m.encoding = "rgb8"
    bad.append(("bad_depth", m))
    # data length ≠ step × height
    m, _ = _depth_msg(2 * SEC)
    m.data = bytes(m.data)[:-4]
    bad.append(("bad_depth", m))
    # size mismatch with camera_info
    small = cv.metres_to_depth_image(np.ones((30, 40), np.float32), "cam", 2 * SEC)
    bad.append(("size_mismatch", small))
    # empty frames: all NaN, all ±inf (REP-118 out-of-range markers), all zero (16UC1)
    for value in (np.nan, np.inf, -np.inf):
        d = np.full((60, 80), value, np.float32)
        bad.append(("empty_frame", cv.numpy_to_image(d, "32FC1", "cam", 2 * SEC)))
    bad.append(
        ("empty_frame", cv.numpy_to_image(np.zeros((60, 80), np.uint16), "16UC1", "cam", 2 * SEC))
    )
    # the last fused frame again (a lockstep simulator re-sending a frame whose
    # acknowledgement never came): not fused again, but its pose and cloud go out again —
    # before, the re-sent first frame was refused and a graph whose quality map missed that
    # frame's cloud waited for an acknowledgement that never came (killtable run, 2026-12-17)
    poses = len(slam.got["/scanbot/pose"])
    bad.append(("depth_frame_repeated", _depth_msg(1 * SEC)[0]))
    # an older stamp
    bad.append(("depth_stamp_not_newer", _depth_msg(SEC // 2)[0]))
    # no odometry near the stamp
    bad.append(("no_pose", _depth_msg(50 * SEC)[0]))
    for reason, msg in bad:
        expect(reason, lambda msg=msg: depth_pub.publish(msg))
        assert _map_state(node) == state, f"{reason}: the map changed"
    assert slam.spin_until(lambda: len(slam.got["/scanbot/pose"]) > poses)
    again = slam.got["/scanbot/pose"][-1]
    assert cv.time_to_ns(again.header.stamp) == 1 * SEC, "the repeated frame's own pose"

    # bad odometry: NaN pose, non-unit quaternion, repeated and older stamps
    o = _odom(3 * SEC, T0)
    o.pose.pose.position.x = float("nan")
    expect("bad_odometry", lambda: odom_pub.publish(o))
    o = _odom(3 * SEC, T0)
    o.pose.pose.orientation.w = 3.0
    expect("bad_odometry", lambda: odom_pub.publish(o))
    expect("odometry_stamp_not_newer", lambda: odom_pub.publish(_odom(1 * SEC, T0)))
    # bad camera_info keeps the last good one; bad categories keep the table
    ci = cv.intrinsics_to_camera_info(INTR, "cam")
    ci.k = [float("nan")] * 9
    expect("bad_camera_info", lambda: info_pub.publish(ci))
    assert node.intrinsics == INTR
    expect("bad_categories", lambda: cat_pub.publish(String(data="{not json")))
    expect("bad_categories", lambda: cat_pub.publish(String(data='{"x": "chair"}')))
    assert node.categories == {1: "table", 2: "chair"}
    # instance image with a wrong encoding
    wrong = cv.numpy_to_image(np.zeros((60, 80), np.float32), "32FC1", "cam", 2 * SEC)
    expect("bad_instances", lambda: inst_pub.publish(wrong))
    assert _map_state(node) == state

    # the node is alive and fuses the next good frame
    T1 = T0 @ base_pose(0.1, 0.0, 0.05)
    odom_pub.publish(_odom(2 * SEC, T1))
    good, _ = _depth_msg(2 * SEC, T1)
    assert slam.spin_until(lambda: node.frames == 2, resend=lambda: depth_pub.publish(good))
    assert node.tsdf.blocks_used >= state[1] and len(node.objects) >= state[2]
    pose_msgs = slam.got["/scanbot/pose"]
    assert slam.spin_until(lambda: cv.time_to_ns(pose_msgs[-1].header.stamp) == 2 * SEC)
    np.testing.assert_allclose(
        cv.odometry_to_transform(pose_msgs[-1]).T[:2, 3], T1[:2, 3], atol=0.05
    )

    # diagnostics report the counts; the latched map cloud arrives
    def diag_has_counts():
        for arr in slam.got["/diagnostics"]:
            for st in arr.status:
                kv = {v.key: v.value for v in st.values}
                if st.name.endswith("slam_fusion") and kv.get("frames") == "2":
                    return int(kv["rejected_total"]) >= len(bad) + 7
        return False

    assert slam.spin_until(diag_has_counts), "diagnostics without the rejection counts"
    assert slam.spin_until(lambda: len(slam.got["/scanbot/map_cloud"]) > 0)
    assert slam.got["/scanbot/map_cloud"][-1].width > 500
    # the object map goes out with it: voxel centres, instance and best quality per voxel
    assert slam.spin_until(lambda: len(slam.got["/scanbot/object_map"]) > 0)
    objects = cv.cloud_to_structured(slam.got["/scanbot/object_map"][-1])
    assert 0 < len(objects) <= len(node.objects)
    assert set(objects["instance"].tolist()) <= set(
        node.objects.instance[: len(node.objects)].tolist()
    )
    assert ((objects["quality"] > 0) & (objects["quality"] <= 1)).all()

    # /scanbot/save writes the coloured meshes, the object summary and the trajectory
    client = slam.driver.create_client(Trigger, "/scanbot/save")
    assert slam.spin_until(lambda: client.service_is_ready())
    fut = client.call_async(Trigger.Request())
    assert slam.spin_until(fut.done, timeout_s=30)
    res = fut.result()
    assert res.success, res.message
    assert "mesh_instances.ply" in res.message and "trajectory.csv" in res.message


@pytest.fixture
def qmap(rclpy_context, tmp_path):
    node = QualityMapNode(
        context=rclpy_context,
        parameter_overrides=[
            Parameter("map.map_size_m", value=9.0),
            Parameter("publish_period_s", value=0.2),
            Parameter("output_dir", value=str(tmp_path / "run")),
        ],
    )
    h = Harness(rclpy_context, node)
    yield h
    h.close()


def _cloud(stamp_ns, xyz, inst=None):
    return cv.points_to_cloud(np.asarray(xyz, np.float32), "map", stamp_ns, inst)


def test_quality_map_skips_bad_input_and_keeps_its_map(qmap):
    node = qmap.node
    cloud_pub = qmap.pub(PointCloud2, "/scanbot/frame_cloud", qos.SENSOR)
    pose_pub = qmap.pub(Odometry, "/scanbot/pose", qos.COMMAND)
    qmap.listen(UInt8MultiArray, "/scanbot/quality_map", qos.LATCHED)
    qmap.listen(OccupancyGrid, "/scanbot/occupancy", qos.LATCHED)
    counts = node.rejects.counts

    def expect(reason, send):
        before = counts[reason]
        ok = qmap.spin_until(lambda: counts[reason] > before, resend=send)
        assert ok, f"the node never counted {reason!r}; counts: {dict(counts)}"

    T = base_pose(0.0, 0.0, 0.0)
    pose = cv.transform_to_odometry(T, "map", "base_link", 1 * SEC)
    pts = [[1.5, 0.0, 0.5], [1.5, 0.02, 0.6], [1.0, 0.5, 0.0]]
    good = _cloud(1 * SEC, pts, np.array([3, 3, 0]))
    assert qmap.spin_until(lambda: node.map is not None, resend=lambda: pose_pub.publish(pose))
    assert qmap.spin_until(lambda: node.frames == 1, resend=lambda: cloud_pub.publish(good))
    assert qmap.spin_until(
        lambda: qmap.got["/scanbot/quality_map"] and qmap.got["/scanbot/occupancy"]
    )
    arr, names = cv.multiarray_to_chw(qmap.got["/scanbot/quality_map"][-1])
    assert arr.shape == (21, 180, 180) and names == node.map.names
    assert arr[names.index("exploration"), 90, 120] == 255
    assert arr[names.index("quality_4"), 90, 120] == 255
    grid = cv.occupancy_to_grid(qmap.got["/scanbot/occupancy"][-1])
    assert grid.data[90, 120] == 100 and grid.data[100, 110] == 0
    before = node.map.raw().copy()

    nan_cloud = _cloud(2 * SEC, [[np.nan, 0, 0.5], [1, 1, 0.5]])
    expect("non_finite_cloud", lambda: cloud_pub.publish(nan_cloud))
    inf_cloud = _cloud(2 * SEC, [[np.inf, 0, 0.5]])
    expect("non_finite_cloud", lambda: cloud_pub.publish(inf_cloud))
    expect("empty_frame", lambda: cloud_pub.publish(_cloud(2 * SEC, np.zeros((0, 3)))))
    broken = _cloud(2 * SEC, [[1, 1, 0.5]])
    broken.data = bytes(broken.data)[:-1]
    expect("bad_cloud", lambda: cloud_pub.publish(broken))
    nofield = _cloud(2 * SEC, [[1, 1, 0.5]])
    nofield.fields = nofield.fields[1:]
    expect("bad_cloud", lambda: cloud_pub.publish(nofield))
    expect("cloud_stamp_not_newer", lambda: cloud_pub.publish(_cloud(1 * SEC, [[1, 1, 0.5]])))
    expect("cloud_stamp_not_newer", lambda: cloud_pub.publish(_cloud(SEC // 2, [[1, 1, 0.5]])))
    p = cv.transform_to_odometry(T, "map", "base_link", 3 * SEC)
    p.pose.pose.orientation.z = float("inf")
    expect("bad_pose", lambda: pose_pub.publish(p))
    expect("pose_stamp_not_newer", lambda: pose_pub.publish(pose))
    np.testing.assert_array_equal(node.map.raw(), before)

    # a cloud whose pose never comes: dropped once a newer pose shows it never will
    orphan = _cloud(5 * SEC, [[2.0, 2.0, 0.5]])
    assert qmap.spin_until(
        lambda: len(node.pending) == 1, resend=lambda: cloud_pub.publish(orphan)
    )
    expect(
        "no_pose",
        lambda: pose_pub.publish(cv.transform_to_odometry(T, "map", "base_link", 10 * SEC)),
    )
    np.testing.assert_array_equal(node.map.raw()[:-1], before[:-1])

    # alive: the next good frame is fused
    pose_pub.publish(cv.transform_to_odometry(T, "map", "base_link", 11 * SEC))
    nxt = _cloud(11 * SEC, [[-1.5, 0.0, 0.5]], np.array([3]))
    assert qmap.spin_until(lambda: node.frames == 2, resend=lambda: cloud_pub.publish(nxt))
    assert node.map.raw()[2 + 0, 90, 60] == pytest.approx(1.0)

    client = qmap.driver.create_client(Trigger, "/scanbot/quality_map/save")
    assert qmap.spin_until(lambda: client.service_is_ready())
    fut = client.call_async(Trigger.Request())
    assert qmap.spin_until(fut.done, timeout_s=30)
    assert fut.result().success and "quality_map.png" in fut.result().message


def test_invalid_parameters_are_refused(rclpy_context):
    with pytest.raises(ValueError, match="global_pool"):
        QualityMapNode(
            context=rclpy_context, parameter_overrides=[Parameter("map.global_pool", value=7)]
        )
    with pytest.raises(ValueError, match="mode"):
        SlamFusionNode(
            context=rclpy_context, parameter_overrides=[Parameter("pose.mode", value="magic")]
        )


def test_odometry_origin_puts_the_estimate_in_the_map_frame(rclpy_context, tmp_path):
    """A known start pose (the scene's, in simulation) anchors odometry in the map frame; the
    graph's SLAM scans were compared with GT in another frame without it (MC 0.06)."""
    node = SlamFusionNode(context=rclpy_context, parameter_overrides=[
        Parameter("tsdf.block_count", value=2000), Parameter("camera_xyz_m", value=[0.0, 0.0, 1.0]),
        Parameter("pose.mode", value="odometry"), Parameter("output_dir", value=str(tmp_path)),
        Parameter("odom_origin_xyyaw", value=[2.0, -1.0, 0.5]),
    ])  # fmt: skip
    h = Harness(rclpy_context, node)
    try:
        depth_pub, odom_pub = _camera_up(h)
        T_odom = base_pose(0.3, 0.0, 0.1)
        odom_pub.publish(_odom(1 * SEC, T_odom))
        depth, _ = _depth_msg(1 * SEC, base_pose(2.0, -1.0, 0.5) @ T_odom)
        assert h.spin_until(lambda: node.frames == 1, resend=lambda: depth_pub.publish(depth))
        assert h.spin_until(lambda: h.got["/scanbot/pose"])
        T = cv.odometry_to_transform(h.got["/scanbot/pose"][-1]).T
        np.testing.assert_allclose(T, base_pose(2.0, -1.0, 0.5) @ T_odom, atol=1e-9)
    finally:
        h.close()
    with pytest.raises(ValueError, match="odom_origin_xyyaw"):
        SlamFusionNode(context=rclpy_context, parameter_overrides=[
            Parameter("odom_origin_xyyaw", value=[1.0, float("nan"), 0.0])])  # fmt: skip


def test_slam_fusion_tracks_frames_against_its_model(rclpy_context, tmp_path):
    """pose.mode odometry_model: the node fuses frames and publishes the tracked pose; with
    exact odometry on a static room the tracker keeps it (within the TSDF's accuracy)."""
    node = SlamFusionNode(context=rclpy_context, parameter_overrides=[
        Parameter("tsdf.block_count", value=2000), Parameter("camera_xyz_m", value=[0.0, 0.0, 1.0]),
        Parameter("pose.mode", value="odometry_model"), Parameter("output_dir", value=str(tmp_path)),
        Parameter("tsdf.voxel_size_m", value=0.03),
    ])  # fmt: skip
    h = Harness(rclpy_context, node)
    try:
        depth_pub, odom_pub = _camera_up(h)
        for k in range(1, 7):
            T = base_pose(-1.0 + 0.1 * k, -1.0, 0.4 + 0.05 * k)
            odom_pub.publish(_odom(k * SEC, T))
            depth, _ = _depth_msg(k * SEC, T)
            assert h.spin_until(lambda k=k: node.frames == k,
                                resend=lambda d=depth: depth_pub.publish(d))  # fmt: skip
        assert h.spin_until(lambda: len(h.got["/scanbot/pose"]) >= 6)
        est = cv.odometry_to_transform(h.got["/scanbot/pose"][-1]).T
        assert np.linalg.norm(est[:2, 3] - T[:2, 3]) < 0.03
        assert node.pipeline.tracker._tree is not None, "the model was read"
    finally:
        h.close()


def test_slam_fusion_keeps_up_with_640x480_at_30_hz_by_decimation(rclpy_context, tmp_path):
    """The Fetch head camera's stream: 640 × 480 depth and ids at 30 Hz from another thread for
    3 s while the node fuses. With depth_decimation 5 it fuses 128 × 96 frames, its camera is
    the scaled one, the frames it cannot take are dropped (best-effort, keep last 5; one held
    frame; 10 instance images), never queued without bound, and its pose follows the drive."""
    import threading
    import tracemalloc

    fetch = CameraIntrinsics(640, 480, 554.3, 554.3, 320.5, 240.5)
    node = SlamFusionNode(context=rclpy_context, parameter_overrides=[
        Parameter("tsdf.block_count", value=3000), Parameter("camera_xyz_m", value=[0.0, 0.0, 1.0]),
        Parameter("pose.mode", value="odometry"), Parameter("depth_decimation", value=5),
        Parameter("output_dir", value=str(tmp_path)), Parameter("map_cloud_period_s", value=60.0),
    ])  # fmt: skip
    h = Harness(rclpy_context, node)
    frames = []
    for k in range(6):  # a short drive, rendered once at full resolution
        T = base_pose(-1.0 + 0.05 * k, -1.0, 0.4)
        depth, ids = render(fetch, T @ MOUNT, ROOM, BOXES, 6.0)
        frames.append((T, depth, ids))
    streamer = rclpy.create_node("fetch_camera", context=rclpy_context)
    depth_pub = streamer.create_publisher(Image, "/camera/depth/image_raw", qos.SENSOR)
    ids_pub = streamer.create_publisher(Image, "/camera/instances/image_raw", qos.SENSOR)
    info_pub = streamer.create_publisher(CameraInfo, "/camera/depth/camera_info", qos.SENSOR)
    odom_pub = streamer.create_publisher(Odometry, "/odom", qos.COMMAND)
    info = cv.intrinsics_to_camera_info(fetch, "camera_depth_optical_frame")
    sent = []
    stop = threading.Event()

    def stream():
        t0 = time.monotonic()
        n = 0
        while not stop.is_set() and time.monotonic() - t0 < 3.0:
            T, depth, ids = frames[min(n // 15, len(frames) - 1)]
            stamp = (n + 1) * SEC // 30
            info_pub.publish(info)
            odom_pub.publish(_odom(stamp, T))
            ids_pub.publish(cv.ids_to_instance_image(ids, "camera_depth_optical_frame", stamp))
            depth_pub.publish(cv.metres_to_depth_image(depth, "camera_depth_optical_frame", stamp))
            sent.append(stamp)
            n += 1
            time.sleep(max(0.0, t0 + n / 30.0 - time.monotonic()))

    h.listen(Odometry, "/scanbot/pose", qos.COMMAND)
    tracemalloc.start()
    th = threading.Thread(target=stream)
    th.start()
    try:
        deadline = time.monotonic() + 4.0
        while time.monotonic() < deadline:
            h.ex.spin_once(timeout_sec=0.02)
        th.join(timeout=5.0)
        h.spin_until(lambda: False, timeout_s=1.0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        stop.set()
        th.join(timeout=5.0)
        tracemalloc.stop()
        streamer.destroy_node()
    try:
        assert len(sent) >= 60, "the stream ran at ~30 Hz"
        assert (node.intrinsics.width, node.intrinsics.height) == (128, 96)
        assert 5 <= node.frames <= len(sent), (node.frames, len(sent))
        assert len(node.instances) <= 10 and node.instances[-1][1].shape == (96, 128)
        assert peak < 200e6, f"Python heap peaked at {peak / 1e6:.0f} MB"
        est = cv.odometry_to_transform(h.got["/scanbot/pose"][-1]).T
        assert np.linalg.norm(est[:2, 3] - frames[-1][0][:2, 3]) < 0.06
    finally:
        h.close()


def test_map_to_odom_is_published_with_the_odometry_of_the_pose_stamp(rclpy_context, tmp_path):
    """External poses (GT / a robot's localisation) arrive on their own topic, the odometry on
    /odom — here after the pose: the map→odom edge waits for the odometry of its stamp, so
    map→odom ∘ odom→base_link is exactly the published pose."""
    from tf2_msgs.msg import TFMessage

    node = SlamFusionNode(
        context=rclpy_context,
        parameter_overrides=[
            Parameter("pose.mode", value="external"),
            Parameter("tsdf.block_count", value=2000),
            Parameter("camera_xyz_m", value=[0.0, 0.0, 1.0]),
            Parameter("output_dir", value=str(tmp_path / "run")),
        ],
    )
    h = Harness(rclpy_context, node)
    try:
        depth_pub = h.pub(Image, "/camera/depth/image_raw", qos.SENSOR)
        info_pub = h.pub(CameraInfo, "/camera/depth/camera_info", qos.SENSOR)
        gt_pub = h.pub(Odometry, "/sim/ground_truth/odom", qos.COMMAND)
        odom_pub = h.pub(Odometry, "/odom", qos.COMMAND)
        h.listen(TFMessage, "/tf", qos.TF)
        info = cv.intrinsics_to_camera_info(INTR, "camera_depth_optical_frame")
        assert h.spin_until(lambda: node.intrinsics is not None,
                            resend=lambda: info_pub.publish(info))  # fmt: skip
        T_map_base = base_pose(-1.0, -1.0, 0.4)
        T_odom_base = base_pose(0.3, -0.2, -0.1)  # the drifting odometry's own frame
        gt_pub.publish(cv.transform_to_odometry(T_map_base, "map", "base_link", 2 * SEC))
        depth, _ = _depth_msg(2 * SEC, T_map_base)
        assert h.spin_until(lambda: node.frames == 1, resend=lambda: depth_pub.publish(depth))
        assert node._tf_pending is not None and not h.got["/tf"], "waits for the odometry"
        odom_pub.publish(_odom(2 * SEC, T_odom_base))
        assert h.spin_until(lambda: h.got["/tf"])
        (edge,) = h.got["/tf"][-1].transforms
        st = cv.tf_to_transform(edge)
        assert (st.frame_id, st.child_frame_id, st.stamp_ns) == ("map", "odom", 2 * SEC)
        np.testing.assert_allclose(st.T @ T_odom_base, T_map_base, atol=1e-9)
    finally:
        h.close()


def test_the_save_service_refuses_a_symlink_planted_in_the_run_directory(qmap, tmp_path):
    """A file the save service writes, replaced by a symlink to something else, is not
    written through: the service answers why and the link's target is untouched."""
    node = qmap.node
    pose_pub = qmap.pub(Odometry, "/scanbot/pose", qos.COMMAND)
    pose = cv.transform_to_odometry(base_pose(0.0, 0.0, 0.0), "map", "base_link", 1 * SEC)
    assert qmap.spin_until(lambda: node.map is not None, resend=lambda: pose_pub.publish(pose))
    run = tmp_path / "run"
    run.mkdir(exist_ok=True)
    victim = tmp_path / "victim.png"
    victim.write_bytes(b"precious")
    (run / "quality_map.png").symlink_to(victim)
    client = qmap.driver.create_client(Trigger, "/scanbot/quality_map/save")
    assert qmap.spin_until(lambda: client.service_is_ready())
    fut = client.call_async(Trigger.Request())
    assert qmap.spin_until(fut.done, timeout_s=30)
    assert not fut.result().success and "symlink" in fut.result().message
    assert victim.read_bytes() == b"precious"
    (run / "quality_map.png").unlink()  # the link gone, the same service writes the file
    fut = client.call_async(Trigger.Request())
    assert qmap.spin_until(fut.done, timeout_s=30)
    assert fut.result().success and (run / "quality_map.png").is_file()
    assert not (run / "quality_map.png").is_symlink()


def test_quality_map_checkpoints_and_a_restarted_node_resumes_its_map(rclpy_context, tmp_path):
    """The map goes to <output_dir>/checkpoint/ atomically; a node started with
    restore_checkpoint (as the launcher respawns it) has the same map and frame count; a
    fresh start does not pick it up; a corrupt checkpoint is refused with a warning."""
    run = tmp_path / "run"
    params = [Parameter("map.map_size_m", value=9.0), Parameter("output_dir", value=str(run)),
              Parameter("checkpoint_period_s", value=0.0)]  # fmt: skip
    h = Harness(rclpy_context, QualityMapNode(context=rclpy_context, parameter_overrides=params))
    node = h.node
    pose_pub = h.pub(Odometry, "/scanbot/pose", qos.COMMAND)
    cloud_pub = h.pub(PointCloud2, "/scanbot/frame_cloud", qos.SENSOR)
    for k in range(1, 4):
        pose = cv.transform_to_odometry(base_pose(0.2 * k, 0.0, 0.0), "map", "base_link", k * SEC)
        cloud = _cloud(k * SEC, [[1.5, 0.1 * k, 0.5], [1.0, -0.5, 0.0]], np.array([3, 0]))
        assert h.spin_until(lambda k=k: node.frames == k,
                            resend=lambda p=pose, c=cloud: (pose_pub.publish(p),
                                                            cloud_pub.publish(c)))  # fmt: skip
    assert node.checkpoint() and not node.checkpoint(), "written once, then nothing changed"
    ckpt = run / "checkpoint" / "quality_map.npz"
    assert ckpt.is_file() and [p.name for p in ckpt.parent.iterdir()] == ["quality_map.npz"]
    raw, frames = node.map.raw().copy(), node.frames
    h.close()

    fresh = QualityMapNode(context=rclpy_context, parameter_overrides=params)
    assert fresh.map is None and fresh.frames == 0, "a fresh start ignores the old run"
    fresh.destroy_node()
    again = QualityMapNode(context=rclpy_context, parameter_overrides=[
        *params, Parameter("restore_checkpoint", value=True)])  # fmt: skip
    assert again.frames == frames
    np.testing.assert_array_equal(again.map.raw(), raw)
    again.destroy_node()
    ckpt.write_bytes(b"not a checkpoint")
    broken = QualityMapNode(context=rclpy_context, parameter_overrides=[
        *params, Parameter("restore_checkpoint", value=True)])  # fmt: skip
    assert broken.map is None and broken.frames == 0, "starts empty, says why"
    broken.destroy_node()


def test_slam_fusion_checkpoints_and_a_restarted_node_resumes_its_map(rclpy_context, tmp_path):
    """TSDF, object map, pose and trajectory go to <output_dir>/checkpoint/; a node started
    with restore_checkpoint has the same surface, objects and pose, and fuses the next frame
    on top; a fresh start ignores it."""
    run = tmp_path / "run"
    params = [Parameter("tsdf.block_count", value=2000),
              Parameter("camera_xyz_m", value=[0.0, 0.0, 1.0]),
              Parameter("output_dir", value=str(run)),
              Parameter("checkpoint_period_s", value=0.0)]  # fmt: skip
    h = Harness(rclpy_context, SlamFusionNode(context=rclpy_context, parameter_overrides=params))
    node = h.node
    depth_pub, odom_pub = _camera_up(h)
    for k in range(1, 4):
        T = base_pose(-1.0 + 0.2 * k, -1.0, 0.4)
        odom_pub.publish(_odom(k * SEC, T))
        depth, _ = _depth_msg(k * SEC, T)
        assert h.spin_until(
            lambda k=k: node.frames == k, resend=lambda d=depth: depth_pub.publish(d)
        )
    assert node.checkpoint() and not node.checkpoint(), "written once, then nothing new"
    names = sorted(p.name for p in (run / "checkpoint").iterdir())
    assert names == ["slam_fusion.npz", "tsdf_3.npz"], names
    surface, objects = node.tsdf.surface_points(), len(node.objects)
    pose, traj = node.estimator.T_map_base.copy(), list(node.trajectory)
    h.close()

    fresh = SlamFusionNode(context=rclpy_context, parameter_overrides=params)
    assert fresh.frames == 0 and fresh.tsdf.blocks_used == 0, "a fresh start ignores it"
    fresh.destroy_node()
    h2 = Harness(rclpy_context, SlamFusionNode(context=rclpy_context, parameter_overrides=[
        *params, Parameter("restore_checkpoint", value=True)]))  # fmt: skip
    again = h2.node
    try:
        assert again.frames == 3 and len(again.objects) == objects

        def rows(a):  # the block hash map's order is not kept: compare the point sets
            return a[np.lexsort(a.T[::-1])]

        np.testing.assert_array_equal(rows(again.tsdf.surface_points()), rows(surface))
        np.testing.assert_allclose(again.estimator.T_map_base, pose)
        assert [s for s, _ in again.trajectory] == [s for s, _ in traj]
        # it goes on fusing on top of the restored map
        depth_pub, odom_pub = _camera_up(h2)
        T = base_pose(-0.2, -1.0, 0.4)
        odom_pub.publish(_odom(4 * SEC, T))
        depth, _ = _depth_msg(4 * SEC, T)
        assert h2.spin_until(lambda: again.frames == 4, resend=lambda: depth_pub.publish(depth))
        assert again.tsdf.blocks_used >= 1 and again.tsdf.frames == 4
    finally:
        h2.close()


def _call_trigger(h, name):
    cli = h.driver.create_client(Trigger, name)
    assert h.spin_until(cli.service_is_ready)
    fut = cli.call_async(Trigger.Request())
    assert h.spin_until(fut.done)
    return fut.result()


def test_the_save_service_publishes_the_maps_as_of_now(rclpy_context, tmp_path):
    """The map cloud goes out every map_cloud_period_s (15 s: extracting it stalls the frame
    chain); the bag's last one is what a scan is judged on, so /scanbot/save publishes the
    current map cloud and object map first, whatever the periods."""
    node = SlamFusionNode(context=rclpy_context, parameter_overrides=[
        Parameter("tsdf.block_count", value=2000), Parameter("camera_xyz_m", value=[0.0, 0.0, 1.0]),
        Parameter("map_cloud_period_s", value=600.0), Parameter("object_map_period_s", value=600.0),
        Parameter("output_dir", value=str(tmp_path / "run")),
    ])  # fmt: skip
    h = Harness(rclpy_context, node)
    try:
        depth_pub, odom_pub = _camera_up(h)
        h.listen(PointCloud2, "/scanbot/map_cloud", qos.LATCHED)
        h.listen(PointCloud2, "/scanbot/object_map", qos.LATCHED)
        T0 = base_pose(-1.0, -1.0, 0.4)
        odom_pub.publish(_odom(1 * SEC, T0))
        depth, _ = _depth_msg(1 * SEC, T0)
        assert h.spin_until(lambda: node.frames == 1, resend=lambda: depth_pub.publish(depth))
        h.spin_until(lambda: False, timeout_s=0.5)
        assert not h.got["/scanbot/map_cloud"] and not h.got["/scanbot/object_map"]
        assert _call_trigger(h, "/scanbot/save").success
        assert h.spin_until(lambda: h.got["/scanbot/map_cloud"] and h.got["/scanbot/object_map"])
        assert h.got["/scanbot/map_cloud"][-1].width > 500
        assert len(h.got["/scanbot/map_cloud"]) == 1  # once: nothing new fused since
        assert _call_trigger(h, "/scanbot/save").success
        h.spin_until(lambda: False, timeout_s=0.5)
        assert len(h.got["/scanbot/map_cloud"]) == 1
    finally:
        h.close()


def test_slam_fusion_reset_starts_the_next_scan_with_an_empty_map(rclpy_context, tmp_path):
    """~/reset (between the scans of one graph): TSDF, objects, pose and trajectory emptied,
    the checkpoint removed; a frame of the last scan still in flight (an older stamp) is
    refused, a new one fused into the new map; the next save goes to scan_2/."""
    run = tmp_path / "run"
    params = [Parameter("tsdf.block_count", value=2000),
              Parameter("camera_xyz_m", value=[0.0, 0.0, 1.0]),
              Parameter("output_dir", value=str(run)),
              Parameter("checkpoint_period_s", value=0.0)]  # fmt: skip
    h = Harness(rclpy_context, SlamFusionNode(context=rclpy_context, parameter_overrides=params))
    node = h.node
    try:
        depth_pub, odom_pub = _camera_up(h)
        for k in range(1, 3):
            T = base_pose(-1.0 + 0.2 * k, -1.0, 0.4)
            odom_pub.publish(_odom(k * SEC, T))
            depth, _ = _depth_msg(k * SEC, T)
            assert h.spin_until(lambda k=k: node.frames == k,
                                resend=lambda d=depth: depth_pub.publish(d))  # fmt: skip
        assert node.checkpoint() and (run / "checkpoint" / "slam_fusion.npz").is_file()
        resp = _call_trigger(h, "/slam_fusion/reset")
        assert resp.success and "scan 2" in resp.message, resp.message
        assert (node.frames, node.tsdf.blocks_used, len(node.objects)) == (0, 0, 0)
        assert node.estimator.T_map_base is None and node.trajectory == []
        assert not any((run / "checkpoint").iterdir()), "a respawn must not restore the old map"
        stale, _ = _depth_msg(int(1.5 * SEC), base_pose(-0.5, -1.0, 0.4))
        depth_pub.publish(stale)
        h.spin_until(lambda: False, timeout_s=0.5)
        assert node.frames == 0 and node.rejects.counts["depth_stamp_not_newer"] >= 1
        T = base_pose(-1.0, -1.0, 0.4)  # the new scan, from the start pose again
        odom_pub.publish(_odom(4 * SEC, T))
        depth, _ = _depth_msg(4 * SEC, T)
        assert h.spin_until(lambda: node.frames == 1, resend=lambda: depth_pub.publish(depth))
        assert node.trajectory[0][0] == 4 * SEC and node.tsdf.blocks_used > 0
        save = _call_trigger(h, "/scanbot/save")
        assert save.success and (run / "scan_2" / "mesh_instances.ply").is_file(), save.message
        assert not (run / "mesh_instances.ply").exists()
    finally:
        h.close()


def test_quality_map_reset_starts_the_next_scan_with_no_map(rclpy_context, tmp_path):
    run = tmp_path / "run"
    params = [Parameter("map.map_size_m", value=9.0), Parameter("output_dir", value=str(run)),
              Parameter("checkpoint_period_s", value=0.0)]  # fmt: skip
    h = Harness(rclpy_context, QualityMapNode(context=rclpy_context, parameter_overrides=params))
    node = h.node
    try:
        pose_pub = h.pub(Odometry, "/scanbot/pose", qos.COMMAND)
        cloud_pub = h.pub(PointCloud2, "/scanbot/frame_cloud", qos.SENSOR)

        def fuse(k, x):
            pose = cv.transform_to_odometry(base_pose(x, 0.0, 0.0), "map", "base_link", k * SEC)
            cloud = _cloud(k * SEC, [[1.5, 0.1 * k, 0.5], [1.0, -0.5, 0.0]], np.array([3, 0]))
            want = node.frames + 1
            assert h.spin_until(lambda: node.frames == want,
                                resend=lambda: (pose_pub.publish(pose), cloud_pub.publish(cloud)))  # fmt: skip

        fuse(1, 0.5)
        fuse(2, 1.0)
        assert node.checkpoint()
        resp = _call_trigger(h, "/quality_map/reset")
        assert resp.success and "scan 2" in resp.message
        assert node.map is None and node.frames == 0
        assert not (run / "checkpoint" / "quality_map.npz").exists()
        stale = _cloud(int(1.5 * SEC), [[1.5, 0.0, 0.5]], np.array([3]))
        cloud_pub.publish(stale)
        h.spin_until(lambda: False, timeout_s=0.5)
        assert node.frames == 0 and node.rejects.counts["cloud_stamp_not_newer"] >= 1
        fuse(4, 0.0)
        assert node.map.origin_xy_m is not None and node.frames == 1
        save = _call_trigger(h, "/scanbot/quality_map/save")
        assert save.success and (run / "scan_2" / "quality_map.png").is_file(), save.message
    finally:
        h.close()


def test_after_the_clock_jumps_back_slam_fusion_and_the_quality_map_fuse_the_new_frames(
    rclpy_context, tmp_path
):
    """A /clock that jumps back (a simulator or bag going back): every new stamp is older than
    the buffered ones. Both nodes clear their time-ordered buffers on the jump (as tf2 does)
    and keep fusing into the same map; before, every later frame was refused as out of order."""
    from rosgraph_msgs.msg import Clock

    sim_time = Parameter("use_sim_time", value=True)
    slam_node = SlamFusionNode(context=rclpy_context, parameter_overrides=[
        Parameter("tsdf.block_count", value=2000), Parameter("camera_xyz_m", value=[0.0, 0.0, 1.0]),
        Parameter("output_dir", value=str(tmp_path / "run")),
        Parameter("checkpoint_period_s", value=0.0), sim_time])  # fmt: skip
    h = Harness(rclpy_context, slam_node)
    qm = QualityMapNode(context=rclpy_context, parameter_overrides=[
        Parameter("map.map_size_m", value=9.0), Parameter("output_dir", value=str(tmp_path / "q")),
        Parameter("checkpoint_period_s", value=0.0), sim_time])  # fmt: skip
    h.ex.add_node(qm)
    clock = h.pub(Clock, "/clock", 10)
    try:
        depth_pub, odom_pub = _camera_up(h)

        def at(ns):
            clock.publish(Clock(clock=cv.ns_to_time(ns)))
            assert h.spin_until(lambda: slam_node.get_clock().now().nanoseconds == ns
                                and qm.get_clock().now().nanoseconds == ns)  # fmt: skip

        def frame(ns, x):
            at(ns)
            T = base_pose(x, -1.0, 0.4)
            depth, _ = _depth_msg(ns, T)
            want = slam_node.frames + 1
            assert h.spin_until(lambda: slam_node.frames == want and qm.frames == want,
                                resend=lambda: (odom_pub.publish(_odom(ns, T)),
                                                depth_pub.publish(depth)))  # fmt: skip

        frame(20 * SEC, -1.0)
        frame(21 * SEC, -0.8)
        blocks = slam_node.tsdf.blocks_used
        at(5 * SEC)  # 16 s back
        assert slam_node.time.jumps == 1 and qm.time.jumps == 1
        frame(6 * SEC, -0.6)
        frame(7 * SEC, -0.4)
        assert slam_node.frames == 4 and qm.frames == 4
        assert slam_node.tsdf.blocks_used >= blocks, "the map before the jump is kept"
        assert slam_node.rejects.counts["depth_stamp_not_newer"] == 0
    finally:
        h.close()
        qm.destroy_node()


def test_deactivated_perception_keeps_its_map_drops_new_frames_and_resumes(rclpy_context,
                                                                           tmp_path):  # fmt: skip
    """slam_fusion and quality_map are managed nodes (driven over DDS, as ``ros2 lifecycle
    set`` would): deactivated, a depth frame / frame cloud is dropped and counted, the map is
    the same; activated, the next one is fused; cleanup drops the map (as ~/reset)."""
    from scanbot_common.testing import lifecycle_state, lifecycle_transition

    slam_node = SlamFusionNode(context=rclpy_context, parameter_overrides=[
        Parameter("tsdf.block_count", value=2000), Parameter("camera_xyz_m", value=[0.0, 0.0, 1.0]),
        Parameter("checkpoint_period_s", value=0.0),
        Parameter("output_dir", value=str(tmp_path / "run"))])  # fmt: skip
    q_node = QualityMapNode(context=rclpy_context, parameter_overrides=[
        Parameter("map.map_size_m", value=9.0), Parameter("checkpoint_period_s", value=0.0),
        Parameter("output_dir", value=str(tmp_path / "run"))])  # fmt: skip
    h = Harness(rclpy_context, slam_node)
    h.ex.add_node(q_node)
    try:
        depth_pub, odom_pub = _camera_up(h)
        pose_pub = h.pub(Odometry, "/scanbot/pose", qos.COMMAND)
        cloud_pub = h.pub(PointCloud2, "/scanbot/frame_cloud", qos.SENSOR)
        T0 = base_pose(-1.0, -1.0, 0.4)

        def send_depth(k):
            depth, _ = _depth_msg(k * SEC, T0)
            odom_pub.publish(_odom(k * SEC, T0))
            depth_pub.publish(depth)

        def send_cloud(k):
            pose_pub.publish(cv.transform_to_odometry(base_pose(0.5, 0.0, 0.0), "map",
                                                      "base_link", k * SEC))  # fmt: skip
            cloud_pub.publish(_cloud(k * SEC, [[1.5, 0.1 * k, 0.5]], np.array([3])))

        assert h.spin_until(lambda: slam_node.frames == 1, resend=lambda: send_depth(1))
        assert h.spin_until(lambda: q_node.frames >= 1, resend=lambda: send_cloud(1))
        for name in ("slam_fusion", "quality_map"):
            assert lifecycle_state(h.driver, name, h.spin_until) == "active"
            assert lifecycle_transition(h.driver, name, "deactivate", h.spin_until)
            assert lifecycle_state(h.driver, name, h.spin_until) == "inactive"
        before, q_frames = _map_state(slam_node), q_node.frames

        def bad_input(node):  # the resends repeat stamps: those refusals are the test's own
            return {k: v for k, v in node.rejects.counts.items() if "not_newer" not in k}

        rejects = bad_input(slam_node), bad_input(q_node)
        assert h.spin_until(lambda: slam_node.inactive_drops["depth"] >= 2,
                            resend=lambda: send_depth(2))  # fmt: skip
        assert h.spin_until(lambda: q_node.inactive_drops["frame_cloud"] >= 2,
                            resend=lambda: send_cloud(2))  # fmt: skip
        assert _map_state(slam_node) == before and q_node.frames == q_frames
        assert (bad_input(slam_node), bad_input(q_node)) == rejects  # not counted as bad input
        diag = slam_node.lifecycle_diagnostics()
        assert diag["lifecycle_state"] == "inactive" and diag["inactive_dropped"] >= 2

        for name in ("slam_fusion", "quality_map"):
            assert lifecycle_transition(h.driver, name, "activate", h.spin_until)
        assert h.spin_until(lambda: slam_node.frames == 2, resend=lambda: send_depth(3))
        assert h.spin_until(lambda: q_node.frames > q_frames, resend=lambda: send_cloud(3))

        for name in ("slam_fusion", "quality_map"):
            assert lifecycle_transition(h.driver, name, "deactivate", h.spin_until)
            assert lifecycle_transition(h.driver, name, "cleanup", h.spin_until)
            assert lifecycle_state(h.driver, name, h.spin_until) == "unconfigured"
        assert slam_node.frames == 0 and len(slam_node.objects) == 0 and q_node.map is None
    finally:
        q_node.destroy_node()
        h.close()
