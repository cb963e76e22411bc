"""Raw sensor_msgs/PointCloud2 buffers ⇄ numpy structured arrays, without ROS message classes.

A field is ``(name, offset, datatype, count)`` with the PointField datatype constants below.
"""

from __future__ import annotations

import numpy as np

# sensor_msgs/PointField datatype constants
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
_CODES = {INT8: "i1", UINT8: "u1", INT16: "i2", UINT16: "u2", INT32: "i4", UINT32: "u4",
          FLOAT32: "f4", FLOAT64: "f8"}  # fmt: skip
_FROM_KIND = {v: k for k, v in _CODES.items()}

Field = tuple[str, int, int, int]

#: The layout ScanBot publishes: x, y, z float32 metres plus a uint32 instance id (0 = none).
XYZI_FIELDS: tuple[Field, ...] = (
    ("x", 0, FLOAT32, 1),
    ("y", 4, FLOAT32, 1),
    ("z", 8, FLOAT32, 1),
    ("instance", 12, UINT32, 1),
)


def fields_to_dtype(fields, point_step: int, is_bigendian: bool) -> np.dtype:
    """PointCloud2 fields → numpy structured dtype of itemsize ``point_step``."""
    names, formats, offsets = [], [], []
    order = ">" if is_bigendian else "<"
    for name, offset, datatype, count in fields:
        if datatype not in _CODES:
            raise ValueError(f"PointCloud2.fields[{name!r}].datatype: unknown value {datatype}")
        if count < 1:
            raise ValueError(f"PointCloud2.fields[{name!r}].count: must be ≥ 1, got {count}")
        if name in names:
            raise ValueError(f"PointCloud2.fields: duplicate field name {name!r}")
        fmt = np.dtype(order + _CODES[datatype])
        if offset < 0 or offset + fmt.itemsize * count > point_step:
            raise ValueError(
                f"PointCloud2.fields[{name!r}].offset: {offset} does not fit point_step {point_step}"
            )
        names.append(name)
        formats.append(fmt if count == 1 else (fmt, (count,)))
        offsets.append(offset)
    try:
        return np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step}
        )
    except ValueError as exc:  # overlapping fields
        raise ValueError(f"PointCloud2.fields: invalid layout: {exc}") from exc


def dtype_to_fields(dtype: np.dtype) -> tuple[list[Field], int]:
    """Structured dtype → (fields, point_step)."""
    if dtype.names is None:
        raise ValueError("array: expected a structured array with named fields")
    fields = []
    for name in dtype.names:
        fmt, offset = dtype.fields[name][:2]
        count = 1
        if fmt.subdtype is not None:
            fmt, shape = fmt.subdtype
            count = int(np.prod(shape))
        code = fmt.kind + str(fmt.itemsize)
        if code not in _FROM_KIND:
            raise ValueError(f"array: field {name!r} has unsupported dtype {fmt}")
        fields.append((name, int(offset), _FROM_KIND[code], count))
    return fields, int(dtype.itemsize)


def decode(fields, height: int, width: int, point_step: int, row_step: int,
           is_bigendian: bool, data: bytes) -> np.ndarray:  # fmt: skip
    """PointCloud2 buffer → 1-D structured array (height × width points, native byte order)."""
    height, width, point_step, row_step = int(height), int(width), int(point_step), int(row_step)
    if height < 0 or width < 0:
        raise ValueError(f"PointCloud2.height/width: negative size {height} × {width}")
    if point_step <= 0:
        raise ValueError(f"PointCloud2.point_step: must be positive, got {point_step}")
    if not fields:
        raise ValueError("PointCloud2.fields: empty")
    if row_step < width * point_step:
        raise ValueError(
            f"PointCloud2.row_step: {row_step} < width × point_step = {width * point_step}"
        )
    if len(data) != row_step * height:
        raise ValueError(
            f"PointCloud2.data: length {len(data)} ≠ row_step × height = {row_step * height}"
        )
    dtype = fields_to_dtype(fields, point_step, is_bigendian)
    if height * width == 0:
        return np.zeros(0, dtype=dtype.newbyteorder("="))
    raw = np.frombuffer(data, dtype=np.uint8).reshape(height, row_step)[:, : width * point_step]
    arr = np.ascontiguousarray(raw).view(dtype).reshape(-1)
    native = np.dtype(
        {
            "names": dtype.names,
            "formats": [dtype.fields[n][0].newbyteorder("=") for n in dtype.names],
            "offsets": [dtype.fields[n][1] for n in dtype.names],
            "itemsize": dtype.itemsize,
        }
    )
    return arr.astype(native)


def encode(array: np.ndarray) -> tuple[list[Field], int, bytes]:
    """1-D structured array → (fields, point_step, data), little-endian, unordered (height 1)."""
    arr = np.asarray(array)
    if arr.dtype.names is None:
        raise ValueError("array: expected a structured array with named fields")
    if arr.ndim != 1:
        raise ValueError(f"array: expected 1-D, got shape {arr.shape}")
    fields, point_step = dtype_to_fields(arr.dtype)
    little = np.dtype(
        {
            "names": arr.dtype.names,
            "formats": [arr.dtype.fields[n][0].newbyteorder("<") for n in arr.dtype.names],
            "offsets": [arr.dtype.fields[n][1] for n in arr.dtype.names],
            "itemsize": arr.dtype.itemsize,
        }
    )
    return fields, point_step, np.ascontiguousarray(arr.astype(little)).tobytes()


def xyz_instance_array(xyz: np.ndarray, instance: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) metres and optional (N,) ids → structured array with :data:`XYZI_FIELDS`."""
    xyz = np.asarray(xyz, dtype=np.float32)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"xyz: expected shape (N, 3), got {xyz.shape}")
    dtype = fields_to_dtype(XYZI_FIELDS, 16, False)
    out = np.zeros(len(xyz), dtype=dtype)
    out["x"], out["y"], out["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if instance is not None:
        inst = np.asarray(instance)
        if inst.shape != (len(xyz),):
            raise ValueError(f"instance: expected shape ({len(xyz)},), got {inst.shape}")
        if inst.size and inst.min() < 0:
            raise ValueError("instance: negative instance id")
        out["instance"] = inst.astype(np.uint32)
    return out
