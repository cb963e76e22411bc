"""ROS message ⇄ numpy conversions used by every node.

Each ``*_to_*`` function validates the message and raises ValueError naming the field at fault
(wrong encoding, data length ≠ step × height, NaN in a pose, non-unit quaternion, zero size).
The byte-level work is in :mod:`scanbot_common.core` so it is testable without ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseStamped, TransformStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField
from std_msgs.msg import Header, MultiArrayDimension, UInt8MultiArray
from tf2_msgs.msg import TFMessage

from scanbot_common.core import cloud_codec, image_codec, layout, transforms
from scanbot_common.core.camera import CameraIntrinsics
from scanbot_common.core.grid import GridMap

# ---------------------------------------------------------------- time and headers


def time_to_ns(stamp: Time) -> int:
    if stamp.nanosec >= 1_000_000_000:
        raise ValueError(f"header.stamp.nanosec: {stamp.nanosec} ≥ 1e9")
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int) -> Time:
    ns = int(ns)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def make_header(frame_id: str, stamp_ns: int = 0) -> Header:
    return Header(frame_id=frame_id, stamp=ns_to_time(stamp_ns))


# ---------------------------------------------------------------- images


def image_to_numpy(msg: Image, encodings: tuple[str, ...] | None = None) -> np.ndarray:
    """Image → (H, W) or (H, W, C) array in native byte order; ``encodings`` restricts input."""
    if encodings is not None and msg.encoding not in encodings:
        raise ValueError(f"Image.encoding: expected one of {encodings}, got {msg.encoding!r}")
    return image_codec.decode(
        msg.encoding, msg.height, msg.width, msg.step, msg.is_bigendian, msg.data
    )


def numpy_to_image(
    array: np.ndarray,
    encoding: str,
    frame_id: str = "",
    stamp_ns: int = 0,
    is_bigendian: bool = False,
    step: int | None = None,
) -> Image:
    height, width, step, data = image_codec.encode(array, encoding, is_bigendian, step)
    msg = Image(
        header=make_header(frame_id, stamp_ns),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=int(is_bigendian),
        step=step,
    )
    msg.data = data  # bytes assignment: ~10× faster than array.array (platform-facts)
    return msg


def depth_image_to_metres(msg: Image) -> np.ndarray:
    """Depth Image (32FC1 metres or 16UC1 millimetres) → (H, W) float32 metres, NaN invalid."""
    arr = image_to_numpy(msg, image_codec.DEPTH_ENCODINGS)
    return image_codec.depth_to_metres(arr, msg.encoding)


def metres_to_depth_image(
    depth_m: np.ndarray, frame_id: str, stamp_ns: int = 0, encoding: str = "32FC1"
) -> Image:
    return numpy_to_image(
        image_codec.metres_to_depth(depth_m, encoding), encoding, frame_id, stamp_ns
    )


def instance_image_to_ids(msg: Image) -> np.ndarray:
    """Instance Image (16UC1 or 32SC1) → (H, W) int32 ids, 0 = no instance."""
    arr = image_to_numpy(msg, image_codec.INSTANCE_ENCODINGS)
    return image_codec.instances_to_ids(arr, msg.encoding)


def ids_to_instance_image(
    ids: np.ndarray, frame_id: str, stamp_ns: int = 0, encoding: str = "16UC1"
) -> Image:
    if encoding not in image_codec.INSTANCE_ENCODINGS:
        raise ValueError(f"encoding: must be one of {image_codec.INSTANCE_ENCODINGS}")
    return numpy_to_image(np.asarray(ids), encoding, frame_id, stamp_ns)


# ---------------------------------------------------------------- camera info


def camera_info_to_intrinsics(msg: CameraInfo) -> CameraIntrinsics:
    k = transforms.check_finite(msg.k, "CameraInfo.k").reshape(3, 3)
    if msg.width == 0 or msg.height == 0:
        raise ValueError(f"CameraInfo.width/height: zero size {msg.width} × {msg.height}")
    if k[0, 1] != 0.0 or k[1, 0] != 0.0 or k[2, 0] != 0 or k[2, 1] != 0 or k[2, 2] != 1.0:
        raise ValueError(f"CameraInfo.k: not a pinhole camera matrix: {k.tolist()}")
    return CameraIntrinsics(
        width=int(msg.width),
        height=int(msg.height),
        fx=float(k[0, 0]),
        fy=float(k[1, 1]),
        cx=float(k[0, 2]),
        cy=float(k[1, 2]),
        distortion_model=msg.distortion_model or "plumb_bob",
        distortion=tuple(float(d) for d in msg.d),
    )


def intrinsics_to_camera_info(
    intr: CameraIntrinsics, frame_id: str, stamp_ns: int = 0
) -> CameraInfo:
    K = intr.K
    P = np.zeros((3, 4))
    P[:3, :3] = K
    return CameraInfo(
        header=make_header(frame_id, stamp_ns),
        width=intr.width,
        height=intr.height,
        distortion_model=intr.distortion_model,
        d=list(intr.distortion),
        k=K.reshape(-1).tolist(),
        r=np.eye(3).reshape(-1).tolist(),
        p=P.reshape(-1).tolist(),
    )


# ---------------------------------------------------------------- point clouds


def cloud_to_structured(msg: PointCloud2) -> np.ndarray:
    """PointCloud2 → 1-D structured array (one record per point, fields by name)."""
    fields = [(f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields]
    return cloud_codec.decode(
        fields, msg.height, msg.width, msg.point_step, msg.row_step, msg.is_bigendian,
        bytes(msg.data) if not isinstance(msg.data, bytes) else msg.data,
    )  # fmt: skip


def structured_to_cloud(array: np.ndarray, frame_id: str, stamp_ns: int = 0) -> PointCloud2:
    """1-D structured array → unordered PointCloud2 (height 1). is_dense if x,y,z are finite."""
    fields, point_step, data = cloud_codec.encode(array)
    msg = PointCloud2(
        header=make_header(frame_id, stamp_ns),
        height=1,
        width=len(array),
        fields=[PointField(name=n, offset=o, datatype=d, count=c) for n, o, d, c in fields],
        is_bigendian=False,
        point_step=point_step,
        row_step=point_step * len(array),
    )
    names = array.dtype.names
    msg.is_dense = bool(
        all(n in names for n in "xyz")
        and all(np.isfinite(array[n]).all() for n in "xyz" if n in names)
    )
    msg.data = data
    return msg


def cloud_to_points(msg: PointCloud2) -> tuple[np.ndarray, np.ndarray | None]:
    """PointCloud2 → ((N, 3) float32 metres, (N,) int64 instance ids or None if absent)."""
    arr = cloud_to_structured(msg)
    names = arr.dtype.names
    for n in "xyz":
        if n not in names:
            raise ValueError(f"PointCloud2.fields: no {n!r} field (fields: {list(names)})")
    xyz = np.stack([arr["x"], arr["y"], arr["z"]], axis=1).astype(np.float32)
    inst = arr["instance"].astype(np.int64) if "instance" in names else None
    return xyz, inst


def points_to_cloud(
    xyz: np.ndarray, frame_id: str, stamp_ns: int = 0, instance: np.ndarray | None = None
) -> PointCloud2:
    """(N, 3) float32 metres and optional (N,) ids → PointCloud2 with x, y, z, instance."""
    return structured_to_cloud(cloud_codec.xyz_instance_array(xyz, instance), frame_id, stamp_ns)


# ---------------------------------------------------------------- occupancy grids


def occupancy_to_grid(msg: OccupancyGrid) -> GridMap:
    info = msg.info
    if info.width == 0 or info.height == 0:
        raise ValueError(f"OccupancyGrid.info: zero size {info.width} × {info.height}")
    if len(msg.data) != info.width * info.height:
        raise ValueError(
            f"OccupancyGrid.data: length {len(msg.data)} ≠ width × height = "
            f"{info.width * info.height}"
        )
    T = pose_to_matrix(info.origin, "OccupancyGrid.info.origin")
    if abs(T[2, 2] - 1.0) > 1e-6:
        raise ValueError("OccupancyGrid.info.origin: rotation must be about z only")
    x, y, yaw = transforms.matrix_to_se2(T)
    data = np.asarray(msg.data, dtype=np.int8).reshape(info.height, info.width)
    return GridMap(data, float(info.resolution), (x, y), yaw, msg.header.frame_id)


def grid_to_occupancy(grid: GridMap, stamp_ns: int = 0) -> OccupancyGrid:
    msg = OccupancyGrid(header=make_header(grid.frame_id, stamp_ns))
    msg.info.resolution = float(grid.resolution_m)
    msg.info.width = grid.width
    msg.info.height = grid.height
    msg.info.origin = matrix_to_pose(
        transforms.se2_to_matrix(grid.origin_xy_m[0], grid.origin_xy_m[1], grid.origin_yaw_rad)
    )
    msg.info.map_load_time = ns_to_time(stamp_ns)
    msg.data = grid.data.astype(np.int8).reshape(-1).tobytes()
    return msg


# ---------------------------------------------------------------- poses


def pose_to_matrix(pose: Pose, field: str = "pose") -> np.ndarray:
    """geometry_msgs/Pose → 4×4 float64 transform (T_frame_child)."""
    p, q = pose.position, pose.orientation
    t = transforms.check_finite([p.x, p.y, p.z], field + ".position")
    R = transforms.quat_to_matrix([q.x, q.y, q.z, q.w], field + ".orientation")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def matrix_to_pose(T: np.ndarray) -> Pose:
    T = transforms.check_transform(T)
    q = transforms.matrix_to_quat(T[:3, :3])
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in T[:3, 3])
    o = pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    return pose


@dataclass(frozen=True)
class StampedTransform:
    """A 4×4 ``T_<frame_id>_<child_frame_id>`` with its time stamp (ns)."""

    T: np.ndarray
    frame_id: str
    child_frame_id: str
    stamp_ns: int


def odometry_to_transform(msg: Odometry) -> StampedTransform:
    return StampedTransform(
        pose_to_matrix(msg.pose.pose, "Odometry.pose.pose"),
        msg.header.frame_id,
        msg.child_frame_id,
        time_to_ns(msg.header.stamp),
    )


def transform_to_odometry(
    T: np.ndarray,
    frame_id: str,
    child_frame_id: str,
    stamp_ns: int = 0,
    linear_x_mps: float = 0.0,
    angular_z_radps: float = 0.0,
) -> Odometry:
    msg = Odometry(header=make_header(frame_id, stamp_ns), child_frame_id=child_frame_id)
    msg.pose.pose = matrix_to_pose(T)
    if not (math.isfinite(linear_x_mps) and math.isfinite(angular_z_radps)):
        raise ValueError("Odometry.twist: NaN or inf velocity")
    msg.twist.twist.linear.x = float(linear_x_mps)
    msg.twist.twist.angular.z = float(angular_z_radps)
    return msg


def pose_stamped_to_transform(msg: PoseStamped) -> StampedTransform:
    return StampedTransform(
        pose_to_matrix(msg.pose, "PoseStamped.pose"), msg.header.frame_id, "",
        time_to_ns(msg.header.stamp),
    )  # fmt: skip


def transform_to_pose_stamped(T: np.ndarray, frame_id: str, stamp_ns: int = 0) -> PoseStamped:
    return PoseStamped(header=make_header(frame_id, stamp_ns), pose=matrix_to_pose(T))


def transform_to_tf(T: np.ndarray, frame_id: str, child_frame_id: str,
                    stamp_ns: int = 0) -> TransformStamped:  # fmt: skip
    """4×4 ``T_<frame_id>_<child_frame_id>`` → geometry_msgs/TransformStamped (one /tf edge)."""
    if not frame_id or not child_frame_id or frame_id == child_frame_id:
        raise ValueError(f"TransformStamped: frames {frame_id!r} → {child_frame_id!r} must be "
                         "two different non-empty names")  # fmt: skip
    pose = matrix_to_pose(T)
    msg = TransformStamped(header=make_header(frame_id, stamp_ns), child_frame_id=child_frame_id)
    tr, p = msg.transform.translation, pose.position
    tr.x, tr.y, tr.z = p.x, p.y, p.z
    msg.transform.rotation = pose.orientation
    return msg


def tf_to_transform(msg: TransformStamped) -> StampedTransform:
    """geometry_msgs/TransformStamped → :class:`StampedTransform`; ValueError on NaN, a
    non-unit quaternion or missing frame names."""
    if not msg.header.frame_id or not msg.child_frame_id:
        raise ValueError("TransformStamped: empty frame_id or child_frame_id")
    t, q = msg.transform.translation, msg.transform.rotation
    T = np.eye(4)
    T[:3, 3] = transforms.check_finite([t.x, t.y, t.z], "TransformStamped.translation")
    T[:3, :3] = transforms.quat_to_matrix([q.x, q.y, q.z, q.w], "TransformStamped.rotation")
    return StampedTransform(
        T, msg.header.frame_id, msg.child_frame_id, time_to_ns(msg.header.stamp)
    )


def tf_message(*edges: TransformStamped) -> TFMessage:
    """The /tf or /tf_static message of these edges."""
    return TFMessage(transforms=list(edges))


# ---------------------------------------------------------------- multi-channel maps


def chw_to_multiarray(array: np.ndarray, channel_names) -> UInt8MultiArray:
    """(C, H, W) uint8 → UInt8MultiArray with dims channel/height/width, names in dim[0].label."""
    arr = np.asarray(array)
    if arr.ndim != 3:
        raise ValueError(f"array: expected (C, H, W), got shape {arr.shape}")
    if 0 in arr.shape:
        raise ValueError(f"array: zero size {arr.shape}")
    if arr.dtype != np.uint8:
        raise ValueError(f"array: dtype must be uint8, got {arr.dtype}")
    names = list(channel_names)
    if len(names) != arr.shape[0]:
        raise ValueError(f"channel_names: {len(names)} names for {arr.shape[0]} channels")
    c, h, w = arr.shape
    msg = UInt8MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=layout.channel_label(names), size=c, stride=c * h * w),
        MultiArrayDimension(label="height", size=h, stride=h * w),
        MultiArrayDimension(label="width", size=w, stride=w),
    ]
    msg.layout.data_offset = 0
    msg.data = np.ascontiguousarray(arr).tobytes()
    return msg


def multiarray_to_chw(msg: UInt8MultiArray) -> tuple[np.ndarray, tuple[str, ...]]:
    """UInt8MultiArray from :func:`chw_to_multiarray` → ((C, H, W) uint8, channel names)."""
    dims = msg.layout.dim
    if len(dims) != 3:
        raise ValueError(f"UInt8MultiArray.layout.dim: expected 3 dims (C, H, W), got {len(dims)}")
    c, h, w = (int(d.size) for d in dims)
    if c * h * w == 0:
        raise ValueError(f"UInt8MultiArray.layout.dim: zero size {(c, h, w)}")
    if (dims[0].stride, dims[1].stride, dims[2].stride) != (c * h * w, h * w, w):
        raise ValueError("UInt8MultiArray.layout.dim: strides are not those of a packed C×H×W")
    off = int(msg.layout.data_offset)
    data = bytes(msg.data) if not isinstance(msg.data, bytes) else msg.data
    if len(data) != off + c * h * w:
        raise ValueError(
            f"UInt8MultiArray.data: length {len(data)} ≠ data_offset + C×H×W = {off + c * h * w}"
        )
    names = layout.parse_channel_label(dims[0].label, c)
    arr = np.frombuffer(data, dtype=np.uint8, offset=off).reshape(c, h, w).copy()
    return arr, names
