"""Core image codec: round trips over every encoding, padding and byte order; garbage rejected."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scanbot_common.core import image_codec


def _array_for(encoding, h, w, rng):
    code, ch = image_codec.ENCODINGS[encoding]
    dt = np.dtype("<" + code)
    shape = (h, w) if ch == 1 else (h, w, ch)
    if dt.kind == "f":
        return rng.standard_normal(shape).astype(dt)
    info = np.iinfo(dt)
    return rng.integers(info.min, info.max, size=shape, endpoint=True).astype(dt)


@settings(max_examples=200, deadline=None)
@given(
    encoding=st.sampled_from(sorted(image_codec.ENCODINGS)),
    h=st.integers(1, 9),
    w=st.integers(1, 9),
    pad=st.integers(0, 7),
    big=st.booleans(),
    seed=st.integers(0, 2**31 - 1),
)
def test_round_trip_any_encoding_padding_endianness(encoding, h, w, pad, big, seed):
    arr = _array_for(encoding, h, w, np.random.default_rng(seed))
    _, ch = image_codec.ENCODINGS[encoding]
    row = w * ch * arr.dtype.itemsize
    height, width, step, data = image_codec.encode(arr, encoding, big, row + pad)
    assert (height, width, step, len(data)) == (h, w, row + pad, (row + pad) * h)
    back = image_codec.decode(encoding, height, width, step, big, data)
    assert back.dtype.byteorder in ("=", "|") or back.dtype.isnative
    np.testing.assert_array_equal(back, arr)


def test_big_endian_bytes_are_interpreted_big_endian():
    data = np.array([[1, 256]], dtype=">u2").tobytes()
    out = image_codec.decode("16UC1", 1, 2, 4, True, data)
    assert out.tolist() == [[1, 256]]
    out_le = image_codec.decode("16UC1", 1, 2, 4, False, data)
    assert out_le.tolist() == [[256, 1]]


def test_padding_bytes_are_dropped():
    # 2×2 16UC1 with 3 pad bytes per row; pad bytes hold garbage that must not leak in.
    rows = [
        np.array([7, 8], "<u2").tobytes() + b"\xff\xfe\xfd",
        np.array([9, 10], "<u2").tobytes() + b"\x01\x02\x03",
    ]
    out = image_codec.decode("16UC1", 2, 2, 7, False, b"".join(rows))
    assert out.tolist() == [[7, 8], [9, 10]]


@pytest.mark.parametrize(
    "args, field",
    [
        (("32FC1", 2, 2, 8, False, b"\0" * 15), "Image.data"),
        (("32FC1", 2, 2, 7, False, b"\0" * 14), "Image.step"),
        (("32FC1", 0, 2, 8, False, b""), "Image.height"),
        (("32FC1", 2, 0, 0, False, b""), "Image.width"),
        (("yuv422", 2, 2, 8, False, b"\0" * 16), "Image.encoding"),
    ],
)
def test_malformed_buffers_name_the_field(args, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        image_codec.decode(*args)


@settings(max_examples=300, deadline=None)
@given(
    encoding=st.sampled_from(sorted(image_codec.ENCODINGS) + ["", "bogus", "32fc1"]),
    h=st.integers(-3, 6),
    w=st.integers(-3, 6),
    step=st.integers(-5, 40),
    big=st.booleans(),
    data=st.binary(max_size=200),
)
def test_garbage_raises_value_error_or_decodes_consistently(encoding, h, w, step, big, data):
    try:
        out = image_codec.decode(encoding, h, w, step, big, data)
    except ValueError:
        return
    assert out.shape[:2] == (h, w)
    assert len(data) == step * h


def test_depth_16uc1_zero_is_invalid_and_mm_become_metres():
    mm = np.array([[0, 1500], [65535, 1]], dtype=np.uint16)
    m = image_codec.depth_to_metres(mm, "16UC1")
    assert np.isnan(m[0, 0])
    np.testing.assert_allclose(m[0, 1], 1.5)
    np.testing.assert_allclose(m[1, 0], 65.535)
    np.testing.assert_allclose(m[1, 1], 0.001)


def test_depth_32fc1_non_finite_and_non_positive_are_nan():
    d = np.array([[np.inf, -np.inf, 0.0, -1.0, 2.5, np.nan]], dtype=np.float32)
    m = image_codec.depth_to_metres(d, "32FC1")
    assert np.isnan(m[0, :4]).all() and np.isnan(m[0, 5])
    assert m[0, 4] == np.float32(2.5)


def test_metres_to_16uc1_rounds_and_marks_invalid_zero():
    d = np.array([[1.2344, np.nan, -1.0, 70.0]], dtype=np.float32)
    mm = image_codec.metres_to_depth(d, "16UC1")
    assert mm.tolist() == [[1234, 0, 0, 0]]


def test_instances_reject_negative_and_wrong_encoding():
    with pytest.raises(ValueError, match="negative"):
        image_codec.instances_to_ids(np.array([[-1]], np.int32), "32SC1")
    with pytest.raises(ValueError, match="Image.encoding"):
        image_codec.instances_to_ids(np.array([[1.0]], np.float32), "32FC1")


def test_encode_rejects_shape_and_range_mismatch():
    with pytest.raises(ValueError, match="channel"):
        image_codec.encode(np.zeros((2, 2, 3), np.uint8), "mono8")
    with pytest.raises(ValueError, match="range"):
        image_codec.encode(np.array([[70000]], np.int64), "16UC1")
    with pytest.raises(ValueError, match="zero size"):
        image_codec.encode(np.zeros((0, 3), np.float32), "32FC1")
