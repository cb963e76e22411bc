"""Small SE(3) helpers for planar robots: yaw, interpolation, ground-plane projection."""

from __future__ import annotations

import math

import numpy as np

from scanbot_common.core import transforms


def yaw_of(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def planar_merge(T_icp: np.ndarray, T_pred: np.ndarray) -> np.ndarray:
    """x, y, yaw from ``T_icp``; z, roll, pitch from ``T_pred`` (a robot on a flat floor)."""
    dyaw = transforms.wrap_angle(yaw_of(T_icp) - yaw_of(T_pred))
    c, s = math.cos(dyaw), math.sin(dyaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = Rz @ T_pred[:3, :3]
    T[:2, 3] = T_icp[:2, 3]
    T[2, 3] = T_pred[2, 3]
    return T


def blend(T_a: np.ndarray, T_b: np.ndarray, w: float) -> np.ndarray:
    """Pose between ``T_a`` (w = 0) and ``T_b`` (w = 1): translation lerp, rotation slerp."""
    d = transforms.invert(T_a) @ T_b
    R = d[:3, :3]
    angle = math.acos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))
    out = np.eye(4)
    if angle < 1e-9:
        out[:3, :3] = np.eye(3)
    else:
        k = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        k /= np.linalg.norm(k)
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        a = w * angle
        out[:3, :3] = np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K
    out[:3, 3] = w * d[:3, 3]
    return T_a @ out
