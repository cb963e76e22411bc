"""Synthetic house-like occupancy grids (rooms, walls with doors, furniture) for tests and benches.

Not a simulator: a seeded, dependency-free stand-in with the structure navigation cares about
(narrow doors, clutter, long detours). Values follow nav_msgs/OccupancyGrid: 0 free, 100 wall.
"""

from __future__ import annotations

import numpy as np


def house_grid(
    height: int,
    width: int,
    rng: np.random.Generator,
    resolution_m: float = 0.05,
    min_room_m: float = 3.0,
    wall_m: float = 0.1,
    door_m: float = 0.9,
    furniture_per_room: int = 2,
) -> np.ndarray:
    """(height, width) int8 grid: outer walls, rooms split recursively, a door in every wall."""
    grid = np.zeros((height, width), np.int8)
    t = max(1, round(wall_m / resolution_m))
    door = max(2, round(door_m / resolution_m))
    min_room = max(door + 2 * t + 2, round(min_room_m / resolution_m))
    grid[:t, :] = grid[-t:, :] = grid[:, :t] = grid[:, -t:] = 100
    rooms = []

    def split(r0, r1, c0, c1, depth):
        h, w = r1 - r0, c1 - c0
        can_h, can_w = h >= 2 * min_room, w >= 2 * min_room
        if not (can_h or can_w) or (depth > 1 and rng.random() < 0.2):
            rooms.append((r0, r1, c0, c1))
            return
        horizontal = can_h and (not can_w or (h > w if rng.random() < 0.8 else rng.random() < 0.5))
        if horizontal:
            r = int(rng.integers(r0 + min_room, r1 - min_room + 1))
            grid[r : r + t, c0:c1] = 100
            d = int(rng.integers(c0 + t, c1 - door - t + 1))
            grid[r : r + t, d : d + door] = 0
            split(r0, r, c0, c1, depth + 1)
            split(r + t, r1, c0, c1, depth + 1)
        else:
            c = int(rng.integers(c0 + min_room, c1 - min_room + 1))
            grid[r0:r1, c : c + t] = 100
            d = int(rng.integers(r0 + t, r1 - door - t + 1))
            grid[d : d + door, c : c + t] = 0
            split(r0, r1, c0, c, depth + 1)
            split(r0, r1, c + t, c1, depth + 1)

    split(t, height - t, t, width - t, 0)
    clear = 2 * door  # keep furniture off the room edges, so doors stay usable
    for r0, r1, c0, c1 in rooms:
        for _ in range(furniture_per_room):
            fh = int(rng.integers(max(2, door // 3), max(3, door)))
            fw = int(rng.integers(max(2, door // 3), max(3, 2 * door)))
            lo_r, hi_r = r0 + clear, r1 - clear - fh
            lo_c, hi_c = c0 + clear, c1 - clear - fw
            if hi_r > lo_r and hi_c > lo_c:
                rr, cc = int(rng.integers(lo_r, hi_r)), int(rng.integers(lo_c, hi_c))
                grid[rr : rr + fh, cc : cc + fw] = 100
    return grid
