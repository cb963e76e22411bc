"""Pinhole camera intrinsics shared by the simulator, perception and the planners."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels; image (width × height). Distortion as in CameraInfo.

    Pixel (u, v) centres are at integer coordinates; the optical frame is x right, y down,
    z forward (REP-103 ``*_optical_frame``).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = "plumb_bob"
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self):
        if int(self.width) <= 0:
            raise ValueError(f"CameraInfo.width: must be positive, got {self.width}")
        if int(self.height) <= 0:
            raise ValueError(f"CameraInfo.height: must be positive, got {self.height}")
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"CameraInfo.k ({name}): not finite: {v}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(
                f"CameraInfo.k: focal lengths must be positive, got {self.fx}, {self.fy}"
            )
        if not all(math.isfinite(d) for d in self.distortion):
            raise ValueError("CameraInfo.d: contains NaN or inf")

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float) -> CameraIntrinsics:
        """Square pixels, principal point at the image centre, horizontal FOV in degrees."""
        if not 0.0 < hfov_deg < 180.0:
            raise ValueError(f"hfov_deg: must be in (0, 180), got {hfov_deg}")
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(int(width), int(height), f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def hfov_rad(self) -> float:
        return 2.0 * math.atan2(self.width / 2.0, self.fx)

    @property
    def vfov_rad(self) -> float:
        return 2.0 * math.atan2(self.height / 2.0, self.fy)

    def decimated(self, k: int) -> CameraIntrinsics:
        """The intrinsics of :func:`decimate_image` (every k-th pixel from k // 2, in u and v)."""
        k = _check_factor(k)
        if k == 1:
            return self
        o = k // 2
        return CameraIntrinsics(
            width=len(range(o, self.width, k)), height=len(range(o, self.height, k)),
            fx=self.fx / k, fy=self.fy / k, cx=(self.cx - o) / k, cy=(self.cy - o) / k,
            distortion_model=self.distortion_model, distortion=self.distortion,
        )  # fmt: skip

    def rays(self) -> np.ndarray:
        """(H, W, 3) float32 ray directions in the optical frame with z = 1."""
        u = np.arange(self.width, dtype=np.float32)
        v = np.arange(self.height, dtype=np.float32)
        uu, vv = np.meshgrid(u, v)
        return np.stack(
            [(uu - self.cx) / self.fx, (vv - self.cy) / self.fy, np.ones_like(uu)], axis=-1
        ).astype(np.float32)

    def backproject(self, depth_m: np.ndarray) -> np.ndarray:
        """(H, W) metres (NaN invalid) → (N, 3) float32 points of the valid pixels, optical frame."""
        depth = np.asarray(depth_m, dtype=np.float32)
        if depth.shape != (self.height, self.width):
            raise ValueError(
                f"depth: shape {depth.shape} does not match intrinsics {(self.height, self.width)}"
            )
        valid = np.isfinite(depth) & (depth > 0)
        return (self.rays()[valid] * depth[valid][:, None]).astype(np.float32)


def _check_factor(k) -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"decimation factor: must be an integer ≥ 1, got {k!r}")
    return int(k)


def decimate_image(image: np.ndarray, k: int) -> np.ndarray:
    """Every k-th pixel of an (H, W) image from k // 2 in rows and columns (nearest sample:
    depth is never averaged across an edge, ids never mixed); pairs with
    :meth:`CameraIntrinsics.decimated`."""
    k = _check_factor(k)
    if k == 1:
        return image
    o = k // 2
    return np.ascontiguousarray(image[o::k, o::k])
