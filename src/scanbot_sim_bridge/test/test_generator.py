"""Procedural houses: split ranges, reachability, determinism, and how things are placed."""

from collections import Counter

import numpy as np
import pytest

from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.generator import CATEGORIES, GENERATOR_VERSION, ROBOT_RADIUS_M
from scanbot_sim_bridge.core.scene import SPLITS, canonical_split, generate_scene

SEEDS = range(20)


@pytest.fixture(scope="module")
def scenes():
    return {split: [generate_scene(split, s) for s in SEEDS] for split in SPLITS}


@pytest.mark.parametrize("split", list(SPLITS))
def test_every_seed_gives_an_area_in_the_split_range(scenes, split):
    lo, hi = SPLITS[split]
    for seed, s in zip(SEEDS, scenes[split]):
        measured = gt.navigable_area_m2(s)
        assert lo <= measured <= hi, f"{split} seed {seed}: {measured:.1f} m² not in {lo}..{hi}"
        assert measured == pytest.approx(s.navigable_area_m2)
        assert s.split == split and s.seed == seed and s.generator_version == GENERATOR_VERSION


@pytest.mark.parametrize("split", list(SPLITS))
def test_every_room_is_reachable_from_the_start(scenes, split):
    for seed, s in zip(SEEDS, scenes[split]):
        missing = gt.unreachable_rooms(s, ROBOT_RADIUS_M)
        assert not missing, f"{split} seed {seed}: rooms {missing} unreachable for r = 0.3 m"
        assert gt.is_navigable(s, s.start.x_m, s.start.y_m, ROBOT_RADIUS_M)


def test_same_seed_same_scene_and_different_seeds_differ():
    a, b = generate_scene("medium", 7), generate_scene("medium", 7)
    assert a.to_json() == b.to_json()
    assert generate_scene("medium", 8).to_json() != a.to_json()


def test_split_names_and_bad_arguments():
    assert canonical_split("extra_large") == "xlarge"
    with pytest.raises(ValueError, match="split"):
        generate_scene("huge", 0)
    with pytest.raises(ValueError, match="seed"):
        generate_scene("small", -1)


def test_architecture_numbers(scenes):
    for split in ("small", "large"):
        for s in scenes[split][:10]:
            assert 2.5 <= s.wall_height_m <= 3.0
            for d in s.doors:
                assert 0.9 <= d.width_m <= 1.2 + 1e-9, f"door width {d.width_m}"
            assert len(s.rooms) == 1 or len(s.doors) >= len(s.rooms) - 1


def test_categories_and_placement(scenes):
    cats = Counter(o.category for split in SPLITS for s in scenes[split][:5] for o in s.objects)
    assert len(cats) >= 12, f"only {len(cats)} categories: {cats}"
    assert set(cats) <= set(CATEGORIES)
    s = scenes["large"][0]
    rooms = {r.id: r for r in s.rooms}
    for o in s.objects:
        b = o.bounds()
        x0, y0, x1, y1 = rooms[o.room].rect_m
        assert x0 - 1e-6 <= b[0] and b[3] <= x1 + 1e-6 and y0 - 1e-6 <= b[1] and b[4] <= y1 + 1e-6
    heights = [o.bounds()[5] for o in s.objects]
    assert min(heights) < 0.8 and max(heights) > 1.7, "objects of several heights"
    # most objects stand against a wall (within 2 cm of their room's wall face)
    near_wall = 0
    for o in s.objects:
        b, r = o.bounds(), rooms[o.room].rect_m
        gap = min(b[0] - r[0], b[1] - r[1], r[2] - b[3], r[3] - b[4])
        near_wall += gap < 0.02
    assert near_wall > 0.6 * len(s.objects)


def test_chairs_stand_around_tables():
    found = 0
    for seed in range(6):
        s = generate_scene("medium", seed)
        tables = [o.bounds() for o in s.objects if o.category == "table"]
        for o in s.objects:
            if o.category != "chair":
                continue
            c = o.bounds()
            for t in tables:
                dx = max(t[0] - c[3], c[0] - t[3], 0)
                dy = max(t[1] - c[4], c[1] - t[4], 0)
                if np.hypot(dx, dy) < 0.15:
                    found += 1
    assert found >= 4, f"only {found} chairs next to a table in 6 medium houses"


def test_solid_boxes_do_not_overlap():
    s = generate_scene("medium", 3)
    b = s.solid_boxes()
    lo, hi = b[:, None, :3], b[:, None, 3:]
    inter = np.minimum(hi, b[None, :, 3:]) - np.maximum(lo, b[None, :, :3])
    vol = np.where((inter > 1e-6).all(-1), inter.prod(-1), 0.0)
    np.fill_diagonal(vol, 0.0)
    i, j = np.unravel_index(np.argmax(vol), vol.shape)
    assert vol.max() < 1e-9, f"boxes {i} and {j} overlap: {b[i]} {b[j]}"
