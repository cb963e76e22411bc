"""Oracle tour pieces on cases small enough to check by hand."""

import math

import numpy as np
import pytest

from scanbot_global_planner.core.oracle import (
    OracleConfig,
    greedy_cover,
    grid_distances,
    panorama_poses,
    two_opt_path,
)


def test_greedy_cover_takes_the_biggest_gain_first_and_stops_at_target():
    w = np.array([1.0, 1.0, 1.0, 1.0, 4.0])
    sets = [np.array([0, 1]), np.array([4]), np.array([0, 1, 2]), np.array([3])]
    cfg = OracleConfig(target_fraction=0.75)
    # total visible area 8: picks {4} (4), then {0,1,2} (3) → 7/8 ≥ 0.75
    assert greedy_cover(sets, w, cfg) == [1, 2]
    assert greedy_cover(sets, w, OracleConfig(target_fraction=1.0)) == [1, 2, 3]


def test_grid_distances_are_octile_geodesics_around_walls():
    free = np.ones((5, 5), bool)
    free[1:4, 2] = False  # a wall in the middle column, open at rows 0 and 4
    d = grid_distances(free, 1.0, np.array([[2, 0]]))[0].reshape(5, 5)
    assert d[2, 1] == pytest.approx(1.0)
    assert d[0, 2] == pytest.approx(2 * math.sqrt(2))  # two diagonal steps over the wall end
    assert d[2, 4] == pytest.approx(2 * math.sqrt(2) + 2 * math.sqrt(2))
    assert np.isinf(d[2, 2])


def test_two_opt_untangles_a_crossing_path():
    pts = np.array([[0, 0], [1, 0], [2, 1], [2, 0], [1, 1]], float)
    D = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    tangled = [0, 2, 1, 3, 4]
    better = two_opt_path(D, tangled)
    length = lambda o: sum(D[a, b] for a, b in zip(o[:-1], o[1:]))  # noqa: E731
    assert better[0] == 0 and sorted(better) == [0, 1, 2, 3, 4]
    assert length(better) < length(tangled)


def test_panorama_covers_all_directions_level():
    poses = panorama_poses(1.0, 2.0, OracleConfig(n_views=4))
    forward = poses[:, :3, 2]  # optical z axes
    assert np.allclose(forward[:, 2], 0.0)  # level
    yaws = sorted(math.atan2(f[1], f[0]) % (2 * math.pi) for f in forward)
    assert np.allclose(np.diff(yaws), math.pi / 2)
    assert np.allclose(poses[:, :3, 3], [[1.0, 2.0, 1.25]] * 4)
