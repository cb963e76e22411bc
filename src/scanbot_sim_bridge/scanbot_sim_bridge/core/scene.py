"""The scene model: a single-floor house as axis-aligned boxes, with a JSON file format.

Everything solid in a scene is a union of axis-aligned boxes ``[x0, y0, z0, x1, y1, z1]`` in
metres in the ``map`` frame (z up, floor at z = 0): wall pieces (door gaps and lintels already
cut) and object parts. Objects are instances (id ≥ 1, the value in the instance image) with a
category. The floor (z = 0) and the ceiling (z = ``wall_height_m``) are implicit planes.

API used by the other packages::

    scene = generate_scene("small", seed=3)      # seeded, versioned, area in the split's range
    scene.save("house.json"); scene = Scene.load("house.json")
    scene.solid_boxes()  -> (N, 6) float64, scene.solid_instance_ids() -> (N,) int32 (0 = wall)

The file format (``format: scanbot-scene``, ``format_version: 1``) is documented in docs/sim.md;
:meth:`Scene.from_dict` validates every field and raises ValueError naming the one at fault.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FORMAT_NAME = "scanbot-scene"
FORMAT_VERSION = 1
#: Largest instance id: the instance image is 16UC1.
MAX_INSTANCE_ID = 65535

#: Navigable-area ranges (m², inclusive) of the evaluation splits (evaluation.md).
SPLITS: dict[str, tuple[float, float]] = {
    "small": (17.0, 97.0),
    "medium": (100.0, 224.0),
    "large": (264.0, 391.0),
    "xlarge": (405.0, 1371.0),
}
SPLIT_ALIASES = {"extra_large": "xlarge", "extra-large": "xlarge", "xl": "xlarge"}


def scene_extent_m(scene) -> float:
    """Farthest reach of ``scene.bounds_m`` (x0, y0, x1, y1) from ``scene.start`` along x or y
    (metres): what a map centred on the start must cover."""
    x0, y0, x1, y1 = scene.bounds_m
    sx, sy = scene.start.x_m, scene.start.y_m
    return float(max(sx - x0, x1 - sx, sy - y0, y1 - sy))


def canonical_split(split: str) -> str:
    """'small' | 'medium' | 'large' | 'xlarge' (aliases: 'extra_large', 'xl'); ValueError else."""
    if not isinstance(split, str):
        raise ValueError(f"split: expected a string, got {type(split).__name__}")
    s = SPLIT_ALIASES.get(split.strip().lower(), split.strip().lower())
    if s not in SPLITS:
        raise ValueError(f"split: unknown {split!r}; choose one of {sorted(SPLITS)}")
    return s


def _finite(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{where}: not finite: {value!r}")
    return v


def _box(value, where: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != 6:
        raise ValueError(f"{where}: expected [x0, y0, z0, x1, y1, z1], got {value!r}")
    b = tuple(_finite(v, f"{where}[{i}]") for i, v in enumerate(value))
    for a in range(3):
        if not b[a] < b[a + 3]:
            raise ValueError(f"{where}: min must be < max on axis {'xyz'[a]}, got {list(b)}")
    return b


def _rect(value, where: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != 4:
        raise ValueError(f"{where}: expected [x0, y0, x1, y1], got {value!r}")
    r = tuple(_finite(v, f"{where}[{i}]") for i, v in enumerate(value))
    if not (r[0] < r[2] and r[1] < r[3]):
        raise ValueError(f"{where}: min must be < max, got {list(r)}")
    return r


def _require(d, key: str, where: str):
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected an object, got {type(d).__name__}")
    if key not in d:
        raise ValueError(f"{where}: missing key {key!r}")
    return d[key]


def _int(value, where: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{where}: expected an integer, got {value!r}")
    if not lo <= value <= hi:
        raise ValueError(f"{where}: must be in {lo}..{hi}, got {value}")
    return int(value)


def _str(value, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"{where}: expected a non-empty string, got {value!r}")
    return value


@dataclass(frozen=True)
class Room:
    """A room or corridor: its free interior rectangle ``[x0, y0, x1, y1]`` (metres)."""

    id: int
    type: str
    rect_m: tuple[float, float, float, float]


@dataclass(frozen=True)
class Door:
    """An opening in a wall: footprint rectangle of the gap, its height, the rooms it joins."""

    rect_m: tuple[float, float, float, float]
    height_m: float
    rooms: tuple[int, int]

    @property
    def width_m(self) -> float:
        x0, y0, x1, y1 = self.rect_m
        return max(x1 - x0, y1 - y0)


@dataclass(frozen=True)
class SceneObject:
    """An object instance: id ≥ 1 (instance image value), category, room id, parts as boxes."""

    id: int
    category: str
    room: int
    boxes_m: tuple[tuple[float, float, float, float, float, float], ...]

    def bounds(self) -> np.ndarray:
        """(6,) float64 bounding box [x0, y0, z0, x1, y1, z1]."""
        b = np.asarray(self.boxes_m, dtype=np.float64)
        return np.concatenate([b[:, :3].min(0), b[:, 3:].max(0)])


@dataclass(frozen=True)
class Pose2D:
    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True)
class Scene:
    """A house. See the module docstring and docs/sim.md for the conventions."""

    wall_height_m: float
    bounds_m: tuple[float, float, float, float]
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    walls_m: tuple[tuple[float, float, float, float, float, float], ...]
    objects: tuple[SceneObject, ...]
    start: Pose2D
    split: str = "custom"
    seed: int = -1
    generator_version: str = "hand-authored"
    #: GT free area connected to the start (m²), set by the generator; None if not measured
    navigable_area_m2: float | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False, hash=False)

    # ------------------------------------------------------------------ geometry views
    def solid_boxes(self) -> np.ndarray:
        """(N, 6) float64 every solid box: walls first, then object parts in object order."""
        if "boxes" not in self._cache:
            parts = [b for o in self.objects for b in o.boxes_m]
            rows = list(self.walls_m) + parts
            self._cache["boxes"] = (
                np.asarray(rows, dtype=np.float64).reshape(-1, 6) if rows else np.zeros((0, 6))
            )
        return self._cache["boxes"]

    def solid_instance_ids(self) -> np.ndarray:
        """(N,) int32 instance id of each row of :meth:`solid_boxes` (0 = wall)."""
        if "ids" not in self._cache:
            ids = [0] * len(self.walls_m) + [o.id for o in self.objects for _ in o.boxes_m]
            self._cache["ids"] = np.asarray(ids, dtype=np.int32)
        return self._cache["ids"]

    def categories(self) -> dict[int, str]:
        """Instance id → category (the latched /camera/instances/categories table)."""
        return {o.id: o.category for o in self.objects}

    def object(self, instance_id: int) -> SceneObject:
        for o in self.objects:
            if o.id == instance_id:
                return o
        raise KeyError(f"no object with instance id {instance_id}")

    def room_at(self, x: float, y: float) -> int:
        """Room id whose interior contains (x, y), or 0 (a wall, a door gap, outside)."""
        for r in self.rooms:
            x0, y0, x1, y1 = r.rect_m
            if x0 <= x <= x1 and y0 <= y <= y1:
                return r.id
        return 0

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict:
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "generator_version": self.generator_version,
            "split": self.split,
            "seed": self.seed,
            "navigable_area_m2": self.navigable_area_m2,
            "wall_height_m": self.wall_height_m,
            "bounds_m": list(self.bounds_m),
            "start": {"x_m": self.start.x_m, "y_m": self.start.y_m, "yaw_rad": self.start.yaw_rad},
            "rooms": [{"id": r.id, "type": r.type, "rect_m": list(r.rect_m)} for r in self.rooms],
            "doors": [
                {"rect_m": list(d.rect_m), "height_m": d.height_m, "rooms": list(d.rooms)}
                for d in self.doors
            ],
            "walls": [list(w) for w in self.walls_m],
            "objects": [
                {
                    "id": o.id,
                    "category": o.category,
                    "room": o.room,
                    "boxes_m": [list(b) for b in o.boxes_m],
                }
                for o in self.objects
            ],
        }

    @classmethod
    def from_dict(cls, d) -> Scene:
        """Validate a parsed scene file; ValueError naming the field at fault."""
        if not isinstance(d, dict):
            raise ValueError(f"scene: expected a JSON object, got {type(d).__name__}")
        if d.get("format") != FORMAT_NAME:
            raise ValueError(f"format: expected {FORMAT_NAME!r}, got {d.get('format')!r}")
        ver = d.get("format_version")
        if ver != FORMAT_VERSION:
            raise ValueError(f"format_version: this reader supports {FORMAT_VERSION}, got {ver!r}")
        wall_h = _finite(_require(d, "wall_height_m", "scene"), "wall_height_m")
        if not 0.5 <= wall_h <= 20.0:
            raise ValueError(f"wall_height_m: must be in 0.5..20 m, got {wall_h}")
        bounds = _rect(_require(d, "bounds_m", "scene"), "bounds_m")

        rooms_raw = _require(d, "rooms", "scene")
        if not isinstance(rooms_raw, list) or not rooms_raw:
            raise ValueError("rooms: expected a non-empty list")
        rooms = []
        for i, r in enumerate(rooms_raw):
            w = f"rooms[{i}]"
            rooms.append(
                Room(
                    _int(_require(r, "id", w), w + ".id", 1, 10**6),
                    _str(_require(r, "type", w), w + ".type"),
                    _rect(_require(r, "rect_m", w), w + ".rect_m"),
                )
            )
        room_ids = [r.id for r in rooms]
        if len(set(room_ids)) != len(room_ids):
            raise ValueError(f"rooms: duplicate ids in {room_ids}")

        doors = []
        doors_raw = d.get("doors", [])
        if not isinstance(doors_raw, list):
            raise ValueError("doors: expected a list")
        for i, dr in enumerate(doors_raw):
            w = f"doors[{i}]"
            joined = _require(dr, "rooms", w)
            if not isinstance(joined, list) or len(joined) != 2:
                raise ValueError(f"{w}.rooms: expected two room ids, got {joined!r}")
            pair = tuple(_int(x, f"{w}.rooms", 1, 10**6) for x in joined)
            for x in pair:
                if x not in room_ids:
                    raise ValueError(f"{w}.rooms: unknown room id {x}")
            h = _finite(_require(dr, "height_m", w), w + ".height_m")
            if not 0.0 < h <= wall_h:
                raise ValueError(f"{w}.height_m: must be in (0, wall_height_m], got {h}")
            doors.append(Door(_rect(_require(dr, "rect_m", w), w + ".rect_m"), h, pair))

        walls_raw = _require(d, "walls", "scene")
        if not isinstance(walls_raw, list):
            raise ValueError("walls: expected a list of boxes")
        walls = tuple(_box(b, f"walls[{i}]") for i, b in enumerate(walls_raw))

        objs_raw = d.get("objects", [])
        if not isinstance(objs_raw, list):
            raise ValueError("objects: expected a list")
        objects = []
        for i, o in enumerate(objs_raw):
            w = f"objects[{i}]"
            boxes = _require(o, "boxes_m", w)
            if not isinstance(boxes, list) or not boxes:
                raise ValueError(f"{w}.boxes_m: expected a non-empty list of boxes")
            room = _int(o.get("room", 0), w + ".room", 0, 10**6)
            if room and room not in room_ids:
                raise ValueError(f"{w}.room: unknown room id {room}")
            objects.append(
                SceneObject(
                    _int(_require(o, "id", w), w + ".id", 1, MAX_INSTANCE_ID),
                    _str(_require(o, "category", w), w + ".category"),
                    room,
                    tuple(_box(b, f"{w}.boxes_m[{j}]") for j, b in enumerate(boxes)),
                )
            )
        obj_ids = [o.id for o in objects]
        if len(set(obj_ids)) != len(obj_ids):
            raise ValueError("objects: duplicate instance ids")

        s = _require(d, "start", "scene")
        start = Pose2D(
            _finite(_require(s, "x_m", "start"), "start.x_m"),
            _finite(_require(s, "y_m", "start"), "start.y_m"),
            _finite(_require(s, "yaw_rad", "start"), "start.yaw_rad"),
        )
        if not (bounds[0] <= start.x_m <= bounds[2] and bounds[1] <= start.y_m <= bounds[3]):
            raise ValueError(f"start: ({start.x_m}, {start.y_m}) lies outside bounds_m")

        area = d.get("navigable_area_m2")
        area = None if area is None else _finite(area, "navigable_area_m2")
        seed = d.get("seed", -1)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ValueError(f"seed: expected an integer, got {seed!r}")
        split = d.get("split", "custom")
        gen = d.get("generator_version", "hand-authored")
        if not isinstance(split, str) or not isinstance(gen, str):
            raise ValueError("split, generator_version: expected strings")
        return cls(
            wall_height_m=wall_h,
            bounds_m=bounds,
            rooms=tuple(rooms),
            doors=tuple(doors),
            walls_m=walls,
            objects=tuple(objects),
            start=start,
            split=split,
            seed=int(seed),
            generator_version=gen,
            navigable_area_m2=area,
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_json(cls, text: str) -> Scene:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"scene file: not valid JSON: {e}") from None
        return cls.from_dict(data)

    def save(self, path) -> Path:
        path = Path(path)
        path.write_text(self.to_json() + "\n")
        return path

    @classmethod
    def load(cls, path) -> Scene:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"scene file: {path} does not exist")
        try:
            return cls.from_json(path.read_text())
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None


def generate_scene(split: str, seed: int) -> Scene:
    """A procedural house of ``split`` whose navigable area lies in the split's range.

    Deterministic in (split, seed, generator version). See :mod:`.generator`.
    """
    from scanbot_sim_bridge.core.generator import generate

    return generate(split, seed)
