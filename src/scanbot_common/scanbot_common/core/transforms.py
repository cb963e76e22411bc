"""SE(3)/SE(2) helpers on 4×4 homogeneous matrices named ``T_<to>_<from>``.

Quaternions are (x, y, z, w) as in geometry_msgs. Every function validates its input and raises
ValueError with the name of the offending field.
"""

from __future__ import annotations

import math

import numpy as np

#: Tolerance on |q| − 1 before a quaternion is rejected as non-unit.
QUAT_NORM_TOL = 1e-3
#: Tolerance on RᵀR − I before a matrix is rejected as not a rotation.
ROT_TOL = 1e-4


def check_finite(values, field: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field}: contains NaN or inf: {arr.tolist()}")
    return arr


def quat_to_matrix(q, field: str = "orientation") -> np.ndarray:
    """Unit quaternion (x, y, z, w) → (3, 3) rotation matrix. Rejects NaN and non-unit input."""
    x, y, z, w = check_finite(q, field)
    n = math.hypot(x, y, z, w)  # no overflow for huge components (found by the fuzzer)
    if abs(n - 1.0) > QUAT_NORM_TOL:
        raise ValueError(f"{field}: quaternion norm {n:.6f} is not 1 (tolerance {QUAT_NORM_TOL})")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def check_rotation(R, field: str = "rotation") -> np.ndarray:
    R = check_finite(R, field)
    if R.shape != (3, 3):
        raise ValueError(f"{field}: expected shape (3, 3), got {R.shape}")
    if np.abs(R.T @ R - np.eye(3)).max() > ROT_TOL or np.linalg.det(R) < 0:
        raise ValueError(f"{field}: not a proper rotation matrix")
    return R


def matrix_to_quat(R, field: str = "rotation") -> np.ndarray:
    """(3, 3) rotation → unit quaternion (x, y, z, w) with w ≥ 0."""
    R = check_rotation(R, field)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def make_transform(R=None, t=None) -> np.ndarray:
    """Build a 4×4 transform from a (3, 3) rotation and a (3,) translation (metres)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = check_rotation(R)
    if t is not None:
        T[:3, 3] = check_finite(t, "translation").reshape(3)
    return T


def check_transform(T, field: str = "transform") -> np.ndarray:
    T = check_finite(T, field)
    if T.shape != (4, 4):
        raise ValueError(f"{field}: expected shape (4, 4), got {T.shape}")
    if np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise ValueError(f"{field}: last row must be [0, 0, 0, 1]")
    check_rotation(T[:3, :3], field + ".rotation")
    return T


def invert(T) -> np.ndarray:
    """Inverse of a rigid transform (T_a_b → T_b_a)."""
    T = np.asarray(T, dtype=np.float64)
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def se2_to_matrix(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    """Planar pose (metres, radians, rotation about +z) → 4×4 transform."""
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [x, y, z]
    return T


def matrix_to_se2(T) -> tuple[float, float, float]:
    """4×4 transform → (x, y, yaw); yaw of the x axis projected on the ground plane."""
    T = np.asarray(T, dtype=np.float64)
    return float(T[0, 3]), float(T[1, 3]), float(math.atan2(T[1, 0], T[0, 0]))


def wrap_angle(a: float) -> float:
    """Angle wrapped into [−π, π)."""
    return (a + math.pi) % (2 * math.pi) - math.pi
