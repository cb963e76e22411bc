"""Raw sensor_msgs/Image buffers ⇄ numpy arrays, independent of any ROS message class.

The functions take and return the fields of an Image (encoding, height, width, step,
is_bigendian, data) so they can be tested and reused without rclpy.
"""

from __future__ import annotations

import numpy as np

#: encoding -> (numpy scalar type code, channels). Codes are byte-order free; the byte order
#: comes from ``is_bigendian``.
ENCODINGS: dict[str, tuple[str, int]] = {
    "32FC1": ("f4", 1),
    "64FC1": ("f8", 1),
    "16UC1": ("u2", 1),
    "16SC1": ("i2", 1),
    "32SC1": ("i4", 1),
    "8UC1": ("u1", 1),
    "8SC1": ("i1", 1),
    "mono8": ("u1", 1),
    "mono16": ("u2", 1),
    "8UC3": ("u1", 3),
    "rgb8": ("u1", 3),
    "bgr8": ("u1", 3),
    "rgba8": ("u1", 4),
    "bgra8": ("u1", 4),
    "32FC3": ("f4", 3),
}

#: Encodings accepted for depth images (REP-118: 32FC1 in metres; 16UC1 in millimetres, 0 invalid).
DEPTH_ENCODINGS = ("32FC1", "16UC1")
#: Encodings accepted for instance-id images (0 = no instance).
INSTANCE_ENCODINGS = ("16UC1", "32SC1")


def _dtype(encoding: str, is_bigendian: bool) -> tuple[np.dtype, int]:
    if encoding not in ENCODINGS:
        raise ValueError(
            f"Image.encoding: unsupported encoding {encoding!r}; supported: {sorted(ENCODINGS)}"
        )
    code, channels = ENCODINGS[encoding]
    order = ">" if is_bigendian else "<"
    return np.dtype(order + code), channels


def decode(
    encoding: str, height: int, width: int, step: int, is_bigendian: bool, data: bytes
) -> np.ndarray:
    """Decode an Image buffer.

    Returns an array of shape (height, width) for one channel or (height, width, C), in native
    byte order, owning its memory. Row padding (``step`` larger than the pixel bytes of a row)
    is removed. Raises ValueError naming the offending field.
    """
    dtype, channels = _dtype(encoding, bool(is_bigendian))
    height, width, step = int(height), int(width), int(step)
    if height <= 0:
        raise ValueError(f"Image.height: must be positive, got {height}")
    if width <= 0:
        raise ValueError(f"Image.width: must be positive, got {width}")
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes:
        raise ValueError(
            f"Image.step: {step} is smaller than width × pixel size = {row_bytes} for {encoding}"
        )
    buf = memoryview(data).cast("B") if not isinstance(data, (bytes, bytearray)) else data
    if len(buf) != step * height:
        raise ValueError(
            f"Image.data: length {len(buf)} ≠ step × height = {step} × {height} = {step * height}"
        )
    raw = np.frombuffer(buf, dtype=np.uint8).reshape(height, step)[:, :row_bytes]
    arr = np.ascontiguousarray(raw).view(dtype).reshape(height, width, channels)
    arr = arr.astype(dtype.newbyteorder("="), copy=True)
    return arr[:, :, 0] if channels == 1 else arr


def encode(
    array: np.ndarray, encoding: str, is_bigendian: bool = False, step: int | None = None
) -> tuple[int, int, int, bytes]:
    """Encode an array as an Image buffer.

    ``array``: (H, W) or (H, W, C) matching ``encoding``. ``step`` defaults to the packed row
    size; a larger step pads each row with zero bytes. Returns (height, width, step, data).
    """
    dtype, channels = _dtype(encoding, bool(is_bigendian))
    arr = np.asarray(array)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[2] != channels:
        raise ValueError(
            f"array: shape {np.shape(array)} does not match {encoding} ({channels} channel(s))"
        )
    height, width = arr.shape[:2]
    if height == 0 or width == 0:
        raise ValueError(f"array: zero size image {np.shape(array)}")
    if arr.dtype.kind != dtype.kind and not (arr.dtype.kind in "iub" and dtype.kind in "iu"):
        raise ValueError(f"array: dtype {arr.dtype} cannot be stored as {encoding}")
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        if arr.size and (arr.min() < info.min or arr.max() > info.max):
            raise ValueError(f"array: values outside the range of {encoding}")
    packed = np.ascontiguousarray(arr.astype(dtype, copy=False)).reshape(height, -1).view(np.uint8)
    row_bytes = packed.shape[1]
    if step is None:
        step = row_bytes
    if step < row_bytes:
        raise ValueError(f"step: {step} is smaller than the packed row size {row_bytes}")
    if step > row_bytes:
        padded = np.zeros((height, step), dtype=np.uint8)
        padded[:, :row_bytes] = packed
        packed = padded
    return height, width, int(step), packed.tobytes()


def depth_to_metres(array: np.ndarray, encoding: str) -> np.ndarray:
    """Decoded depth (from :func:`decode`) → (H, W) float32 metres, NaN where invalid.

    32FC1 is metres already (non-finite and non-positive values become NaN); 16UC1 is
    millimetres with 0 meaning invalid.
    """
    if encoding == "32FC1":
        out = np.asarray(array, dtype=np.float32).copy()
        out[~np.isfinite(out) | (out <= 0.0)] = np.nan
        return out
    if encoding == "16UC1":
        mm = np.asarray(array)
        out = mm.astype(np.float32) * np.float32(1e-3)
        out[mm == 0] = np.nan
        return out
    raise ValueError(f"Image.encoding: depth must be one of {DEPTH_ENCODINGS}, got {encoding!r}")


def metres_to_depth(depth_m: np.ndarray, encoding: str = "32FC1") -> np.ndarray:
    """(H, W) metres → array ready for :func:`encode`. Invalid (NaN, ≤ 0, > 65.535 m) → NaN / 0."""
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth_m: expected (H, W), got shape {depth.shape}")
    valid = np.isfinite(depth) & (depth > 0.0)
    if encoding == "32FC1":
        return np.where(valid, depth, np.float32(np.nan)).astype(np.float32)
    if encoding == "16UC1":
        mm_f = np.where(valid, np.rint(depth.astype(np.float64) * 1000.0), 0.0)
        ok = valid & (mm_f <= 65535)
        mm = np.zeros(depth.shape, dtype=np.uint16)
        mm[ok] = np.clip(mm_f[ok], 1, 65535).astype(np.uint16)
        return mm
    raise ValueError(f"encoding: depth must be one of {DEPTH_ENCODINGS}, got {encoding!r}")


def instances_to_ids(array: np.ndarray, encoding: str) -> np.ndarray:
    """Decoded instance image → (H, W) int32 ids, 0 = no instance. Negative ids are rejected."""
    if encoding not in INSTANCE_ENCODINGS:
        raise ValueError(
            f"Image.encoding: instance ids must be one of {INSTANCE_ENCODINGS}, got {encoding!r}"
        )
    ids = np.asarray(array).astype(np.int32)
    if ids.size and ids.min() < 0:
        raise ValueError("Image.data: negative instance id")
    return ids
