"""The obstacle band reaches the robot's height: what the robot hits above the camera is mapped.

The simulated base collides with every box whose bottom is below 1.3 m (RobotConfig.height_m);
the camera is at 1.25 m. A lamp shade hanging from 1.25–1.3 m used to be outside the band
(0.2–1.25 m), so only its 4 cm pole was an obstacle and the robot drove into the shade (small
house 100006, random ROIs: 47 collision steps).
"""

import math

import numpy as np
import pytest

from scanbot_common.core.grid import OCCUPIED
from scanbot_perception.config import QualityMapConfig
from scanbot_perception.core.quality_map import EXPLORATION, OBSTACLE, QualityMap, project_depth
from scanbot_sim_bridge.config import RobotConfig, WorldConfig
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.scene import generate_scene
from scanbot_sim_bridge.core.world import SimWorld

SMALL = QualityMapConfig(map_size_m=6.0, crop_pool=3, global_pool=3)


def test_band_top_covers_the_robot_height_with_a_margin():
    cfg = QualityMapConfig()
    assert cfg.obstacle_max_height_m > RobotConfig().height_m
    assert cfg.max_height_m == 1.25  # quality and semantic channels keep the reference band
    with pytest.raises(ValueError, match="obstacle_max_height_m"):
        QualityMapConfig(obstacle_max_height_m=0.1)
    with pytest.raises(ValueError, match="obstacle_max_height_m"):
        QualityMapConfig(obstacle_max_height_m=math.inf)


def test_points_between_camera_and_robot_height_are_obstacles_but_not_quality():
    m = QualityMap(SMALL)
    pts = np.array([[1.0, 0.0, 1.28]] * 3 + [[0.0, 1.0, 1.40]] * 3 + [[-1.0, 0.0, 0.1]] * 3)
    m.update(pts, np.full(len(pts), 7), (0.0, 0.0))
    r, c, _ = m.world_to_cell(pts[[0, 3, 6], :2])
    raw = m.raw()
    assert raw[OBSTACLE, r[0], c[0]] == 3  # 1.28 m: below the robot's top
    assert raw[OBSTACLE, r[1], c[1]] == 0  # 1.40 m: above robot height + margin
    assert raw[OBSTACLE, r[2], c[2]] == 0  # 0.10 m: below the band (floor noise)
    assert (raw[EXPLORATION, r, c] == 1).all()
    assert (raw[m.quality0 : m.trajectory, r[0], c[0]] == 0).all()  # above max_height_m
    occ = m.occupancy().data
    assert occ[r[0], c[0]] == OCCUPIED and occ[r[1], c[1]] == 0


def _lamp_scan(cfg: QualityMapConfig):
    """Small house 90001 (validation range): lamp 20 in a living-room corner, its shade at
    1.29–1.59 m over a 4 cm pole; one frame from 1.4 m away, facing it."""
    scene = generate_scene("small", 90001)
    lamp = next(o for o in scene.objects if o.id == 20)
    shade = max(lamp.boxes_m, key=lambda b: b[2])
    assert 1.25 < shade[2] < RobotConfig().height_m  # hit by the robot, above the camera
    cx, cy = (shade[0] + shade[3]) / 2, (shade[1] + shade[4]) / 2
    x, y = cx + 1.0, cy - 1.0
    assert gt.is_navigable(scene, x, y, 0.3)
    world = SimWorld(scene, WorldConfig())
    world.set_pose(x, y, math.atan2(cy - y, cx - x))
    frame = world.render()
    m = QualityMap(cfg, (x, y))
    pts, ids = project_depth(frame.depth_m, world.intrinsics, frame.T_map_camera, cfg)
    m.update(pts, ids, (x, y))
    grid = m.occupancy()
    # occupied cells on the shade's two faces in view (+x, −y), off the corner's walls (−x,
    # +y of the shade) and the pole (cell centre > 0.1 m from its axis)
    rows, cols = np.nonzero(grid.data == OCCUPIED)
    xy = grid.cell_to_world(np.stack([rows, cols], axis=1))
    inside = (
        (xy[:, 0] > shade[0] + 0.1)
        & (xy[:, 0] < shade[3] + 0.05)
        & (xy[:, 1] > shade[1] - 0.05)
        & (xy[:, 1] < shade[4] - 0.1)
    )
    off_pole = np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) > 0.1
    return int((inside & off_pole).sum())


def test_a_lamp_shade_above_the_camera_is_an_obstacle_in_a_rendered_frame():
    assert _lamp_scan(QualityMapConfig(map_size_m=12.0, global_pool=3)) >= 4
    # the old band (top at the camera height) saw only the pole
    assert (
        _lamp_scan(QualityMapConfig(map_size_m=12.0, global_pool=3, obstacle_max_height_m=1.25))
        == 0
    )
