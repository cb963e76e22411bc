"""Quality-map sizing: 36 m minimum, 12 m steps, global_pool = cells / 80, 80 × 80 observation."""

import math

import numpy as np
import pytest

from scanbot_perception.config import (
    MAP_SIZE_STEP_M,
    MIN_MAP_SIZE_M,
    OBSERVATION_CELLS,
    QualityMapConfig,
    map_size_for_extent,
)
from scanbot_perception.core.quality_map import OBSTACLE, QualityMap


@pytest.mark.parametrize(
    "offset, margin, size",
    [
        (0.0, 1.0, 36.0),
        (10.0, 1.0, 36.0),
        (17.0, 1.0, 36.0),  # half 18 m covers 17 + 1 exactly
        (17.01, 1.0, 48.0),
        (23.0, 1.0, 48.0),
        (23.5, 1.0, 60.0),
        (38.74, 1.0, 84.0),  # xlarge/100003
        (42.27, 1.0, 96.0),  # xlarge/100008, the farthest generated XL house
        (17.5, 0.0, 36.0),
        (17.5, 0.6, 48.0),
    ],
)
def test_map_size_for_extent(offset, margin, size):
    assert map_size_for_extent(offset, margin) == size


def test_map_size_is_the_smallest_12m_multiple_that_covers():
    for offset in np.linspace(0.0, 80.0, 801):
        s = map_size_for_extent(float(offset))
        assert s >= MIN_MAP_SIZE_M and s % MAP_SIZE_STEP_M == 0
        assert s / 2 >= offset + 1.0 - 1e-9
        assert s == MIN_MAP_SIZE_M or (s - MAP_SIZE_STEP_M) / 2 < offset + 1.0


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, "20"])
def test_map_size_for_extent_rejects_bad_input(bad):
    with pytest.raises(ValueError, match="max_abs_offset_m"):
        map_size_for_extent(bad)
    with pytest.raises(ValueError, match="margin_m"):
        map_size_for_extent(10.0, bad)


@pytest.mark.parametrize("size, pool", [(36.0, 9), (48.0, 12), (60.0, 15), (96.0, 24), (12, 3)])
def test_sized_sets_the_matching_global_pool(size, pool):
    cfg = QualityMapConfig().sized(size)
    assert cfg.map_size_m == size and cfg.global_pool == pool
    assert cfg.map_cells == size / 0.05 and cfg.map_cells % cfg.crop_pool == 0
    assert cfg.observation_cells == OBSERVATION_CELLS
    assert cfg.map_cells // cfg.crop_pool >= OBSERVATION_CELLS  # the crop fits in the map


def test_sized_keeps_the_other_fields_and_the_default_is_unchanged():
    assert QualityMapConfig().sized(36.0) == QualityMapConfig()
    base = QualityMapConfig(min_height_m=0.1, occupied_min_count=3)
    cfg = base.sized(48.0)
    assert (cfg.min_height_m, cfg.occupied_min_count) == (0.1, 3)
    assert cfg.sized(36.0) == base


@pytest.mark.parametrize("bad", [30.0, 40.0, 36.01, 42.0, 0.0, -12.0, math.nan, math.inf])
def test_sized_rejects_sizes_that_are_not_12m_multiples(bad):
    with pytest.raises(ValueError, match="multiple of 12 m"):
        QualityMapConfig().sized(bad)


def test_a_mismatched_global_pool_is_still_rejected():
    with pytest.raises(ValueError, match="global_pool"):
        QualityMapConfig(map_size_m=48.0)  # 960 cells, global_pool 9


def test_observation_stays_80x80_on_a_48m_map():
    cfg = QualityMapConfig().sized(48.0)
    qm = QualityMap(cfg, (5.0, -3.0))
    assert qm.n == 960 and qm.origin_xy_m == (-19.0, -27.0)
    # a wall point near the far (+x, +y) corner and one beside the agent, in the height band
    far = np.array([[28.9, 20.9, 0.5]] * 3)
    near = np.array([[6.0, -3.0, 0.5]] * 3)
    stats = qm.update(np.vstack([far, near]), None, (5.0, -3.0))
    assert stats.in_map == 6 and stats.in_band == 6
    obs = qm.observation()
    c = qm.num_channels
    assert obs.shape == (2 * c, OBSERVATION_CELLS, OBSERVATION_CELLS)
    # global view: the whole 48 m at 0.6 m per cell, the far point in its last cell
    assert obs[OBSTACLE, -1, -1] > 0 and obs[OBSTACLE, -1, -1] == obs[OBSTACLE].max()
    # egocentric crop: 12 m at 0.15 m per cell, the agent at index 40, the near point 1 m ahead
    crop = obs[c + OBSTACLE]
    assert crop[40, 40 + int(1.0 / 0.15)] > 0 and crop.sum() == crop[40, 40 + int(1.0 / 0.15)]


def test_the_quality_map_node_takes_the_size_as_parameters(rclpy_context):
    from rclpy.parameter import Parameter

    from scanbot_perception.quality_map_node import QualityMapNode

    size = [Parameter("map.map_size_m", value=96.0), Parameter("map.global_pool", value=24)]
    node = QualityMapNode(context=rclpy_context, parameter_overrides=size)
    try:
        assert node.map_cfg == QualityMapConfig().sized(96.0)
        assert node.map_cfg.observation_cells == OBSERVATION_CELLS
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match="global_pool"):  # the size without its global_pool
        QualityMapNode(context=rclpy_context, parameter_overrides=size[:1])
