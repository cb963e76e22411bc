"""Decimated depth images and their intrinsics: a decimated pixel's ray is the ray of the
full-resolution pixel it was taken from (property-based)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scanbot_common.core.camera import CameraIntrinsics, decimate_image


@settings(max_examples=60, deadline=None)
@given(
    w=st.integers(1, 90), h=st.integers(1, 70), k=st.integers(1, 7),
    fx=st.floats(20, 800), fy=st.floats(20, 800),
    cx=st.floats(-10, 100), cy=st.floats(-10, 80),
)  # fmt: skip
def test_a_decimated_pixel_keeps_its_ray(w, h, k, fx, fy, cx, cy):
    full = CameraIntrinsics(w, h, fx, fy, cx, cy)
    if min(w, h) <= k // 2:  # no pixel left: refused, not an empty camera
        with pytest.raises(ValueError, match="must be positive"):
            full.decimated(k)
        return
    small = full.decimated(k)
    img = np.arange(w * h, dtype=np.float64).reshape(h, w)
    dec = decimate_image(img, k)
    assert dec.shape == (small.height, small.width)
    rows, cols = np.divmod(dec.astype(np.int64), w)  # which full pixel each one came from
    np.testing.assert_allclose(small.rays(), full.rays()[rows, cols], rtol=1e-5, atol=1e-5)


def test_640x480_by_5_is_128x96_and_bad_factors_are_refused():
    fetch = CameraIntrinsics(640, 480, 554.3, 554.3, 320.5, 240.5)
    small = fetch.decimated(5)
    assert (small.width, small.height) == (128, 96)
    assert small.hfov_rad == pytest.approx(fetch.hfov_rad, abs=0.01)
    assert fetch.decimated(1) is fetch
    for bad in (0, -2, 2.0, True, "3"):
        with pytest.raises(ValueError, match="decimation factor"):
            fetch.decimated(bad)
        with pytest.raises(ValueError, match="decimation factor"):
            decimate_image(np.zeros((4, 4)), bad)
