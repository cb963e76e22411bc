"""Analytic depth of a box room with box furniture, for tests that need no simulator.

Each box is (lo, hi) corners in metres (map frame, z up); the room is seen from inside,
furniture from outside. Depth is along the optical axis, as a depth camera reports it.
"""

from __future__ import annotations

import numpy as np

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.core.cloud import mount_transform

MOUNT = mount_transform((0.0, 0.0, 1.0), (-np.pi / 2, 0.0, -np.pi / 2))


def base_pose(x, y, yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [x, y]
    return T


def render(intr: CameraIntrinsics, T_map_camera, room, boxes=(), max_depth_m=8.0):
    """(H, W) float32 depth (NaN beyond max_depth_m) and (H, W) int32 ids (0 room, k+1 box k)."""
    rays_cam = intr.rays().reshape(-1, 3).astype(np.float64)  # z = 1: t is the depth
    R, o = T_map_camera[:3, :3], T_map_camera[:3, 3]
    d = rays_cam @ R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        lo, hi = np.asarray(room[0], float), np.asarray(room[1], float)
        t1, t2 = (lo - o) * inv, (hi - o) * inv
        t_exit = np.nanmin(np.where(np.isnan(np.maximum(t1, t2)), np.inf, np.maximum(t1, t2)), 1)
        depth = t_exit.copy()
        ids = np.zeros(len(d), np.int32)
        for k, (blo, bhi) in enumerate(boxes):
            b1, b2 = (np.asarray(blo) - o) * inv, (np.asarray(bhi) - o) * inv
            tn = np.max(np.minimum(b1, b2), axis=1)
            tf = np.min(np.maximum(b1, b2), axis=1)
            hit = (tn <= tf) & (tn > 0) & (tn < depth)
            depth[hit] = tn[hit]
            ids[hit] = k + 1
    depth[~np.isfinite(depth) | (depth > max_depth_m)] = np.nan
    return depth.reshape(intr.height, intr.width).astype(np.float32), ids.reshape(
        intr.height, intr.width
    )


def box_surface_samples(lo, hi, spacing, inside=False):
    """(N, 3) points on the faces of an axis-aligned box (a regular grid of ``spacing``)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pts = []
    for axis in range(3):
        a, b = [i for i in range(3) if i != axis]
        ua = np.arange(lo[a], hi[a] + 1e-9, spacing)
        ub = np.arange(lo[b], hi[b] + 1e-9, spacing)
        ga, gb = np.meshgrid(ua, ub)
        for v in (lo[axis], hi[axis]):
            p = np.zeros((ga.size, 3))
            p[:, axis], p[:, a], p[:, b] = v, ga.ravel(), gb.ravel()
            pts.append(p)
    return np.concatenate(pts)
