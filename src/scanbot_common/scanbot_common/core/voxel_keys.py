"""How a point on a surface is assigned to a voxel of a lattice anchored at the origin.

A surface point lies on a face; when the face lies on a voxel boundary (boxes on a 2 cm grid do)
a plain ``floor(p / voxel)`` puts the point on either side at random, depending on the last bit
of its coordinates. Ground truth (sim) and observations (perception) therefore key a surface
point by the voxel a small distance **inside** the surface, on the solid side:

- ground truth: ``p − SURFACE_KEY_INSET_M · n_outward``;
- an observation: the point moved ``SURFACE_KEY_INSET_M`` further along its viewing ray
  (the camera sees the outside of a face, so the ray enters the solid there).

The inset (0.1 mm) is far above the rendering round-off (~1e-6 m) and far below a voxel (2 cm).
"""

from __future__ import annotations

import numpy as np

#: Depth of the keyed point below the surface (metres).
SURFACE_KEY_INSET_M = 1e-4


def inset_along_normal(points: np.ndarray, outward_normals: np.ndarray) -> np.ndarray:
    """Ground-truth surface points moved ``SURFACE_KEY_INSET_M`` against their outward normal."""
    return np.asarray(points, np.float64) - SURFACE_KEY_INSET_M * np.asarray(
        outward_normals, np.float64
    )


def inset_along_ray(points_cam: np.ndarray) -> np.ndarray:
    """Observed points (camera frame, camera at the origin) moved ``SURFACE_KEY_INSET_M``
    further along their viewing rays. Points at the origin are returned unchanged."""
    p = np.asarray(points_cam, np.float64)
    d = np.linalg.norm(p, axis=-1, keepdims=True)
    return p * (1.0 + SURFACE_KEY_INSET_M / np.maximum(d, 1e-12))


def surface_voxel_index(points_inset: np.ndarray, voxel_size_m: float) -> np.ndarray:
    """(N, 3) inset points → (N, 3) int64 lattice indices."""
    return np.floor(np.asarray(points_inset, np.float64) / voxel_size_m).astype(np.int64)
