"""Scene file format: round trips, validation, and property tests of the parser."""

import copy
import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scanbot_sim_bridge.core.example_scenes import box_room, two_rooms
from scanbot_sim_bridge.core.scene import FORMAT_VERSION, Scene, generate_scene


def test_generated_scene_round_trips_through_a_file(tmp_path):
    s = generate_scene("small", 4)
    path = s.save(tmp_path / "house.json")
    back = Scene.load(path)
    assert back == s, "a saved and reloaded scene must equal the original"
    assert json.loads(path.read_text())["format_version"] == FORMAT_VERSION


def test_hand_authored_scenes_round_trip():
    for s in (box_room(), two_rooms()):
        assert Scene.from_json(s.to_json()) == s


def test_missing_file_and_bad_json_raise_value_error(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        Scene.load(tmp_path / "nope.json")
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        Scene.load(p)


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d.update(format_version=99), "format_version"),
        (lambda d: d["walls"][0].__setitem__(0, float("nan")), "walls[0][0]"),
        (lambda d: d["walls"][0].__setitem__(3, -100.0), "walls[0]"),
        (lambda d: d["objects"][0].__setitem__("id", 0), "objects[0].id"),
        (lambda d: d["objects"][0].__setitem__("id", 70000), "objects[0].id"),
        (lambda d: d["objects"][0].__setitem__("category", ""), "objects[0].category"),
        (lambda d: d["rooms"].append(dict(d["rooms"][0])), "duplicate"),
        (lambda d: d["doors"][0].__setitem__("rooms", [1, 99]), "doors[0].rooms"),
        (lambda d: d["start"].__setitem__("x_m", 1e6), "start"),
        (lambda d: d.pop("walls"), "walls"),
        (lambda d: d.update(wall_height_m="high"), "wall_height_m"),
    ],
)
def test_invalid_fields_are_named(mutate, field):
    d = two_rooms().to_dict()
    mutate(d)
    with pytest.raises(ValueError) as e:
        Scene.from_dict(d)
    assert field in str(e.value), f"error should name {field!r}: {e.value}"


# ------------------------------------------------------------------ property tests

coord = st.floats(-50, 50, allow_nan=False, allow_infinity=False)
size = st.floats(0.01, 10, allow_nan=False, allow_infinity=False)


@st.composite
def boxes(draw):
    x, y, z = draw(coord), draw(coord), draw(st.floats(0, 3))
    return [x, y, z, x + draw(size), y + draw(size), z + draw(size)]


@st.composite
def scene_dicts(draw):
    n_rooms = draw(st.integers(1, 4))
    rooms = []
    for i in range(n_rooms):
        x, y = draw(coord), draw(coord)
        rooms.append({"id": i + 1, "type": draw(st.sampled_from(["living", "bath", "x"])),
                      "rect_m": [x, y, x + draw(size), y + draw(size)]})  # fmt: skip
    ids = draw(st.lists(st.integers(1, 65535), max_size=6, unique=True))
    objects = [
        {"id": i, "category": draw(st.text(min_size=1, max_size=8).filter(str.strip)),
         "room": draw(st.integers(0, n_rooms)), "boxes_m": draw(st.lists(boxes(), min_size=1, max_size=3))}
        for i in ids
    ]  # fmt: skip
    doors = []
    if n_rooms > 1 and draw(st.booleans()):
        doors.append({"rect_m": [0, 0, 1, 0.1], "height_m": 2.0, "rooms": [1, 2]})
    return {
        "format": "scanbot-scene", "format_version": 1, "split": "custom", "seed": draw(st.integers(-1, 10**6)),
        "generator_version": "hand", "navigable_area_m2": draw(st.none() | st.floats(0, 1e4)),
        "wall_height_m": draw(st.floats(2.0, 3.0)), "bounds_m": [-60, -60, 70, 70],
        "start": {"x_m": draw(coord), "y_m": draw(coord), "yaw_rad": draw(st.floats(-math.pi, math.pi))},
        "rooms": rooms, "doors": doors, "walls": draw(st.lists(boxes(), max_size=5)), "objects": objects,
    }  # fmt: skip


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene_dicts())
def test_valid_files_round_trip(d):
    s = Scene.from_dict(d)
    again = Scene.from_json(s.to_json())
    assert again == s
    assert again.to_dict() == s.to_dict()


def _corruptions():
    junk = st.one_of(
        st.none(), st.booleans(), st.text(max_size=4), st.floats(allow_nan=True),
        st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    )  # fmt: skip
    return st.tuples(st.lists(st.integers(0, 50), min_size=1, max_size=4), junk, st.booleans())


def _corrupt(d, path, junk, delete):
    """Walk a random path into the dict and replace (or delete) what it finds there."""
    node = d
    for k in path[:-1]:
        if isinstance(node, dict) and node:
            node = node[sorted(node)[k % len(node)]]
        elif isinstance(node, list) and node:
            node = node[k % len(node)]
        else:
            break
    k = path[-1]
    if isinstance(node, dict) and node:
        key = sorted(node)[k % len(node)]
        if delete:
            del node[key]
        else:
            node[key] = junk
    elif isinstance(node, list) and node:
        node[k % len(node)] = junk


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene_dicts(), _corruptions())
def test_corrupted_files_raise_value_error_or_parse(d, corruption):
    d = copy.deepcopy(d)
    _corrupt(d, *corruption)
    try:
        s = Scene.from_dict(d)
    except ValueError:
        return
    # whatever survives validation must be a consistent scene that round-trips
    assert Scene.from_json(s.to_json()) == s
    for o in s.objects:
        assert 1 <= o.id <= 65535 and o.boxes_m
        for b in o.boxes_m:
            assert all(math.isfinite(v) for v in b) and b[0] < b[3] and b[1] < b[4] and b[2] < b[5]


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=200))
def test_arbitrary_text_raises_value_error(text):
    with pytest.raises(ValueError):
        Scene.from_json(text)


def test_shipped_example_scene_loads_and_is_reachable():
    from importlib.resources import files

    from scanbot_sim_bridge.core import ground_truth as gt

    s = Scene.load(files("scanbot_sim_bridge") / "example_scene.json")
    assert {o.category for o in s.objects} == {"bed", "table", "shelf"}
    assert gt.unreachable_rooms(s, 0.3) == []
