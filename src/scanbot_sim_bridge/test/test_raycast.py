"""Ray caster: exact against analytic cases, both kernels agree, and pybullet agrees."""

import math

import numpy as np
import pytest

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_common.core.transforms import se2_to_matrix
from scanbot_sim_bridge.config import CameraConfig
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.example_scenes import box_room
from scanbot_sim_bridge.core.pybullet_world import PyBulletWorld
from scanbot_sim_bridge.core.raycast import RayCaster
from scanbot_sim_bridge.core.scene import generate_scene


def cam_pose(x, y, yaw, cam: CameraConfig):
    return se2_to_matrix(x, y, yaw) @ cam.T_base_camera()


def random_poses(scene, cam, n, seed):
    reach = gt.reachable_grid(scene, 0.3)
    cells = np.argwhere(reach.data == 0)
    rng = np.random.default_rng(seed)
    xy = reach.cell_to_world(cells[rng.integers(len(cells), size=n)])
    return np.stack([cam_pose(x, y, rng.uniform(-math.pi, math.pi), cam) for x, y in xy])


def test_centre_pixel_hits_the_wall_and_the_cube_at_known_depths():
    s = box_room()
    cam = CameraConfig(width_px=33, height_px=33, hfov_deg=60, min_range_m=0.0)
    intr = cam.intrinsics()
    rc = RayCaster(s)
    # from (0.5, 1.5) looking +x: the cube's face x = 1.5 is 1.0 m ahead; it is 1 m tall and
    # the camera at 1.25 m looks over it at the wall x = 4 (3.5 m) in the centre row
    depth, ids = rc.render(cam_pose(0.5, 1.5, 0.0, cam), intr)
    assert depth[0, 16, 16] == pytest.approx(3.5, abs=1e-5)
    assert ids[0, 16, 16] == 0
    low = int(np.ceil(intr.cy + intr.fy * (1.25 - 1.0) / 1.0)) + 1  # a row meeting the cube face
    assert depth[0, low, 16] == pytest.approx(1.0, abs=1e-5) and ids[0, low, 16] == 7
    # floor: the bottom row's ray meets z = 0 at t = h / y_n
    yn = (32 - intr.cy) / intr.fy
    d_floor, _ = rc.render(cam_pose(3.5, 0.5, math.pi / 2, cam), intr)
    assert d_floor[0, 32, 16] == pytest.approx(min(1.25 / yn, 2.5), abs=1e-4)


def test_range_limits_give_nan_and_no_id():
    s = box_room()
    cam = CameraConfig(width_px=16, height_px=16, hfov_deg=60)
    depth, ids = RayCaster(s).render(
        cam_pose(0.5, 1.5, 0.0, cam), cam.intrinsics(), min_range_m=0.5, max_range_m=2.0
    )
    bad = ~np.isfinite(depth)
    assert bad.any() and (ids[bad] == 0).all()
    assert np.nanmax(depth) <= 2.0 and np.nanmin(depth) >= 0.5


def test_bad_inputs_raise_value_error():
    rc = RayCaster(box_room())
    intr = CameraIntrinsics.from_fov(8, 8, 60)
    with pytest.raises(ValueError, match="T_world_camera"):
        rc.render(np.full((4, 4), np.nan), intr)
    with pytest.raises(ValueError, match="T_world_camera"):
        rc.render(np.eye(3), intr)
    with pytest.raises(ValueError, match="range"):
        rc.render(np.eye(4), intr, min_range_m=2.0, max_range_m=1.0)
    tilted = cam_pose(1, 1, 0, CameraConfig(tilt_deg=10))
    with pytest.raises(ValueError, match="level"):
        rc.render(tilted, intr, method="level")


@pytest.fixture(scope="module")
def medium():
    return generate_scene("medium", 1)


def test_column_and_per_pixel_kernels_agree(medium):
    cam = CameraConfig(width_px=48, height_px=40, hfov_deg=80)
    poses = random_poses(medium, cam, 12, seed=1)
    rc = RayCaster(medium)
    d1, i1 = rc.render(poses, cam.intrinsics(), method="level")
    d2, i2 = rc.render(poses, cam.intrinsics(), method="general")
    np.testing.assert_array_equal(np.isnan(d1), np.isnan(d2))
    np.testing.assert_allclose(d1, d2, atol=1e-4)
    assert (i1 == i2).mean() > 0.999


@pytest.mark.parametrize("tilt_deg", [0.0, 25.0])
def test_pybullet_and_ray_caster_agree(medium, tilt_deg):
    cam = CameraConfig(width_px=64, height_px=48, hfov_deg=70, tilt_deg=tilt_deg)
    poses = random_poses(medium, cam, 8, seed=2)
    intr = cam.intrinsics()
    d_rc, i_rc = RayCaster(medium).render(poses, intr, cam.min_range_m, cam.max_range_m)
    pw = PyBulletWorld(medium)
    try:
        pb = [pw.render(T, intr, cam.min_range_m, cam.max_range_m) for T in poses]
    finally:
        pw.close()
    d_pb, i_pb = np.stack([p[0] for p in pb]), np.stack([p[1] for p in pb])
    both = np.isfinite(d_rc) & np.isfinite(d_pb)
    assert both.mean() > 0.95
    med = float(np.median(np.abs(d_rc - d_pb)[both]))
    assert med < 0.005, f"median |Δdepth| {med:.4f} m"
    share = float((i_rc == i_pb).mean())
    assert share > 0.97, f"only {share:.3f} of instance ids match"
    assert (i_rc > 0).mean() > 0.02, "the poses should see some objects"
