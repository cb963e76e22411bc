"""Message ⇄ numpy conversions with real ROS message classes (no running graph needed)."""

import contextlib
import math

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField
from std_msgs.msg import MultiArrayDimension, UInt8MultiArray

from scanbot_common import conversions as cv
from scanbot_common.core import cloud_codec
from scanbot_common.core.camera import CameraIntrinsics
from scanbot_common.core.grid import GridMap

# ------------------------------------------------------------------------- images


@settings(max_examples=100, deadline=None)
@given(h=st.integers(1, 12), w=st.integers(1, 12), pad=st.integers(0, 9), big=st.booleans(),
       seed=st.integers(0, 2**31 - 1))  # fmt: skip
def test_depth_32fc1_round_trip_through_message(h, w, pad, big, seed):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.1, 10.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.2] = np.nan
    msg = cv.numpy_to_image(depth, "32FC1", "cam", 5, is_bigendian=big, step=4 * w + pad)
    assert msg.step == 4 * w + pad and len(msg.data) == msg.step * h
    back = cv.depth_image_to_metres(msg)
    np.testing.assert_array_equal(np.isnan(back), np.isnan(depth))
    np.testing.assert_array_equal(back[~np.isnan(back)], depth[~np.isnan(depth)])


def test_depth_16uc1_message_in_millimetres():
    mm = np.array([[0, 1000], [2500, 65535]], dtype=np.uint16)
    msg = cv.numpy_to_image(mm, "16UC1", "cam")
    m = cv.depth_image_to_metres(msg)
    assert np.isnan(m[0, 0])
    np.testing.assert_allclose(m[1], [2.5, 65.535])
    assert cv.metres_to_depth_image(m, "cam", encoding="16UC1").data == msg.data


@pytest.mark.parametrize("encoding", ["16UC1", "32SC1"])
def test_instance_image_round_trip(encoding):
    ids = np.array([[0, 1, 2], [65535, 7, 0]], dtype=np.int32)
    back = cv.instance_image_to_ids(cv.ids_to_instance_image(ids, "cam", encoding=encoding))
    assert back.dtype == np.int32
    np.testing.assert_array_equal(back, ids)


def test_depth_rejects_wrong_encoding_and_length():
    msg = cv.numpy_to_image(np.zeros((2, 2), np.uint8), "mono8")
    with pytest.raises(ValueError, match=r"Image\.encoding"):
        cv.depth_image_to_metres(msg)
    msg = cv.numpy_to_image(np.ones((2, 2), np.float32), "32FC1")
    msg.data = bytes(msg.data)[:-1]
    with pytest.raises(ValueError, match=r"Image\.data: length 15"):
        cv.depth_image_to_metres(msg)
    msg = Image(encoding="32FC1", height=0, width=4, step=16)
    with pytest.raises(ValueError, match=r"Image\.height"):
        cv.depth_image_to_metres(msg)


@settings(max_examples=200, deadline=None)
@given(encoding=st.sampled_from(["32FC1", "16UC1", "32SC1", "rgb8", "bogus"]),
       h=st.integers(0, 5), w=st.integers(0, 5), step=st.integers(0, 40), big=st.booleans(),
       data=st.binary(max_size=120))  # fmt: skip
def test_garbage_image_messages_raise_only_value_error(encoding, h, w, step, big, data):
    msg = Image(encoding=encoding, height=h, width=w, step=step, is_bigendian=int(big))
    msg.data = data
    for fn in (cv.depth_image_to_metres, cv.instance_image_to_ids, cv.image_to_numpy):
        with contextlib.suppress(ValueError):
            fn(msg)


# ------------------------------------------------------------------- camera info


def test_camera_info_round_trip():
    intr = CameraIntrinsics.from_fov(160, 120, 90.0)
    msg = cv.intrinsics_to_camera_info(intr, "cam", 10)
    back = cv.camera_info_to_intrinsics(msg)
    assert back == intr
    assert math.degrees(back.hfov_rad) == pytest.approx(90.0)


def test_camera_info_rejects_nan_zero_size_and_skew():
    msg = cv.intrinsics_to_camera_info(CameraIntrinsics.from_fov(4, 3, 60), "cam")
    bad = CameraInfo(width=4, height=3, k=[float("nan")] + list(msg.k)[1:])
    with pytest.raises(ValueError, match=r"CameraInfo\.k"):
        cv.camera_info_to_intrinsics(bad)
    with pytest.raises(ValueError, match=r"CameraInfo\.width"):
        cv.camera_info_to_intrinsics(CameraInfo(width=0, height=3, k=list(msg.k)))
    skew = list(msg.k)
    skew[1] = 0.5
    with pytest.raises(ValueError, match=r"CameraInfo\.k: not a pinhole"):
        cv.camera_info_to_intrinsics(CameraInfo(width=4, height=3, k=skew))
    with pytest.raises(ValueError, match=r"CameraInfo\.k: focal"):
        cv.camera_info_to_intrinsics(CameraInfo(width=4, height=3, k=[0, 0, 1, 0, 0, 1, 0, 0, 1]))


def test_backprojection_of_a_known_pixel():
    intr = CameraIntrinsics(4, 3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    depth = np.full((3, 4), np.nan, np.float32)
    depth[2, 3] = 2.0
    pts = intr.backproject(depth)
    np.testing.assert_allclose(pts, [[(3 - 1.5) / 2 * 2, (2 - 1) / 2 * 2, 2.0]])


# ------------------------------------------------------------------- point clouds


@settings(max_examples=100, deadline=None)
@given(n=st.integers(0, 50), with_inst=st.booleans(), seed=st.integers(0, 2**31 - 1))
def test_points_round_trip(n, with_inst, seed):
    rng = np.random.default_rng(seed)
    xyz = rng.normal(size=(n, 3)).astype(np.float32)
    inst = rng.integers(0, 2**32 - 1, n, dtype=np.uint64) if with_inst else None
    msg = cv.points_to_cloud(xyz, "map", 3, inst)
    assert msg.point_step == 16 and msg.row_step == 16 * n and msg.is_dense
    xyz2, inst2 = cv.cloud_to_points(msg)
    np.testing.assert_array_equal(xyz2, xyz)
    np.testing.assert_array_equal(inst2, inst if with_inst else np.zeros(n))


def test_foreign_cloud_with_padding_big_endian_and_rows():
    # x,y,z float32 big-endian at offsets 0,4,8 plus a float64 intensity at 16, point_step 32,
    # 2 rows of 3 points with 8 bytes of row padding: a layout a real driver could emit.
    dt = np.dtype({"names": ["x", "y", "z", "intensity"], "formats": [">f4", ">f4", ">f4", ">f8"],
                   "offsets": [0, 4, 8, 16], "itemsize": 32})  # fmt: skip
    rec = np.zeros(6, dt)
    rec["x"], rec["y"], rec["z"], rec["intensity"] = range(6), range(6, 12), range(12, 18), 0.5
    rows = rec.reshape(2, 3).view(np.uint8).reshape(2, 96)
    data = np.concatenate([rows, np.zeros((2, 8), np.uint8)], axis=1).tobytes()
    msg = PointCloud2(height=2, width=3, is_bigendian=True, point_step=32, row_step=104)
    msg.fields = [PointField(name="x", offset=0, datatype=7, count=1),
                  PointField(name="y", offset=4, datatype=7, count=1),
                  PointField(name="z", offset=8, datatype=7, count=1),
                  PointField(name="intensity", offset=16, datatype=8, count=1)]  # fmt: skip
    msg.data = data
    arr = cv.cloud_to_structured(msg)
    assert arr["intensity"].tolist() == [0.5] * 6
    xyz, inst = cv.cloud_to_points(msg)
    assert inst is None
    np.testing.assert_array_equal(xyz[:, 0], np.arange(6))
    np.testing.assert_array_equal(xyz[:, 2], np.arange(12, 18))


def test_cloud_rejections_name_the_field():
    msg = cv.points_to_cloud(np.zeros((3, 3), np.float32), "map")
    msg.data = bytes(msg.data)[:-2]
    with pytest.raises(ValueError, match=r"PointCloud2\.data"):
        cv.cloud_to_points(msg)
    msg = cv.points_to_cloud(np.zeros((3, 3), np.float32), "map")
    msg.fields = [f for f in msg.fields if f.name != "z"]
    with pytest.raises(ValueError, match="no 'z' field"):
        cv.cloud_to_points(msg)
    msg = cv.points_to_cloud(np.zeros((1, 3), np.float32), "map")
    msg.fields[0].datatype = 42
    with pytest.raises(ValueError, match=r"datatype"):
        cv.cloud_to_points(msg)
    with pytest.raises(ValueError, match="xyz"):
        cv.points_to_cloud(np.zeros((3, 2)), "map")


@settings(max_examples=200, deadline=None)
@given(h=st.integers(0, 3), w=st.integers(0, 4), ps=st.integers(0, 20), rs=st.integers(0, 80),
       offsets=st.lists(st.integers(-2, 20), min_size=1, max_size=4),
       types=st.lists(st.integers(0, 9), min_size=4, max_size=4), data=st.binary(max_size=100))  # fmt: skip
def test_garbage_clouds_raise_only_value_error(h, w, ps, rs, offsets, types, data):
    fields = [(n, o, t, 1) for n, o, t in zip("xyzi", offsets, types)]
    with contextlib.suppress(ValueError):
        cloud_codec.decode(fields, h, w, ps, rs, False, data)


# -------------------------------------------------------------------- grids


@settings(max_examples=50, deadline=None)
@given(h=st.integers(1, 20), w=st.integers(1, 20), res=st.floats(0.01, 1.0),
       ox=st.floats(-50, 50), oy=st.floats(-50, 50), yaw=st.floats(-3, 3),
       seed=st.integers(0, 2**31 - 1))  # fmt: skip
def test_occupancy_round_trip(h, w, res, ox, oy, yaw, seed):
    data = np.random.default_rng(seed).choice([-1, 0, 50, 100], size=(h, w)).astype(np.int8)
    grid = GridMap(data, res, (ox, oy), yaw, "map")
    back = cv.occupancy_to_grid(cv.grid_to_occupancy(grid, 7))
    np.testing.assert_array_equal(back.data, data)
    assert back.resolution_m == pytest.approx(res, rel=1e-6)
    assert back.origin_xy_m == pytest.approx((ox, oy), abs=1e-6)
    assert math.cos(back.origin_yaw_rad - yaw) == pytest.approx(1.0, abs=1e-6)
    cells = np.array([[0, 0], [h - 1, w - 1]])
    np.testing.assert_array_equal(back.world_to_cell(back.cell_to_world(cells)), cells)


def test_occupancy_rejects_bad_messages():
    msg = cv.grid_to_occupancy(GridMap(np.zeros((2, 3), np.int8), 0.05))
    msg.data = msg.data[:-1]
    with pytest.raises(ValueError, match=r"OccupancyGrid\.data: length 5"):
        cv.occupancy_to_grid(msg)
    empty = OccupancyGrid()
    with pytest.raises(ValueError, match="zero size"):
        cv.occupancy_to_grid(empty)
    msg = cv.grid_to_occupancy(GridMap(np.zeros((2, 3), np.int8), 0.05))
    msg.info.resolution = 0.0
    with pytest.raises(ValueError, match="resolution"):
        cv.occupancy_to_grid(msg)
    msg = cv.grid_to_occupancy(GridMap(np.zeros((2, 3), np.int8), 0.05))
    msg.data = [0, 0, 0, 0, 0, -7]
    with pytest.raises(ValueError, match="outside −1..100"):
        cv.occupancy_to_grid(msg)


# -------------------------------------------------------------------- poses


@settings(max_examples=200, deadline=None)
@given(t=st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
       q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1))  # fmt: skip
def test_pose_round_trip(t, q):
    q = np.asarray(q) / np.linalg.norm(q)
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = t
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = q
    T = cv.pose_to_matrix(pose)
    T2 = cv.pose_to_matrix(cv.matrix_to_pose(T))
    np.testing.assert_allclose(T2, T, atol=1e-9)
    odo = cv.odometry_to_transform(cv.transform_to_odometry(T, "odom", "base_link", 123))
    assert (odo.frame_id, odo.child_frame_id, odo.stamp_ns) == ("odom", "base_link", 123)
    np.testing.assert_allclose(odo.T, T, atol=1e-9)
    ps = cv.pose_stamped_to_transform(cv.transform_to_pose_stamped(T, "map", 2_000_000_001))
    assert ps.stamp_ns == 2_000_000_001 and ps.frame_id == "map"


def test_pose_rejects_nan_and_non_unit():
    msg = Odometry()
    msg.pose.pose.orientation.w = 1.0
    msg.pose.pose.position.x = float("nan")
    with pytest.raises(ValueError, match=r"Odometry\.pose\.pose\.position"):
        cv.odometry_to_transform(msg)
    ps = PoseStamped()
    ps.pose.orientation.w = 0.5
    with pytest.raises(ValueError, match=r"PoseStamped\.pose\.orientation: quaternion norm"):
        cv.pose_stamped_to_transform(ps)
    ps.pose.orientation.w = 0.0  # the all-zero default quaternion is not a rotation
    with pytest.raises(ValueError, match="quaternion norm"):
        cv.pose_stamped_to_transform(ps)


# -------------------------------------------------------------- multi-channel maps


@settings(max_examples=50, deadline=None)
@given(c=st.integers(1, 6), h=st.integers(1, 8), w=st.integers(1, 8), seed=st.integers(0, 99))
def test_multiarray_round_trip(c, h, w, seed):
    arr = np.random.default_rng(seed).integers(0, 256, (c, h, w), dtype=np.uint8)
    names = [f"ch_{i}" for i in range(c)]
    msg = cv.chw_to_multiarray(arr, names)
    back, names2 = cv.multiarray_to_chw(msg)
    np.testing.assert_array_equal(back, arr)
    assert list(names2) == names


def test_multiarray_rejects_bad_layouts():
    with pytest.raises(ValueError, match="uint8"):
        cv.chw_to_multiarray(np.zeros((1, 2, 2), np.float32), ["a"])
    with pytest.raises(ValueError, match="names"):
        cv.chw_to_multiarray(np.zeros((2, 2, 2), np.uint8), ["a"])
    with pytest.raises(ValueError, match="zero size"):
        cv.chw_to_multiarray(np.zeros((0, 2, 2), np.uint8), [])
    msg = cv.chw_to_multiarray(np.zeros((2, 3, 4), np.uint8), ["a", "b"])
    msg.data = bytes(msg.data)[:-1]
    with pytest.raises(ValueError, match=r"UInt8MultiArray\.data"):
        cv.multiarray_to_chw(msg)
    msg = cv.chw_to_multiarray(np.zeros((2, 3, 4), np.uint8), ["a", "b"])
    msg.layout.dim[1].stride = 5
    with pytest.raises(ValueError, match="strides"):
        cv.multiarray_to_chw(msg)
    msg = UInt8MultiArray()
    msg.layout.dim = [MultiArrayDimension(size=2, stride=2)]
    with pytest.raises(ValueError, match="3 dims"):
        cv.multiarray_to_chw(msg)


@given(
    st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-10, 10), st.floats(-math.pi, math.pi),
    st.floats(-0.5, 0.5), st.integers(0, 2**62),
)  # fmt: skip
def test_tf_edge_round_trips(x, y, z, yaw, tilt, stamp):
    from scanbot_common.core.transforms import make_transform

    c, s_, ct, stt = math.cos(yaw), math.sin(yaw), math.cos(tilt), math.sin(tilt)
    Rz = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1.0]])
    Ry = np.array([[ct, 0, stt], [0, 1.0, 0], [-stt, 0, ct]])
    T = make_transform(Rz @ Ry, [x, y, z])
    msg = cv.transform_to_tf(T, "map", "odom", stamp)
    back = cv.tf_to_transform(msg)
    assert (back.frame_id, back.child_frame_id, back.stamp_ns) == ("map", "odom", stamp)
    np.testing.assert_allclose(back.T, T, atol=1e-9)
    assert cv.tf_message(msg, msg).transforms[1].child_frame_id == "odom"


def test_tf_edges_reject_bad_frames_and_rotations():
    from geometry_msgs.msg import TransformStamped

    with pytest.raises(ValueError, match="frames"):
        cv.transform_to_tf(np.eye(4), "map", "map")
    with pytest.raises(ValueError, match="frames"):
        cv.transform_to_tf(np.eye(4), "", "odom")
    bad = cv.transform_to_tf(np.eye(4), "map", "odom")
    bad.transform.rotation.w = float("nan")
    with pytest.raises(ValueError):
        cv.tf_to_transform(bad)
    with pytest.raises(ValueError, match="empty"):
        cv.tf_to_transform(TransformStamped())
