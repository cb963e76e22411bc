"""Depth image → point cloud in the camera frame, with the pixels' instance ids and normals."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanbot_common.core.camera import CameraIntrinsics


@dataclass(frozen=True)
class FrameCloud:
    """The valid pixels of one depth frame.

    ``points``: (N, 3) float32 metres in the camera optical frame (z forward).
    ``instance``: (N,) int64 instance id, 0 = none. ``pixels``: (N, 2) int (row, col).
    """

    points: np.ndarray
    instance: np.ndarray
    pixels: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def check_depth(depth_m: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Validate a depth image against the intrinsics; returns (H, W) float32, NaN invalid.

    Raises ValueError on a size mismatch or +inf/−inf depth (a driver bug, not "no return").
    """
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.shape != (intr.height, intr.width):
        raise ValueError(
            f"depth: shape {depth.shape} does not match camera_info {(intr.height, intr.width)}"
        )
    if np.isinf(depth).any():
        raise ValueError(f"depth: {int(np.isinf(depth).sum())} pixels are ±inf")
    return depth


def depth_to_cloud(
    depth_m: np.ndarray,
    intr: CameraIntrinsics,
    min_depth_m: float,
    max_depth_m: float,
    instance_ids: np.ndarray | None = None,
    pixel_stride: int = 1,
) -> FrameCloud:
    """Back-project pixels with min_depth_m < depth < max_depth_m (along the optical axis).

    ``depth_m``: (H, W) metres, NaN or ≤ 0 invalid. ``instance_ids``: (H, W) ints or None.
    Pixels beyond the limits are dropped, never clamped.
    """
    depth = check_depth(depth_m, intr)
    rays = intr.rays()
    if instance_ids is not None:
        instance_ids = np.asarray(instance_ids)
        if instance_ids.shape != depth.shape:
            raise ValueError(
                f"instances: shape {instance_ids.shape} does not match depth {depth.shape}"
            )
    if pixel_stride > 1:
        depth = depth[::pixel_stride, ::pixel_stride]
        rays = rays[::pixel_stride, ::pixel_stride]
        if instance_ids is not None:
            instance_ids = instance_ids[::pixel_stride, ::pixel_stride]
    with np.errstate(invalid="ignore"):
        valid = (depth > min_depth_m) & (depth < max_depth_m)
    rows, cols = np.nonzero(valid)
    d = depth[rows, cols]
    points = (rays[rows, cols] * d[:, None]).astype(np.float32)
    if instance_ids is None:
        inst = np.zeros(len(d), dtype=np.int64)
    else:
        inst = instance_ids[rows, cols].astype(np.int64)
    pixels = np.stack([rows, cols], axis=1) * pixel_stride
    return FrameCloud(points, inst, pixels)


def depth_normals(depth_m: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """(H, W, 3) float32 unit normals in the optical frame from neighbouring pixels.

    Normals point towards the camera; NaN where a neighbour is missing or the surface jumps
    (a depth edge), so that no false normal is taken across an occlusion boundary.
    """
    depth = np.asarray(depth_m, dtype=np.float32)
    pts = intr.rays() * depth[:, :, None]
    du = np.full_like(pts, np.nan)
    dv = np.full_like(pts, np.nan)
    # central differences inside, one-sided at the border
    du[:, 1:-1] = pts[:, 2:] - pts[:, :-2]
    dv[1:-1, :] = pts[2:, :] - pts[:-2, :]
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=2, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / norm
        # depth jumps over 10 % of the range between the neighbours: an edge, no normal
        jump = np.zeros(depth.shape, dtype=bool)
        jump[:, 1:-1] |= np.abs(depth[:, 2:] - depth[:, :-2]) > 0.1 * depth[:, 1:-1]
        jump[1:-1, :] |= np.abs(depth[2:, :] - depth[:-2, :]) > 0.1 * depth[1:-1, :]
        n[jump] = np.nan
        flip = np.sum(n * pts, axis=2) > 0
    n[flip] *= -1
    return n.astype(np.float32)


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4×4 ``T_<to>_<from>`` to (N, 3) points in <from>; returns (N, 3) float32."""
    T = np.asarray(T, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64)
    return (pts @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


def voxel_downsample(points: np.ndarray, voxel_m: float, *extra: np.ndarray):
    """Keep the first point of each voxel; returns (points, *extra) subsets in the same order."""
    if voxel_m <= 0 or len(points) == 0:
        return (points, *extra)
    keys = np.floor(np.asarray(points) / voxel_m).astype(np.int64)
    _, idx = np.unique(keys, axis=0, return_index=True)
    idx.sort()
    return (points[idx], *(e[idx] for e in extra))


def mount_transform(xyz_m, rpy_rad) -> np.ndarray:
    """4×4 ``T_base_sensor`` from a translation (metres) and roll, pitch, yaw (radians),
    R = Rz(yaw) Ry(pitch) Rx(roll) as in URDF. The default camera mount (−π/2, 0, −π/2) puts
    the optical z axis along base +x, x along −y and y along −z."""
    r, p, y = (float(v) for v in rpy_rad)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry @ Rx
    T[:3, 3] = np.asarray(xyz_m, dtype=np.float64).reshape(3)
    return T
