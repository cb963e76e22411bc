"""Procedural single-floor houses: rooms and corridors by binary space partition, doors on a
spanning tree of the room adjacency graph (plus a few loops), furniture placed the way people
place it (against walls, chairs around tables, things on counters and stands).

Deterministic in (split, seed, :data:`GENERATOR_VERSION`). A candidate house is accepted only if
its navigable area lies in the split's range and every room is reachable from the start for the
robot radius; otherwise the same random stream draws the next candidate (rescaled towards the
target area), so ``generate(split, seed)`` always returns a valid scene.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.scene import SPLITS, Door, Pose2D, Room, Scene, SceneObject
from scanbot_sim_bridge.core.scene import canonical_split as _canonical

GENERATOR_VERSION = "1.0.0"
SPLIT_INDEX = {"small": 0, "medium": 1, "large": 2, "xlarge": 3}
#: Robot footprint radius the generator guarantees reachability for (Fetch base ≈ 0.3 m).
ROBOT_RADIUS_M = 0.3
EXTERIOR_WALL_M = 0.2
INTERIOR_WALL_M = 0.1
MIN_ROOM_SIDE_M = 2.6
#: Gap between furniture and the wall face (keeps boxes disjoint).
WALL_GAP_M = 0.01
CATEGORIES = (
    "chair", "table", "cabinet", "sofa", "bed", "sink", "bathtub", "counter", "shelf", "tv",
    "plant", "desk", "toilet", "refrigerator", "lamp",
)  # fmt: skip

# ------------------------------------------------------------------ object templates
# Local frame: u along the wall (0..w), n from the back (0) to the front (d), z up.


def _legs(w, d, h, s, inset=0.02):
    a, b = inset, inset + s
    return [
        [a, a, 0, b, b, h],
        [w - b, a, 0, w - a, b, h],
        [a, d - b, 0, b, d - a, h],
        [w - b, d - b, 0, w - a, d - a, h],
    ]


def _chair(rng):
    w = d = round(rng.uniform(0.42, 0.5), 2)
    seat = 0.45
    return (
        w,
        d,
        [[0, 0, seat - 0.05, w, d, seat], [0, 0, seat, w, 0.05, 0.9]]
        + _legs(w, d, seat - 0.05, 0.04, 0.0),
    )


def _table(rng, coffee=False):
    w = round(rng.uniform(0.9, 1.3) if coffee else rng.uniform(1.0, 1.6), 2)
    d = round(rng.uniform(0.5, 0.7) if coffee else rng.uniform(0.75, 1.0), 2)
    h = round(rng.uniform(0.4, 0.45) if coffee else rng.uniform(0.72, 0.76), 2)
    return w, d, [[0, 0, h - 0.04, w, d, h]] + _legs(w, d, h - 0.04, 0.05)


def _desk(rng):
    w, d, h = round(rng.uniform(1.0, 1.6), 2), round(rng.uniform(0.6, 0.75), 2), 0.74
    return (
        w,
        d,
        [
            [0, 0, h - 0.03, w, d, h],
            [0, 0, 0, 0.03, d, h - 0.03],
            [w - 0.03, 0, 0, w, d, h - 0.03],
        ],
    )


def _cabinet(rng, kind="any"):
    if kind == "wardrobe":
        w, d, h = rng.uniform(0.9, 1.5), rng.uniform(0.55, 0.62), rng.uniform(1.8, 2.1)
    elif kind == "night":
        w, d, h = rng.uniform(0.4, 0.5), rng.uniform(0.35, 0.45), rng.uniform(0.5, 0.6)
    elif kind == "stand":
        w, d, h = rng.uniform(1.2, 1.8), rng.uniform(0.38, 0.45), rng.uniform(0.45, 0.55)
    else:
        w, d, h = rng.uniform(0.5, 1.2), rng.uniform(0.4, 0.6), rng.uniform(0.8, 2.0)
    w, d, h = round(w, 2), round(d, 2), round(h, 2)
    return w, d, [[0, 0, 0, w, d, h]]


def _shelf(rng):
    w, d, h = (
        round(rng.uniform(0.6, 1.2), 2),
        round(rng.uniform(0.3, 0.4), 2),
        round(rng.uniform(1.2, 2.0), 2),
    )
    t = 0.02
    parts = [[0, 0, 0, w, t, h], [0, t, 0, t, d, h], [w - t, t, 0, w, d, h]]
    n = int(rng.integers(3, 6))
    for k in range(n):
        z = k * (h - t) / (n - 1)
        parts.append([t, t, z, w - t, d, z + t])
    return w, d, parts


def _sofa(rng):
    w, d = round(rng.uniform(1.6, 2.4), 2), round(rng.uniform(0.8, 0.95), 2)
    a = 0.15
    return w, d, [
        [a, 0, 0, w - a, d, 0.42], [a, 0, 0.42, w - a, 0.2, 0.85],
        [0, 0, 0, a, d, 0.62], [w - a, 0, 0, w, d, 0.62],
    ]  # fmt: skip


def _bed(rng):
    w, d = round(rng.choice([1.0, 1.4, 1.6, 1.8]), 2), round(rng.uniform(2.0, 2.1), 2)
    return w, d, [
        [0, 0.05, 0, w, d, 0.5], [0, 0, 0, w, 0.05, 1.0], [0.1, 0.1, 0.5, w - 0.1, 0.45, 0.62],
    ]  # fmt: skip


def _plant(rng):
    s = round(rng.uniform(0.4, 0.6), 2)
    h = round(rng.uniform(0.9, 1.5), 2)
    p = 0.1
    return s, s, [[p, p, 0, s - p, s - p, 0.35], [0, 0, 0.35, s, s, h]]


def _lamp(rng):
    s, h = 0.4, round(rng.uniform(1.4, 1.7), 2)
    return s, s, [
        [0.1, 0.1, 0, 0.3, 0.3, 0.04], [0.18, 0.18, 0.04, 0.22, 0.22, h - 0.3], [0, 0, h - 0.3, s, s, h],
    ]  # fmt: skip


def _counter(rng, room_w):
    w = round(min(room_w - 0.2, rng.uniform(1.5, 3.0)), 2)
    return w, 0.6, [[0, 0, 0, w, 0.6, 0.9]]


def _basin(w, d, z, depth=0.15, t=0.03):
    return [
        [0, 0, z, w, d, z + 0.02], [0, 0, z + 0.02, w, t, z + depth],
        [0, d - t, z + 0.02, w, d, z + depth], [0, t, z + 0.02, t, d - t, z + depth],
        [w - t, t, z + 0.02, w, d - t, z + depth],
    ]  # fmt: skip


def _bathtub(rng):
    w, d, h, t = round(rng.uniform(1.5, 1.7), 2), round(rng.uniform(0.7, 0.8), 2), 0.55, 0.07
    return w, d, [
        [0, 0, 0, w, d, 0.1], [0, 0, 0.1, w, t, h], [0, d - t, 0.1, w, d, h],
        [0, t, 0.1, t, d - t, h], [w - t, t, 0.1, w, d - t, h],
    ]  # fmt: skip


def _toilet(rng):
    return 0.6, 0.7, [[0.05, 0, 0, 0.55, 0.2, 0.8], [0.12, 0.2, 0, 0.48, 0.7, 0.4]]


def _fridge(rng):
    s = round(rng.uniform(0.6, 0.75), 2)
    return s, s, [[0, 0, 0, s, s, round(rng.uniform(1.7, 1.9), 2)]]


# ------------------------------------------------------------------ placement helpers


def _to_world(parts, w, d, frame):
    """Local parts → world boxes. ``frame`` = (ox, oy, facing) with (ox, oy) the world position of
    the local origin corner region and facing ∈ {'+x','-x','+y','-y'}: the local +n axis."""
    ox, oy, facing = frame
    out = []
    for u0, n0, z0, u1, n1, z1 in parts:
        if facing == "+y":
            x0, x1, y0, y1 = ox + u0, ox + u1, oy + n0, oy + n1
        elif facing == "-y":
            x0, x1, y0, y1 = ox + w - u1, ox + w - u0, oy + d - n1, oy + d - n0
        elif facing == "+x":
            x0, x1, y0, y1 = ox + n0, ox + n1, oy + w - u1, oy + w - u0
        else:  # "-x"
            x0, x1, y0, y1 = ox + d - n1, ox + d - n0, oy + u0, oy + u1
        out.append(tuple(round(v, 4) for v in (x0, y0, z0, x1, y1, z1)))
    return out


def _footprint_size(w, d, facing):
    return (w, d) if facing in ("+y", "-y") else (d, w)


def _rects_overlap(a, b, margin=0.0):
    return (
        a[0] < b[2] + margin
        and b[0] < a[2] + margin
        and a[1] < b[3] + margin
        and b[1] < a[3] + margin
    )


class _RoomFurnisher:
    """Places objects in one room, keeping door zones clear and the doors mutually reachable."""

    RES = 0.05

    def __init__(self, room_rect, door_zones, door_points, rng):
        self.rect = room_rect
        self.zones = door_zones
        self.door_points = door_points
        self.rng = rng
        self.placed: list[tuple[tuple, str, list]] = []  # (footprint, category, boxes)
        x0, y0, x1, y1 = room_rect
        self.shape = (
            max(1, int(round((y1 - y0) / self.RES))),
            max(1, int(round((x1 - x0) / self.RES))),
        )

    def _blocked(self, extra=None):
        occ = np.zeros(self.shape, bool)
        x0, y0 = self.rect[0], self.rect[1]
        fps = [p[0] for p in self.placed] + ([extra] if extra else [])
        for f in fps:
            c0 = max(0, int(math.floor((f[0] - x0) / self.RES)))
            c1 = min(self.shape[1], int(math.ceil((f[2] - x0) / self.RES)))
            r0 = max(0, int(math.floor((f[1] - y0) / self.RES)))
            r1 = min(self.shape[0], int(math.ceil((f[3] - y0) / self.RES)))
            occ[r0:r1, c0:c1] = True
        # walls around the room are obstacles too: pad the grid
        pad = np.pad(occ, 1, constant_values=True)
        dist = ndimage.distance_transform_edt(~pad)[1:-1, 1:-1] * self.RES
        return dist < ROBOT_RADIUS_M + 0.1

    def _doors_connected(self, extra) -> bool:
        blocked = self._blocked(extra)
        free = ~blocked
        if not free.any():
            return False
        labels, _ = ndimage.label(free)
        x0, y0 = self.rect[0], self.rect[1]
        seen = set()
        for px, py in self.door_points:
            c = min(self.shape[1] - 1, max(0, int((px - x0) / self.RES)))
            r = min(self.shape[0] - 1, max(0, int((py - y0) / self.RES)))
            if labels[r, c] == 0:
                return False
            seen.add(labels[r, c])
        if not self.door_points:
            # a room without doors (a one-room house): keep a sizeable free region
            return bool(free.sum() * self.RES**2 > 2.0)
        return len(seen) == 1

    def try_place(self, footprint, category, boxes, ignore=(), check_paths=True) -> bool:
        x0, y0, x1, y1 = self.rect
        f = footprint
        if f[0] < x0 - 1e-6 or f[1] < y0 - 1e-6 or f[2] > x1 + 1e-6 or f[3] > y1 + 1e-6:
            return False
        for z in self.zones:
            if _rects_overlap(f, z):
                return False
        for k, (g, _, _) in enumerate(self.placed):
            if k not in ignore and _rects_overlap(f, g, 0.05):
                return False
        if check_paths and not self._doors_connected(f):
            return False
        self.placed.append((f, category, boxes))
        return True

    def wall_frame(self, w, d, side, along):
        """Frame for an object of width w and depth d with its back to wall ``side``."""
        x0, y0, x1, y1 = self.rect
        g = WALL_GAP_M
        if side == "S":
            return (x0 + along, y0 + g, "+y"), (x0 + along, y0 + g, x0 + along + w, y0 + g + d)
        if side == "N":
            return (x0 + along, y1 - g - d, "-y"), (x0 + along, y1 - g - d, x0 + along + w, y1 - g)
        if side == "W":
            return (x0 + g, y0 + along, "+x"), (x0 + g, y0 + along, x0 + g + d, y0 + along + w)
        return (x1 - g - d, y0 + along, "-x"), (x1 - g - d, y0 + along, x1 - g, y0 + along + w)

    def wall_length(self, side):
        x0, y0, x1, y1 = self.rect
        return (x1 - x0) if side in ("S", "N") else (y1 - y0)

    def place_on_wall(self, template, category, tries=12, corner=False, sides=None):
        """Place a template against a random wall; returns (frame, footprint, boxes) or None."""
        w, d, parts = template
        for _ in range(tries):
            side = (
                sides[int(self.rng.integers(len(sides)))]
                if sides
                else "SNWE"[int(self.rng.integers(4))]
            )
            length = self.wall_length(side)
            if length < w + 2 * WALL_GAP_M + 0.01:
                continue
            if corner:
                along = WALL_GAP_M if self.rng.random() < 0.5 else length - w - WALL_GAP_M
            else:
                along = float(self.rng.uniform(WALL_GAP_M, length - w - WALL_GAP_M))
            frame, fp = self.wall_frame(w, d, side, round(along, 3))
            boxes = _to_world(parts, w, d, frame)
            if self.try_place(fp, category, boxes):
                return frame, fp, boxes, side
        return None

    def place_free(self, template, category, tries=12, margin=0.9):
        """Free-standing template (axis-aligned, random facing) at least ``margin`` from walls."""
        w, d, parts = template
        x0, y0, x1, y1 = self.rect
        for _ in range(tries):
            facing = ("+x", "-x", "+y", "-y")[int(self.rng.integers(4))]
            fw, fd = _footprint_size(w, d, facing)
            if x1 - x0 < fw + 2 * margin + 0.01 or y1 - y0 < fd + 2 * margin + 0.01:
                return None
            ox = float(self.rng.uniform(x0 + margin, x1 - margin - fw))
            oy = float(self.rng.uniform(y0 + margin, y1 - margin - fd))
            frame = (round(ox, 3), round(oy, 3), facing)
            fp = (frame[0], frame[1], frame[0] + fw, frame[1] + fd)
            boxes = _to_world(parts, w, d, frame)
            if self.try_place(fp, category, boxes):
                return frame, fp, boxes
        return None

    def pop(self):
        self.placed.pop()


def _chairs_around(f: _RoomFurnisher, table_fp, rng, n_max):
    """Chairs facing a table from its sides; each placed only if it keeps the doors reachable."""
    tx0, ty0, tx1, ty1 = table_fp
    gap = 0.08
    spots = []
    for side in ("S", "N", "W", "E"):
        length = (tx1 - tx0) if side in ("S", "N") else (ty1 - ty0)
        k = max(1, int(length // 0.6))
        for j in range(k):
            spots.append((side, (j + 0.5) * length / k))
    rng.shuffle(spots)
    count = 0
    for side, pos in spots:
        if count >= n_max:
            break
        w, d, parts = _chair(rng)
        if side == "S":  # south of the table, facing +y (towards the table)
            frame = (tx0 + pos - w / 2, ty0 - gap - d, "+y")
        elif side == "N":
            frame = (tx0 + pos - w / 2, ty1 + gap, "-y")
        elif side == "W":
            frame = (tx0 - gap - d, ty0 + pos - w / 2, "+x")
        else:
            frame = (tx1 + gap, ty0 + pos - w / 2, "-x")
        frame = (round(frame[0], 3), round(frame[1], 3), frame[2])
        fw, fd = _footprint_size(w, d, frame[2])
        fp = (frame[0], frame[1], frame[0] + fw, frame[1] + fd)
        boxes = _to_world(parts, w, d, frame)
        table_idx = len(f.placed) - 1 - count
        if f.try_place(fp, "chair", boxes, ignore=(table_idx,)):
            count += 1
    return count


def _on_top(f: _RoomFurnisher, support, template, category, rng):
    """Place a template on top of a wall-placed support (same frame, centred along the wall)."""
    frame, sfp, sboxes, _ = support
    along_y = frame[2] in ("+x", "-x")
    sw = (sfp[3] - sfp[1]) if along_y else (sfp[2] - sfp[0])
    sd = (sfp[2] - sfp[0]) if along_y else (sfp[3] - sfp[1])
    top = max(b[5] for b in sboxes)
    w, d, parts = template
    if w > sw:
        return False
    along = float(rng.uniform(0, sw - w))
    parts = [[p[0] + along, p[1], p[2] + top, p[3] + along, p[4], p[5] + top] for p in parts]
    boxes = _to_world(parts, sw, sd, frame)
    fp = (
        min(b[0] for b in boxes),
        min(b[1] for b in boxes),
        max(b[3] for b in boxes),
        max(b[4] for b in boxes),
    )
    return f.try_place(fp, category, boxes, ignore=(len(f.placed) - 1,), check_paths=False)


def _furnish(f: _RoomFurnisher, rtype, rng):
    area = (f.rect[2] - f.rect[0]) * (f.rect[3] - f.rect[1])
    if rtype == "corridor":
        if rng.random() < 0.5:
            f.place_on_wall(_plant(rng), "plant", corner=True)
        return
    if rtype == "living":
        f.place_on_wall(_sofa(rng), "sofa")
        stand = f.place_on_wall(_cabinet(rng, "stand"), "cabinet")
        if stand:
            tw = round(rng.uniform(0.8, 1.3), 2)
            th = round(rng.uniform(0.5, 0.75), 2)
            _on_top(f, stand, (tw, 0.06, [[0, 0.08, 0, tw, 0.14, th]]), "tv", rng)
        f.place_free(_table(rng, coffee=True), "table", margin=1.0)
        f.place_on_wall(_shelf(rng), "shelf")
        f.place_on_wall(_plant(rng), "plant", corner=True)
        f.place_on_wall(_lamp(rng), "lamp", corner=True)
        if area > 20:
            f.place_on_wall(_chair(rng), "chair")
            f.place_on_wall(_plant(rng), "plant", corner=True)
    elif rtype == "kitchen":
        counter = f.place_on_wall(
            _counter(rng, min(f.wall_length("S"), f.wall_length("W"))), "counter"
        )
        if counter:
            bw, bd = 0.55, 0.45
            _on_top(
                f,
                counter,
                (
                    bw,
                    bd,
                    [
                        [p[0], p[1] + 0.05, p[2], p[3], p[4] + 0.05, p[5]]
                        for p in _basin(bw, bd, 0.0)
                    ],
                ),
                "sink",
                rng,
            )
        f.place_on_wall(_fridge(rng), "refrigerator")
        f.place_on_wall(_cabinet(rng), "cabinet")
        if area > 14:
            tab = f.place_free(_table(rng), "table", margin=1.2)
            if tab:
                _chairs_around(f, tab[1], rng, int(rng.integers(2, 5)))
        f.place_on_wall(_plant(rng), "plant", corner=True)
    elif rtype == "dining":
        tab = f.place_free(_table(rng), "table", margin=1.1)
        if tab:
            _chairs_around(f, tab[1], rng, int(rng.integers(3, 7)))
        f.place_on_wall(_cabinet(rng), "cabinet")
        f.place_on_wall(_shelf(rng), "shelf")
        f.place_on_wall(_plant(rng), "plant", corner=True)
    elif rtype == "bedroom":
        bed = f.place_on_wall(_bed(rng), "bed")
        if bed:
            f.place_on_wall(_cabinet(rng, "night"), "cabinet", sides=[bed[3]])
        f.place_on_wall(_cabinet(rng, "wardrobe"), "cabinet")
        desk = f.place_on_wall(_desk(rng), "desk")
        if desk:
            _chair_at_desk(f, desk, rng)
        f.place_on_wall(_plant(rng), "plant", corner=True)
        f.place_on_wall(_lamp(rng), "lamp", corner=True)
    elif rtype == "bathroom":
        f.place_on_wall(_toilet(rng), "toilet")
        vanity = f.place_on_wall((0.7, 0.45, [[0, 0, 0, 0.7, 0.45, 0.8]]), "cabinet")
        if vanity:
            _on_top(f, vanity, (0.5, 0.4, _basin(0.5, 0.4, 0.0)), "sink", rng)
        f.place_on_wall(_bathtub(rng), "bathtub", corner=True)
        if area > 6:
            f.place_on_wall(_shelf(rng), "shelf")
    elif rtype == "office":
        desk = f.place_on_wall(_desk(rng), "desk")
        if desk:
            _chair_at_desk(f, desk, rng)
        f.place_on_wall(_shelf(rng), "shelf")
        f.place_on_wall(_shelf(rng), "shelf")
        f.place_on_wall(_cabinet(rng), "cabinet")
        f.place_on_wall(_plant(rng), "plant", corner=True)
        f.place_on_wall(_chair(rng), "chair")


def _chair_at_desk(f: _RoomFurnisher, desk, rng):
    frame, fp, _, side = desk
    w, d, parts = _chair(rng)
    gap = 0.1
    if frame[2] == "+y":  # desk against the south wall; chair north of it facing -y
        cf = ((fp[0] + fp[2] - w) / 2, fp[3] + gap, "-y")
    elif frame[2] == "-y":
        cf = ((fp[0] + fp[2] - w) / 2, fp[1] - gap - d, "+y")
    elif frame[2] == "+x":
        cf = (fp[2] + gap, (fp[1] + fp[3] - w) / 2, "-x")
    else:
        cf = (fp[0] - gap - d, (fp[1] + fp[3] - w) / 2, "+x")
    cf = (round(cf[0], 3), round(cf[1], 3), cf[2])
    fw, fd = _footprint_size(w, d, cf[2])
    cfp = (cf[0], cf[1], cf[0] + fw, cf[1] + fd)
    f.try_place(cfp, "chair", _to_world(parts, w, d, cf), ignore=(len(f.placed) - 1,))


# ------------------------------------------------------------------ layout


def _partition(rect, rng, leaves, max_room_m2):
    """Recursive split of ``rect`` (x0, y0, x1, y1) into rooms and corridors."""
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    long_x = w >= h
    short = min(w, h)
    if short > 10.0 and w * h > 110 and rng.random() < 0.85:
        cw = float(rng.uniform(1.4, 1.9))
        a = float(rng.uniform(0.35, 0.65)) * (short - cw)
        a = min(max(a, MIN_ROOM_SIDE_M + 0.5), short - cw - MIN_ROOM_SIDE_M - 0.5)
        if long_x:
            c0, c1 = y0 + a, y0 + a + cw
            leaves.append(("corridor", (x0, c0, x1, c1)))
            _partition((x0, y0, x1, c0), rng, leaves, max_room_m2)
            _partition((x0, c1, x1, y1), rng, leaves, max_room_m2)
        else:
            c0, c1 = x0 + a, x0 + a + cw
            leaves.append(("corridor", (c0, y0, c1, y1)))
            _partition((x0, y0, c0, y1), rng, leaves, max_room_m2)
            _partition((c1, y0, x1, y1), rng, leaves, max_room_m2)
        return
    if w * h > max_room_m2 and max(w, h) >= 2 * MIN_ROOM_SIDE_M:
        L = w if long_x else h
        t = float(rng.uniform(0.35, 0.65)) * L
        t = round(min(max(t, MIN_ROOM_SIDE_M), L - MIN_ROOM_SIDE_M), 2)
        if long_x:
            _partition((x0, y0, x0 + t, y1), rng, leaves, max_room_m2)
            _partition((x0 + t, y0, x1, y1), rng, leaves, max_room_m2)
        else:
            _partition((x0, y0, x1, y0 + t), rng, leaves, max_room_m2)
            _partition((x0, y0 + t, x1, y1), rng, leaves, max_room_m2)
        return
    leaves.append(("room", rect))


def _shared_edges(leaves):
    """Pairs (i, j, axis, line, lo, hi): leaf rects touching along a line of length hi − lo."""
    out = []
    for i in range(len(leaves)):
        a = leaves[i][1]
        for j in range(i + 1, len(leaves)):
            b = leaves[j][1]
            for axis, (p, q) in (
                (0, (a[2], b[0])),
                (0, (b[2], a[0])),
                (1, (a[3], b[1])),
                (1, (b[3], a[1])),
            ):
                if abs(p - q) > 1e-6:
                    continue
                if axis == 0:  # vertical line x = p, overlap in y
                    lo, hi = max(a[1], b[1]), min(a[3], b[3])
                else:
                    lo, hi = max(a[0], b[0]), min(a[2], b[2])
                if hi - lo > 1e-6:
                    out.append((i, j, axis, round(p, 6), lo, hi))
    return out


def _merge(intervals):
    iv = sorted(intervals)
    out = []
    for a, b in iv:
        if out and a <= out[-1][1] + 1e-9:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return out


def _subtract(intervals, cuts):
    res = [list(x) for x in intervals]
    for c0, c1 in cuts:
        nxt = []
        for a, b in res:
            if c1 <= a + 1e-9 or c0 >= b - 1e-9:
                nxt.append([a, b])
                continue
            if c0 > a + 1e-9:
                nxt.append([a, c0])
            if c1 < b - 1e-9:
                nxt.append([c1, b])
        res = nxt
    return [x for x in res if x[1] - x[0] > 1e-6]


def _build(rng, target_m2, split) -> Scene | None:
    fill = 0.74  # navigable share of the footprint (walls, furniture): calibrated, then rescaled
    footprint = target_m2 / fill
    aspect = float(rng.uniform(1.0, 1.7))
    W = round(math.sqrt(footprint * aspect), 2)
    D = round(footprint / W, 2)
    if min(W, D) < MIN_ROOM_SIDE_M + 0.3:
        D = MIN_ROOM_SIDE_M + 0.3
        W = round(footprint / D, 2)
    H = round(float(rng.uniform(2.5, 3.0)), 2)
    max_room = float(rng.uniform(18.0, 40.0))
    leaves: list = []
    _partition((0.0, 0.0, W, D), rng, leaves, max_room)
    n = len(leaves)
    edges = _shared_edges(leaves)

    def thick(axis, line):
        ext = (0.0, W) if axis == 0 else (0.0, D)
        return EXTERIOR_WALL_M if min(abs(line - e) for e in ext) < 1e-6 else INTERIOR_WALL_M

    # doors: minimum spanning tree over random weights (corridor edges preferred), plus loops
    door_w = [float(rng.uniform(0.9, 1.2)) for _ in edges]
    usable = [k for k, e in enumerate(edges) if e[5] - e[4] >= door_w[k] + 0.51]
    weights = {
        k: rng.random()
        - (0.6 if "corridor" in (leaves[edges[k][0]][0], leaves[edges[k][1]][0]) else 0)
        for k in usable
    }
    parent = list(range(n))

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    chosen = []
    for k in sorted(usable, key=lambda k: weights[k]):
        i, j = edges[k][0], edges[k][1]
        if find(i) != find(j):
            parent[find(i)] = find(j)
            chosen.append(k)
        elif rng.random() < 0.12:
            chosen.append(k)
    if len({find(i) for i in range(n)}) != 1:
        return None

    door_h = round(float(rng.uniform(2.0, 2.1)), 2)
    doors_line = []  # (axis, line, c0, c1, i, j)
    for k in chosen:
        i, j, axis, line, lo, hi = edges[k]
        wd = door_w[k]
        c = float(rng.uniform(lo + 0.25 + wd / 2, hi - 0.25 - wd / 2))
        doors_line.append((axis, line, round(c - wd / 2, 3), round(c + wd / 2, 3), i, j))

    # wall lines: every leaf edge; x-lines (axis 0) are trimmed at y-lines (axis 1)
    lines = {0: {}, 1: {}}
    for _, (x0, y0, x1, y1) in leaves:
        for line in (x0, x1):
            lines[0].setdefault(round(line, 6), []).append((y0, y1))
        for line in (y0, y1):
            lines[1].setdefault(round(line, 6), []).append((x0, x1))
    lines = {a: {ln: _merge(iv) for ln, iv in d.items()} for a, d in lines.items()}
    walls = []
    for line, ivs in lines[1].items():  # horizontal walls y = line, continuous, extended
        t = thick(1, line)
        ext = []
        for a, b in ivs:
            ext.append([a - thick(0, a) / 2, b + thick(0, b) / 2])
        cuts = [(d[2], d[3]) for d in doors_line if d[0] == 1 and abs(d[1] - line) < 1e-6]
        for a, b in _subtract(ext, cuts):
            walls.append((a, line - t / 2, 0.0, b, line + t / 2, H))
        lines[1][line] = ext
    for line, ivs in lines[0].items():  # vertical walls x = line, cut by horizontal ones
        t = thick(0, line)
        cuts = [(d[2], d[3]) for d in doors_line if d[0] == 0 and abs(d[1] - line) < 1e-6]
        for hl, hivs in lines[1].items():
            if any(a - 1e-6 <= line <= b + 1e-6 for a, b in hivs):
                th = thick(1, hl)
                cuts.append((hl - th / 2, hl + th / 2))
        for a, b in _subtract(ivs, cuts):
            walls.append((line - t / 2, a, 0.0, line + t / 2, b, H))

    # rooms: interior rectangles (wall faces); doors: the gaps, with lintels above
    rooms = []
    for k, (kind, (x0, y0, x1, y1)) in enumerate(leaves):
        rect = (
            x0 + thick(0, x0) / 2,
            y0 + thick(1, y0) / 2,
            x1 - thick(0, x1) / 2,
            y1 - thick(1, y1) / 2,
        )
        rooms.append([k + 1, kind, tuple(round(v, 4) for v in rect)])
    doors = []
    for axis, line, c0, c1, i, j in doors_line:
        t = thick(axis, line)
        if axis == 0:
            rect = (line - t / 2, c0, line + t / 2, c1)
        else:
            rect = (c0, line - t / 2, c1, line + t / 2)
        rect = tuple(round(v, 4) for v in rect)
        doors.append(Door(rect, door_h, (i + 1, j + 1)))
        walls.append((rect[0], rect[1], door_h, rect[2], rect[3], H))

    # room types: largest → living, then kitchen; small ones bathrooms; the rest mixed
    order = sorted(
        [r for r in rooms if r[1] == "room"],
        key=lambda r: -(r[2][2] - r[2][0]) * (r[2][3] - r[2][1]),
    )
    cycle = ["bedroom", "bathroom", "office", "dining", "bedroom", "office"]
    for m, r in enumerate(order):
        area = (r[2][2] - r[2][0]) * (r[2][3] - r[2][1])
        if m == 0:
            r[1] = "living"
        elif m == 1:
            r[1] = "kitchen"
        elif area < 6.0:
            r[1] = "bathroom"
        else:
            r[1] = cycle[(m - 2) % len(cycle)]

    # furniture
    objects = []
    for rid, rtype, rect in rooms:
        zones, points = [], []
        for d in doors:
            if rid not in d.rooms:
                continue
            dx0, dy0, dx1, dy1 = d.rect_m
            depth, side_pad = 1.1, 0.35
            if dx1 - dx0 < dy1 - dy0:  # door in a vertical wall
                if abs(dx1 - rect[0]) < 0.02:  # room east of the door
                    zones.append((rect[0], dy0 - side_pad, rect[0] + depth, dy1 + side_pad))
                    points.append((rect[0] + 0.45, (dy0 + dy1) / 2))
                else:
                    zones.append((rect[2] - depth, dy0 - side_pad, rect[2], dy1 + side_pad))
                    points.append((rect[2] - 0.45, (dy0 + dy1) / 2))
            else:
                if abs(dy1 - rect[1]) < 0.02:
                    zones.append((dx0 - side_pad, rect[1], dx1 + side_pad, rect[1] + depth))
                    points.append(((dx0 + dx1) / 2, rect[1] + 0.45))
                else:
                    zones.append((dx0 - side_pad, rect[3] - depth, dx1 + side_pad, rect[3]))
                    points.append(((dx0 + dx1) / 2, rect[3] - 0.45))
        f = _RoomFurnisher(rect, zones, points, rng)
        _furnish(f, rtype, rng)
        for _, cat, boxes in f.placed:
            objects.append(SceneObject(len(objects) + 1, cat, rid, tuple(boxes)))

    room_objs = tuple(Room(r[0], r[1], r[2]) for r in rooms)
    bounds = (
        -EXTERIOR_WALL_M / 2,
        -EXTERIOR_WALL_M / 2,
        W + EXTERIOR_WALL_M / 2,
        D + EXTERIOR_WALL_M / 2,
    )
    scene = Scene(
        wall_height_m=H,
        bounds_m=bounds,
        rooms=room_objs,
        doors=tuple(doors),
        walls_m=tuple(tuple(round(v, 4) for v in w) for w in walls),
        objects=tuple(objects),
        start=Pose2D(W / 2, D / 2, 0.0),
        split=split,
        generator_version=GENERATOR_VERSION,
    )
    # start: a random cell with ≥ 0.6 m clearance in the largest room or corridor
    grid, clear = gt.clearance_m(scene)
    lab = gt.room_label_grid(scene)
    big = max(room_objs, key=lambda r: (r.rect_m[2] - r.rect_m[0]) * (r.rect_m[3] - r.rect_m[1]))
    cand = np.argwhere((clear >= 0.6) & (lab == big.id))
    if len(cand) == 0:
        cand = np.argwhere(clear >= ROBOT_RADIUS_M + 0.1)
        if len(cand) == 0:
            return None
    r, c = cand[int(rng.integers(len(cand)))]
    x, y = grid.cell_to_world([[r, c]])[0]
    yaw = float(rng.uniform(-math.pi, math.pi))
    return _replace_start(scene, Pose2D(round(float(x), 4), round(float(y), 4), round(yaw, 4)))


def _replace_start(scene: Scene, start: Pose2D, **kw) -> Scene:
    d = {f: getattr(scene, f) for f in scene.__dataclass_fields__ if f != "_cache"}
    d["start"] = start
    d.update(kw)
    return Scene(**d)


def generate(split: str, seed: int) -> Scene:
    """See :func:`scanbot_sim_bridge.core.scene.generate_scene`."""
    split = _canonical(split)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed: must be a non-negative integer, got {seed!r}")
    lo, hi = SPLITS[split]
    rng = np.random.default_rng([0x5CA7B07, SPLIT_INDEX[split], int(seed)])
    target = float(rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo)))
    request = target
    for _attempt in range(60):
        scene = _build(rng, request, split)
        if scene is None:
            continue
        area = gt.navigable_area_m2(scene)
        if area <= 0:
            continue
        if lo <= area <= hi and not gt.unreachable_rooms(scene, ROBOT_RADIUS_M):
            return _replace_start(scene, scene.start, seed=int(seed), navigable_area_m2=area)
        if not lo <= area <= hi:
            request = request * (target / area)
    raise RuntimeError(f"generator {GENERATOR_VERSION}: no valid {split} house for seed {seed}")
