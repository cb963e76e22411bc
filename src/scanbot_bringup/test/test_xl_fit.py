"""The quality map sized for the scene covers the largest generated extra-large houses."""

from types import SimpleNamespace

import numpy as np
import pytest

from scanbot_bringup.core.fusion import Fusion, map_size_for_scene, scene_extent_m
from scanbot_common.core.grid import FREE, OCCUPIED
from scanbot_perception.config import QualityMapConfig
from scanbot_perception.core.quality_map import QualityMap
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.scene import generate_scene

XL_SEEDS = range(100000, 100010)


@pytest.fixture(scope="module")
def farthest():
    """The generated XL house (seeds 100000–100009) reaching farthest from its start."""
    scenes = [generate_scene("xlarge", s) for s in XL_SEEDS]
    return max(scenes, key=scene_extent_m)


def _scene(bounds, start):
    return SimpleNamespace(bounds_m=bounds, start=SimpleNamespace(x_m=start[0], y_m=start[1]))


def test_map_size_for_scene_from_bounds_relative_to_start():
    assert map_size_for_scene(_scene((0.0, 0.0, 10.0, 8.0), (5.0, 4.0))) == 36.0
    # xlarge/100003's reach: x −2.08 … 38.74 from the start
    assert map_size_for_scene(_scene((-0.1, -0.1, 40.72, 28.26), (1.98, 10.18))) == 84.0
    # the far side counts whichever it is (−x here)
    assert map_size_for_scene(_scene((-30.0, 0.0, 1.0, 2.0), (0.0, 1.0))) == 72.0
    assert map_size_for_scene(_scene((-30.0, 0.0, 1.0, 2.0), (0.0, 1.0)), margin_m=0.0) == 60.0


def test_every_gt_free_cell_lies_in_the_sized_map(farthest):
    size = map_size_for_scene(farthest)
    # xlarge/100008 today: 42.27 m from its start (x 6.83 of −0.1 … 49.09) → 96 m
    assert scene_extent_m(farthest) > 18.0 and 36.0 < size <= 96.0
    st = farthest.start
    qm = QualityMap(QualityMapConfig().sized(size), (st.x_m, st.y_m))
    free = gt.free_space_grid(farthest)
    xy = free.cell_to_world(np.argwhere(free.data == FREE))
    assert len(xy) > 100_000
    half = free.resolution_m / 2  # the whole GT cell, not just its centre
    for dx, dy in ((-half, -half), (half, half)):
        _, _, inside = qm.world_to_cell(xy + (dx, dy))
        assert inside.all()
    grid = qm.occupancy()
    assert grid.data.shape == (round(size / 0.05),) * 2
    # the default 36 m map does not: the reason for sizing
    _, _, inside36 = QualityMap(QualityMapConfig(), (st.x_m, st.y_m)).world_to_cell(xy)
    assert not inside36.all()


def test_a_cloud_at_the_far_corner_is_kept(farthest):
    st = farthest.start
    x0, y0, x1, y1 = farthest.bounds_m
    # the bounds corner farthest from the start, just inside the house
    cx = x0 + 0.2 if st.x_m - x0 > x1 - st.x_m else x1 - 0.2
    cy = y0 + 0.2 if st.y_m - y0 > y1 - st.y_m else y1 - 0.2
    rng = np.random.default_rng(0)
    pts = np.column_stack([
        cx + rng.uniform(-0.02, 0.02, 50), cy + rng.uniform(-0.02, 0.02, 50),
        rng.uniform(0.3, 1.0, 50),
    ])  # fmt: skip
    fusion_cfg = QualityMapConfig().sized(map_size_for_scene(farthest))
    qm = QualityMap(fusion_cfg, (st.x_m, st.y_m))
    stats = qm.update(pts, None, (cx - 1.0, cy))
    assert stats.points == stats.in_map == stats.in_band == 50
    grid = qm.occupancy()
    r, c = grid.world_to_cell([[cx, cy]])[0]
    assert grid.data[r, c] == OCCUPIED
    dropped = QualityMap(QualityMapConfig(), (st.x_m, st.y_m)).update(pts, None, (cx, cy))
    assert dropped.in_map == 0


def test_fusion_sizes_its_quality_map():
    T = np.eye(4)
    small = Fusion("gt", T, (1.0, 2.0), {}, tsdf_block_count=100)
    assert small.qmap.cfg == QualityMapConfig() and small.qmap.n == 720
    big = Fusion("gt", T, (1.0, 2.0), {}, tsdf_block_count=100, map_size_m=96.0)
    assert big.qmap.n == 1920 and big.qmap.cfg.global_pool == 24
    assert big.qmap.origin_xy_m == (-47.0, -46.0)
    with pytest.raises(ValueError, match="multiple of 12 m"):
        Fusion("gt", T, (0.0, 0.0), {}, tsdf_block_count=100, map_size_m=50.0)


def test_the_scan_graph_gets_the_scene_map_size(farthest):
    from scanbot_bringup.graph import find_pkg_share, load_graph
    from scanbot_bringup.scan import _map_args

    cfg = QualityMapConfig().sized(map_size_for_scene(farthest))
    args = _map_args(farthest.split, farthest.seed)
    assert args == {"map_size_m": f"{cfg.map_size_m:.1f}", "map_global_pool": str(cfg.global_pool)}
    assert cfg.map_size_m > 36.0
    assert _map_args("small", 100000) == {"map_size_m": "36.0", "map_global_pool": "9"}
    launch = find_pkg_share("scanbot_bringup") / "launch" / "sim.launch.yaml"
    want_xl = (args["map_size_m"], args["map_global_pool"])
    for overrides, want in ((args, want_xl), ({}, ("36.0", "9"))):
        g = load_graph(launch, overrides)
        params = dict(next(n for n in g.nodes if n.name == "quality_map").params)
        assert (params["map.map_size_m"], params["map.global_pool"]) == want
