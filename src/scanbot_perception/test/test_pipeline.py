"""The shared per-frame chain: each stage takes its own depth range; output in the map frame."""

import numpy as np
import pytest
from synthetic import MOUNT, base_pose, render

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.config import CloudConfig, PoseConfig, TSDFConfig
from scanbot_perception.core.pipeline import PerceptionPipeline

INTR = CameraIntrinsics.from_fov(80, 60, 60.0)
ROOM = ((-3.0, -2.5, 0.0), (3.0, 2.5, 2.5))
BOXES = [((1.5, -2.5, 0), (2.5, -1.8, 0.9))]


def test_external_pose_frame_lands_in_the_map_frame_within_the_cloud_range():
    p = PerceptionPipeline(MOUNT, PoseConfig(mode="external"), TSDFConfig(block_count=2000),
                           cloud_cfg=CloudConfig(min_depth_m=0.1, max_depth_m=2.0))  # fmt: skip
    T = base_pose(0.3, -1.0, -0.4)  # facing the box, 1.5 m away
    depth, ids = render(INTR, T @ MOUNT, ROOM, BOXES, 6.0)
    assert (ids > 0).any()
    out = p.process(depth, INTR, T, ids)
    np.testing.assert_allclose(out.estimate.T_map_base, T)
    np.testing.assert_allclose(out.T_map_camera, T @ MOUNT)
    assert len(out.points_map) == len(out.instances) > 100
    # every point is on the room's walls/floor/box (map frame) and nearer than 2 m axially
    lo, hi = np.array(ROOM[0]) - 0.01, np.array(ROOM[1]) + 0.01
    assert ((out.points_map >= lo) & (out.points_map <= hi)).all()
    cam = np.linalg.inv(out.T_map_camera)
    z = out.points_map @ cam[:3, :3].T[:, 2] + cam[2, 3]
    assert z.max() < 2.0 and z.min() > 0.1 and np.isfinite(depth).sum() > len(z)
    assert set(np.unique(out.instances)) <= set(np.unique(ids)) and (out.instances > 0).any()
    assert p.frames == 1 and p.tsdf.blocks_used > 0 and len(p.objects) > 0


def test_odometry_modes_need_a_frame_that_fits_the_camera():
    p = PerceptionPipeline(MOUNT, PoseConfig(mode="odometry"), TSDFConfig(block_count=500))
    with pytest.raises(ValueError):
        p.process(np.ones((10, 10), np.float32), INTR, np.eye(4))
    assert p.frames == 0
