"""The 2D quality map against hand-computed cases, and incremental update == batch rebuild."""

import math
from dataclasses import replace

import numpy as np
import pytest

from scanbot_perception.config import QualityMapConfig
from scanbot_perception.core import quality_map as qmap
from scanbot_perception.core.quality_map import QualityMap, direction_bin, quality_score

CFG = QualityMapConfig()
# a 6 m map keeps the tests small; 120 cells, pools 3 (40) and 3 → obs 40
SMALL = QualityMapConfig(map_size_m=6.0, crop_pool=3, global_pool=3, trajectory_step_m=0.0)


def test_default_sizes_match_the_reference_geometry():
    assert CFG.map_cells == 720
    assert CFG.max_quality_distance_m == 1.5
    assert CFG.observation_cells == 80
    names = qmap.channel_names(CFG)
    assert names[:2] == ("obstacle", "exploration") and names[-1] == "trajectory"
    assert len(names) == 21


@pytest.mark.parametrize(
    "d, expected",
    [(1.5, 1.0), (0.75, 0.5), (2.25, 0.5), (0.0, 0.0), (3.0, 0.0), (4.2, 0.0), (1.2, 0.8)],
)
def test_quality_score_continuous(d, expected):
    assert quality_score(np.array([d]), CFG)[0] == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize(
    "offset, expected",
    # reference table: |d−1.5| in [0,0.3) → 1.0, [0.3,0.6) → 0.8, ..., [1.2,1.5) → 0.2, 1.5 → 0
    [(0.0, 1.0), (0.29, 1.0), (0.3, 0.8), (0.59, 0.8), (0.6, 0.6), (0.95, 0.4), (1.3, 0.2),
     (1.5, 0.0), (1.7, 0.0)],
)  # fmt: skip
def test_quality_score_reference_quantisation(offset, expected):
    cfg = QualityMapConfig(quality_levels=5)
    assert quality_score(np.array([1.5 + offset]), cfg)[0] == pytest.approx(expected, abs=1e-6)
    assert quality_score(np.array([1.5 - offset]), cfg)[0] == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize(
    "d_row, d_col, expected",
    [
        (0, 1, 0),  # point → agent towards +x (agent east of the point)
        (1, 1, 1),  # 45°
        (1, 0, 2),  # +y
        (0, -1, 4),  # −x
        (-1, 0, 6),  # −y
        (-1, 1, 7),  # −45°
        (math.tan(math.radians(22.4)), 1, 0),
        (math.tan(math.radians(22.6)), 1, 1),
        (-math.tan(math.radians(22.4)), 1, 0),
        (-math.tan(math.radians(22.6)), 1, 7),
    ],
)
def test_direction_bins(d_row, d_col, expected):
    assert direction_bin(np.array([d_row]), np.array([d_col]), 8)[0] == expected


def test_one_point_hand_computed():
    m = QualityMap(CFG)
    m.set_categories({3: "chair", 4: "wall"})
    # agent at the origin → cell (360, 360); a chair point 1.52 m east → cell (360, 390):
    # planar distance 30 cells = 1.5 m → q = 1, direction point→agent = −x → bin 4
    m.update(np.array([[1.52, 0.01, 0.5]]), np.array([3]), (0.0, 0.0))
    raw = m.raw()
    idx = {n: i for i, n in enumerate(m.names)}
    assert raw[idx["exploration"], 360, 390] == 1
    assert raw[idx["obstacle"], 360, 390] == 1
    assert raw[idx["semantic_chair"], 360, 390] == 1
    assert raw[idx["quality_4"], 360, 390] == pytest.approx(1.0)
    assert raw[idx["trajectory"], 360, 360] == 1
    others = [i for i in range(m.num_channels - 1)]
    nonzero = {(c, r, k) for c, r, k in zip(*np.nonzero(raw[others]), strict=True)}
    expected = {(idx[n], 360, 390) for n in ("exploration", "obstacle", "semantic_chair")}
    assert nonzero == expected | {(idx["quality_4"], 360, 390)}


def test_band_structure_and_unknown_categories():
    m = QualityMap(CFG)
    m.set_categories({3: "chair", 4: "wall"})
    pts = np.array(
        [
            [0.5, 1.0, 0.1],  # below the band: exploration only
            [1.0, 1.0, 0.5],  # wall: obstacle, no semantic, no quality
            [1.5, 1.0, 0.5],  # id 9 not in the table → others, with quality
            [2.0, 1.0, 1.40],  # above both bands (1.25, obstacles 1.35): exploration only
            [2.5, 1.0, 0.5],  # id 0: obstacle only
        ]
    )
    m.update(pts, np.array([3, 4, 9, 3, 0]), (0.0, 1.0))
    raw = m.raw()
    idx = {n: i for i, n in enumerate(m.names)}
    r = 380  # y = 1.0 → (1.0 + 18) / 0.05
    cols = [370, 380, 390, 400, 410]
    assert all(raw[idx["exploration"], r, c] == 1 for c in cols)
    assert [raw[idx["obstacle"], r, c] for c in cols] == [0, 1, 1, 0, 1]
    assert raw[idx["semantic_others"], r, 390] == 1
    assert raw[2:10, r, 390].max() == pytest.approx(float(quality_score(np.array([1.5]), CFG)[0]))
    for c in (370, 380, 400, 410):
        assert raw[2:20, r, c].max() == 0, f"column {c}: no semantic/quality expected"


def test_points_outside_the_map_are_dropped_not_clamped():
    m = QualityMap(CFG)
    pts = np.array([[18.5, 0.0, 0.5], [-30.0, 2.0, 0.5], [0.0, 18.0, 0.5], [17.99, 0.0, 0.5]])
    st = m.update(pts, np.array([1, 1, 1, 1]), (0.0, 0.0))
    assert st.in_map == 1
    raw = m.raw()
    border = np.concatenate(
        [raw[:-1, 0, :].ravel(), raw[:-1, -1, :-1].ravel(), raw[:-1, :, 0].ravel()]
    )
    assert border.max() == 0
    assert raw[1, 360, 719] == 1  # 17.99 m is inside: last column


def test_max_semantics_within_and_over_time():
    m = QualityMap(CFG)
    cell = np.array([[1.51, 0.01, 0.5]])
    m.update(np.repeat(cell, 7, axis=0), np.ones(7), (0.0, 0.0))  # 7 points: count 7, q = 1
    m.update(cell, np.ones(1), (0.0, 0.0))  # a later frame with 1 point: count stays 7
    assert m.raw()[0, 360, 390] == 7
    # seen from 0.5 m (q = 1/3) later: the best quality stays
    m.update(cell, np.ones(1), (1.0, 0.0))
    assert m.raw()[2 + 4, 360, 390] == pytest.approx(1.0)
    # from the other side at the best distance: a second direction channel fills
    m.update(cell, np.ones(1), (3.0, 0.0))
    assert m.raw()[2 + 0, 360, 390] == pytest.approx(1.0)
    # normalised obstacle: min(1, (7/10)²)
    assert m.channels()[0, 360, 390] == pytest.approx(0.49)


def test_trajectory_decays_linearly_over_primitive_steps():
    m = QualityMap(CFG)
    m.update(np.zeros((0, 3)), None, (0.0, 0.0), 0.0)
    for _ in range(10):  # 1 m of travel = 2 steps of 0.5 m; standing still adds nothing
        m.update(np.zeros((0, 3)), None, (1.0, 0.0), 0.0)
    traj = m.raw()[-1]
    assert traj[360, 360] == pytest.approx(1 - 2 / 200)
    assert traj[360, 380] == 1.0
    m.update(np.zeros((0, 3)), None, (1.0, 0.0), math.pi / 2)  # 90° = 4.5 steps of 20°
    assert m.raw()[-1][360, 360] == pytest.approx(1 - 6.5 / 200)
    m.update(np.zeros((0, 3)), None, (1.0, 0.0), -math.pi)  # the short way: 90° again
    assert m.clock == pytest.approx(11.0)
    for k in range(1, 101):  # walk 100 m away and back: long forgotten
        m.update(np.zeros((0, 3)), None, (1.0 + (k % 2), 0.0), -math.pi)
    assert m.raw()[-1][360, 360] == 0.0


def test_trajectory_clock_of_frames_when_step_is_zero():
    m = QualityMap(QualityMapConfig(trajectory_step_m=0.0))
    m.update(np.zeros((0, 3)), None, (0.0, 0.0))
    for _ in range(10):  # every frame is a step, moving or not
        m.update(np.zeros((0, 3)), None, (1.0, 0.0))
    assert m.raw()[-1][360, 360] == pytest.approx(1 - 10 / 200)


def _batch(cfg, frames, categories):
    """Straightforward per-point rebuild of the whole map from all frames (the test oracle)."""
    m = QualityMap(cfg)  # for geometry and channel indices only
    m.set_categories(categories)
    n, c = cfg.map_cells, m.num_channels
    out = np.zeros((c, n, n), np.float64)
    last = {}
    for t, (pts, inst, agent) in enumerate(frames, start=1):
        ar = math.floor((agent[1] - m.origin_xy_m[1]) / cfg.cell_size_m)
        ac = math.floor((agent[0] - m.origin_xy_m[0]) / cfg.cell_size_m)
        if 0 <= ar < n and 0 <= ac < n:
            last[(ar, ac)] = t
        counts = {}
        for p, i in zip(pts, inst, strict=True):
            r = math.floor((p[1] - m.origin_xy_m[1]) / cfg.cell_size_m)
            k = math.floor((p[0] - m.origin_xy_m[0]) / cfg.cell_size_m)
            if not (0 <= r < n and 0 <= k < n):
                continue
            out[1, r, k] = 1
            if cfg.min_height_m < p[2] < cfg.obstacle_max_height_m:
                counts[(r, k)] = counts.get((r, k), 0) + 1
            if not cfg.min_height_m < p[2] < cfg.max_height_m:
                continue
            name = categories.get(int(i)) if i > 0 else None
            if i <= 0 or name in cfg.structural_categories:
                continue
            ch = m.semantic0 + cfg.categories.index(name) if name in cfg.categories else m.others
            out[ch, r, k] = 1
            dr, dc = ar - r, ac - k
            d_max = cfg.max_quality_distance_m
            q = (d_max - abs(math.hypot(dr, dc) * cfg.cell_size_m - cfg.best_distance_m)) / d_max
            ang = math.atan2(dr, dc) + math.pi / cfg.num_direction_bins
            b = int((ang % (2 * math.pi)) // (2 * math.pi / cfg.num_direction_bins))
            out[2 + b, r, k] = max(out[2 + b, r, k], q)
        for (r, k), cnt in counts.items():
            out[0, r, k] = max(out[0, r, k], cnt)
    for (r, k), t in last.items():
        out[-1, r, k] = max(0.0, 1 - (len(frames) - t) / cfg.trajectory_length_steps)
    return out


def _random_frames(cfg, count, seed):
    rng = np.random.default_rng(seed)
    frames = []
    half = cfg.map_size_m / 2
    for _ in range(count):
        agent = rng.uniform(-half + 0.5, half - 0.5, 2)
        pts = np.column_stack(
            [agent + rng.normal(0, 1.5, (300, 2)), rng.uniform(-0.2, 2.0, 300)]
        )  # some fall outside the map
        inst = rng.integers(0, 7, 300)
        frames.append((pts, inst, tuple(agent)))
    return frames


def test_incremental_update_equals_batch_rebuild():
    cats = {1: "chair", 2: "table", 3: "wall", 4: "sofa", 5: "lamp"}  # 6: not in the table
    frames = _random_frames(SMALL, 30, seed=7)
    m = QualityMap(SMALL)
    m.set_categories(cats)
    for pts, inst, agent in frames:
        m.update(pts, inst, agent)
    np.testing.assert_allclose(m.raw(), _batch(SMALL, frames, cats), atol=1e-5)


def test_read_outs_of_a_map_touched_in_one_corner_equal_the_whole_map_computation():
    """The read-outs compute only inside the touched extent: equal to computing every cell,
    before and after a round trip through the state, and the empty map reads all zero."""
    cfg = QualityMapConfig(map_size_m=13.5, crop_pool=3, global_pool=9)
    m = QualityMap(cfg, (0.0, 0.0))
    assert not m.to_uint8().any() and not m.channels().any() and not m.raw()[:-1].any()
    m.set_categories({1: "chair", 2: "table"})
    rng = np.random.default_rng(3)
    for i in range(8):  # frames near (−4, 3): a few metres of the 12 m map
        agent = (-4.0 + 0.3 * i, 3.0 - 0.2 * i)
        pts = np.column_stack([agent + rng.normal(0, 0.8, (200, 2)), rng.uniform(0, 1.5, 200)])
        m.update(pts, rng.integers(0, 3, 200), agent, 0.4 * i)
    full = m._normalised(m.layers, m.last_visit)
    assert m._extent is not None and (m._extent[1] - m._extent[0]) < m.n // 2
    np.testing.assert_array_equal(m.channels(), full)
    np.testing.assert_array_equal(m.to_uint8(), np.rint(full * 255.0).astype(np.uint8))
    raw = np.concatenate([m.layers, m._trajectory(m.last_visit)[None]])
    np.testing.assert_array_equal(m.raw(), raw)
    back = QualityMap.from_state(cfg, {k: np.array(v) for k, v in m.state().items()})
    assert back._extent == m._extent
    np.testing.assert_array_equal(back.to_uint8(), m.to_uint8())


def _max_pool(a, k):
    c, h, w = a.shape
    return a.reshape(c, h // k, k, w // k, k).max(axis=(2, 4))


def test_pooled_maps_equal_pooling_the_full_map():
    cfg = QualityMapConfig(map_size_m=9.0, crop_pool=3, global_pool=9)  # 180 cells
    m = QualityMap(cfg)
    for pts, inst, agent in _random_frames(cfg, 20, seed=3):
        m.update(pts, inst, agent)
    full = m.channels()
    for k in (3, 9):
        np.testing.assert_allclose(m.pooled(k), _max_pool(full, k), atol=1e-6)


def test_observation_shape_and_crop_alignment():
    cfg = QualityMapConfig(map_size_m=9.0, crop_pool=3, global_pool=9)  # obs 20 × 20
    s = cfg.observation_cells
    m = QualityMap(cfg)
    # agent at (0.1, 0.1) → cell (92, 92) → pooled-3 cell (30, 30); a point 0.6 m east and
    # 0.3 m north → cell (98, 104) → pooled (32, 34): crop index (s/2 + 2, s/2 + 4)
    m.update(np.array([[0.7, 0.4, 0.05]]), np.array([0]), (0.1, 0.1))
    obs = m.observation()
    c = m.num_channels
    assert obs.shape == (2 * c, s, s) and obs.dtype == np.float32
    crop_expl = obs[c + 1]
    assert crop_expl[s // 2 + 2, s // 2 + 4] == 1 and crop_expl.sum() == 1
    assert obs[2 * c - 1, s // 2, s // 2] == 1  # trajectory at the crop centre
    assert obs[1, 98 // 9, 104 // 9] == 1 and obs[1].sum() == 1  # global pooled
    np.testing.assert_array_equal(obs[:c], m.pooled(9))


def test_crop_is_zero_padded_at_the_map_edge():
    cfg = QualityMapConfig(map_size_m=9.0, crop_pool=3, global_pool=9)
    s = cfg.observation_cells
    m = QualityMap(cfg)
    # agent in the far corner (row 179, col 179 → pooled 59): the crop's bottom-right is outside
    m.update(np.array([[4.45, 4.45, 0.05]]), None, (4.45, 4.45))
    crop = m.observation()[m.num_channels :]
    assert crop[1, s // 2, s // 2] == 1
    assert crop[:, s // 2 + 1 :, :].max() == 0 and crop[:, :, s // 2 + 1 :].max() == 0
    # and an agent outside the map still gets a (mostly empty) crop of the right size
    assert m.observation((30.0, 30.0)).shape == (2 * m.num_channels, s, s)


def test_occupancy_and_uint8_export():
    m = QualityMap(SMALL)
    pts = np.array([[0.5, 0.0, 0.5], [0.5, 0.0, 0.6], [1.0, 0.0, 0.0], [1.5, 0.0, 0.5]])
    m.update(pts, None, (0.0, 0.0))
    grid = m.occupancy()
    r = 60
    assert grid.data[r, 70] == 100  # two band points
    assert grid.data[r, 80] == 0  # floor: explored, free
    assert grid.data[r, 90] == 0  # one band point: below occupied_min_count
    assert grid.data[0, 0] == -1
    u8 = m.to_uint8()
    assert u8.dtype == np.uint8 and u8.shape == (m.num_channels, 120, 120)
    assert u8[1, r, 80] == 255


def test_project_depth_keeps_the_optical_axis_limit():
    from scanbot_common.core.camera import CameraIntrinsics

    intr = CameraIntrinsics.from_fov(8, 6, 90.0)
    depth = np.full((6, 8), 2.0, np.float32)
    depth[0, 0], depth[0, 1], depth[0, 2] = 3.5, 0.05, np.nan
    pts, inst = qmap.project_depth(depth, intr, np.eye(4), CFG, np.ones((6, 8), np.int32))
    assert len(pts) == 6 * 8 - 3 and (inst == 1).all()
    np.testing.assert_allclose(pts[:, 2], 2.0)


def test_render_png(tmp_path):
    from PIL import Image

    from scanbot_perception.core.render import render_png

    m = QualityMap(SMALL)
    for pts, inst, agent in _random_frames(SMALL, 3, seed=1):
        m.update(pts, inst, agent)
    path = render_png(m.channels(), m.names, tmp_path / "q.png")
    img = Image.open(path)
    assert img.size[0] > 120 and img.size[1] > 120
    assert np.asarray(img).std() > 0


def test_render_png_crops_to_the_known_area_with_a_scale_bar(tmp_path):
    """A 2 × 1 m explored patch of a 36 m map fills the tile (it did not: a speck before)."""
    from PIL import Image

    from scanbot_perception.core.render import known_bbox, render_png

    names = ("obstacle", "exploration", "quality_0", "trajectory")
    ch = np.zeros((4, 720, 720), np.float32)  # 36 m at 5 cm
    ch[1, 400:420, 300:340] = 1.0  # explored: rows 400–419, cols 300–339
    ch[0, 400, 300:340] = 1.0
    ch[2, 405:410, 310:320] = 0.7
    assert known_bbox(ch, names) == (400, 420, 300, 340)
    assert known_bbox(ch, names, margin=20) == (380, 440, 280, 360)
    assert known_bbox(np.zeros_like(ch), names) is None
    full = np.asarray(Image.open(render_png(ch, names, tmp_path / "full.png")))
    crop = np.asarray(Image.open(render_png(ch, names, tmp_path / "crop.png", cell_m=0.05)))
    tile = (slice(14, 14 + 160), slice(0, 160))  # the overview tile of the cropped sheet
    explored_share = (crop[tile].max(axis=2) > 0).mean()
    assert explored_share > 0.3, explored_share  # the patch fills the tile, not a speck
    full_tile = full[14 : 14 + 240, 0:240]
    assert (full_tile.max(axis=2) > 0).mean() < 0.01
    yellow = (crop[..., 0] > 200) & (crop[..., 1] > 200) & (crop[..., 2] < 80)
    assert yellow.sum() > 20, "the scale bar"
    with pytest.raises(ValueError, match="cell_m"):
        render_png(ch, names, tmp_path / "bad.png", cell_m=0.0)


def test_observation_rebuilt_from_the_published_map_equals_the_maps_own():
    from scanbot_perception.core.quality_map import observation_from_channels

    cfg = QualityMapConfig(map_size_m=9.0, crop_pool=3, global_pool=9)  # obs 20 × 20
    m = QualityMap(cfg)
    m.set_categories({1: "chair", 2: "table", 3: "wall"})
    for pts, inst, agent in _random_frames(cfg, 25, seed=3):
        m.update(pts, inst, agent, float(agent[0]))
    for agent_xy in ((0.0, 0.0), (4.2, -3.9), (-4.4, 4.4)):  # centre and near the edges
        r, c, _ = m.world_to_cell(np.array(agent_xy))
        own = m.observation(agent_xy)
        rebuilt = observation_from_channels(m.to_uint8(), (int(r[0]), int(c[0])), 3, 9, 20)
        np.testing.assert_allclose(rebuilt, own, atol=0.5 / 255 + 1e-6)
        exact = observation_from_channels(m.channels(), (int(r[0]), int(c[0])), 3, 9, 20)
        np.testing.assert_allclose(exact, own, atol=1e-6)
    with pytest.raises(ValueError, match="do not fit"):
        observation_from_channels(m.to_uint8(), (0, 0), 3, 9, 21)


def test_state_round_trip_gives_the_same_map_and_observations():
    """A checkpoint's arrays rebuild the map exactly, pooled maps and trajectory clock too."""
    cfg = QualityMapConfig(map_size_m=9.0, crop_pool=3, global_pool=9)
    m = QualityMap(cfg, (0.3, -0.2))
    m.set_categories({1: "chair", 2: "table"})
    for pts, inst, agent in _random_frames(cfg, 12, seed=5):
        m.update(pts, inst, agent, float(agent[0]))
    back = QualityMap.from_state(cfg, {k: np.array(v) for k, v in m.state().items()})
    back.set_categories({1: "chair", 2: "table"})
    np.testing.assert_array_equal(back.raw(), m.raw())
    for k in m.pools:
        np.testing.assert_array_equal(back.pooled(k), m.pooled(k))
    assert (back.updates, back.clock, back.origin_xy_m) == (m.updates, m.clock, m.origin_xy_m)
    np.testing.assert_array_equal(back.observation(), m.observation())
    # the next frame lands the same on both
    pts, inst, agent = _random_frames(cfg, 1, seed=9)[0]
    m.update(pts, inst, agent, 0.1)
    back.update(pts, inst, agent, 0.1)
    np.testing.assert_array_equal(back.raw(), m.raw())
    other = QualityMapConfig(map_size_m=9.0, crop_pool=3, global_pool=9, max_height_m=1.4)
    with pytest.raises(ValueError, match="another QualityMapConfig"):
        QualityMap.from_state(other, m.state())


def _frame(m, pts, agent=(0.0, 0.0)):
    m.update(np.asarray(pts, float), None, agent)


def test_occupancy_clearing_frees_a_cell_that_later_frames_see_as_floor():
    """A cell hit once (a misaligned or noisy frame), then seen as floor with no band point in
    3 frames: free again; the obstacle channel (the policies' input) keeps its count."""
    m = QualityMap(SMALL)
    r, c = 60, 70  # (0.5, 0.0)
    _frame(m, [[0.52, 0.02, 0.5], [0.53, 0.03, 0.6]])
    assert m.occupancy().data[r, c] == 100
    for k in range(3):
        _frame(m, [[0.52, 0.02, 0.01 * k]])
        assert m.occupancy().data[r, c] == (100 if k < 2 else 0), k
    assert m.layers[qmap.OBSTACLE, r, c] == 2 and m.cleared()[r, c]
    assert (m.hit_frames[r, c], m.clear_frames[r, c]) == (1, 3)


def test_occupancy_clearing_keeps_a_table_and_a_wall_seen_more_often():
    """Floor and band points in the same cell of one frame (a table top over the floor seen
    under it) never clear it; a wall hit in 4 frames needs more than 8 clearing frames."""
    m = QualityMap(SMALL)
    table, wall = (60, 70), (60, 90)  # (0.5, 0.0), (1.5, 0.0)
    for _ in range(10):
        _frame(m, [[0.52, 0.02, 0.75], [0.53, 0.03, 0.74], [0.52, 0.04, 0.0]])
    for _ in range(4):
        _frame(m, [[1.52, 0.02, 0.5], [1.53, 0.03, 0.6]])
    for _ in range(8):
        _frame(m, [[1.52, 0.02, 0.0]])
    occ = m.occupancy().data
    assert occ[table] == 100 and m.clear_frames[table] == 0
    assert occ[wall] == 100 and m.clear_frames[wall] == 8
    _frame(m, [[1.52, 0.02, 0.0]])
    assert m.occupancy().data[wall] == 0


def test_occupancy_clearing_off_and_in_the_checkpoint():
    off = QualityMap(replace(SMALL, clear_min_frames=0))
    on = QualityMap(SMALL)
    for m in (off, on):
        _frame(m, [[0.52, 0.02, 0.5], [0.53, 0.03, 0.6]])
        for _ in range(5):
            _frame(m, [[0.52, 0.02, 0.0]])
    assert off.occupancy().data[60, 70] == 100 and off.clear_frames.sum() == 0
    assert on.occupancy().data[60, 70] == 0
    back = QualityMap.from_state(SMALL, on.state())
    np.testing.assert_array_equal(back.occupancy().data, on.occupancy().data)
    old = {k: v for k, v in on.state().items() if k not in ("hit_frames", "clear_frames")}
    assert QualityMap.from_state(SMALL, old).occupancy().data[60, 70] == 100  # no evidence
    with pytest.raises(ValueError, match="clear_floor_max_height_m"):
        QualityMapConfig(clear_floor_max_height_m=0.3)
    with pytest.raises(ValueError, match="clear_ratio"):
        QualityMapConfig(clear_ratio=-1.0)
