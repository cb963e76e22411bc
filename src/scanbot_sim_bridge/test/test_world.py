"""SimWorld: collisions resolved over long random drives, command validation, odometry, noise."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scanbot_common.core.transforms import invert, matrix_to_se2
from scanbot_sim_bridge.config import (
    CameraConfig,
    NoiseConfig,
    RobotConfig,
    SimBridgeConfig,
    WorldConfig,
)
from scanbot_sim_bridge.core.example_scenes import box_room
from scanbot_sim_bridge.core.scene import generate_scene
from scanbot_sim_bridge.core.world import SimWorld, publish_due, validate_command

SMALL_CAM = CameraConfig(width_px=32, height_px=24)


@pytest.mark.parametrize("split,seed", [("small", 3), ("medium", 5)])
def test_random_drive_never_ends_inside_a_wall_or_object(split, seed):
    world = SimWorld(generate_scene(split, seed), WorldConfig(camera=SMALL_CAM))
    pb = world.pybullet()
    rng = np.random.default_rng(seed)
    worst_own, worst_pb = 0.0, 1.0
    for k in range(1000):
        if k % 25 == 0:  # a new random command every half second, biased forwards
            v, w = rng.uniform(-0.5, 1.0), rng.uniform(-1.5, 1.5)
        world.step(v, w)
        worst_own = max(worst_own, world.penetration_m())
        if k % 5 == 0:  # pybullet's own collision check on the robot cylinder
            pb.set_robot_pose(world.x, world.y, world.yaw)
            worst_pb = min(worst_pb, pb.robot_min_distance_m())
    world.close()
    assert worst_own == 0.0, f"footprint overlapped an obstacle by {worst_own:.4f} m"
    assert worst_pb > -1e-3, f"pybullet found the robot {-worst_pb:.4f} m inside the world"
    assert world.collisions > 0, "a 20 s random drive should touch something (test is alive)"


def test_driving_into_a_wall_slides_and_reports_a_collision():
    world = SimWorld(box_room(with_object=False), WorldConfig(camera=SMALL_CAM))
    world.x, world.y, world.yaw = 3.0, 1.0, math.radians(30)  # towards the wall x = 4
    hits = 0
    for _ in range(150):
        hits += world.step(1.0, 0.0).collided
    assert hits > 0
    assert world.x <= 4.0 - 0.3 + 1e-6
    assert world.y > 1.5, "the base slides along the wall instead of sticking"
    assert world.penetration_m() == 0.0


def test_bad_commands_are_rejected_and_do_not_move_the_robot():
    world = SimWorld(box_room(), WorldConfig(camera=SMALL_CAM))
    before = world.T_map_base.copy()
    for v, w in ((math.nan, 0.0), (0.0, math.inf), ("fast", 0.0), (None, 0.0), (True, 0.0)):
        with pytest.raises(ValueError, match="cmd_vel"):
            world.step(v, w)
    np.testing.assert_array_equal(world.T_map_base, before)
    assert world.steps == 0
    c = validate_command(5.0, -9.0, 1.0, 1.5)
    assert (c.v_mps, c.w_radps, c.clamped) == (1.0, -1.5, True)


def test_limits_and_fixed_step():
    world = SimWorld(box_room(with_object=False), WorldConfig(camera=SMALL_CAM))
    world.x, world.y, world.yaw = 1.0, 1.5, 0.0
    r = world.step(3.0, 0.0)
    assert r.clamped and r.time_s == pytest.approx(0.02)
    assert world.x == pytest.approx(1.0 + 1.0 * 0.02)
    r = world.step(0.0, 10.0)
    assert world.yaw == pytest.approx(1.5 * 0.02)


def test_noise_free_odometry_matches_ground_truth_motion():
    world = SimWorld(generate_scene("small", 1), WorldConfig(camera=SMALL_CAM))
    T0 = world.T_map_base
    for k in range(300):
        r = world.step(0.6, 0.8 * math.sin(k / 30))
    np.testing.assert_allclose(r.T_odom_base, invert(T0) @ r.T_map_base, atol=1e-9)


def test_odometry_noise_is_seeded_and_drifts():
    cfg = WorldConfig(camera=SMALL_CAM, noise=NoiseConfig(seed=3, odom_linear_sigma=0.05,
                      odom_angular_sigma=0.05, odom_yaw_drift_radps=0.01))  # fmt: skip
    scene = generate_scene("small", 1)
    runs = []
    for _ in range(2):
        world = SimWorld(scene, cfg)
        T0 = world.T_map_base
        for _k in range(200):
            r = world.step(0.5, 0.3)
        runs.append((r.T_odom_base, invert(T0) @ r.T_map_base))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    x, y, yaw = matrix_to_se2(invert(runs[0][1]) @ runs[0][0])
    assert math.hypot(x, y) > 1e-3 or abs(yaw) > 1e-3, "noise should make odometry drift"


def test_render_frame_and_depth_noise():
    scene = generate_scene("small", 2)
    clean = SimWorld(scene, WorldConfig(camera=SMALL_CAM)).render()
    assert clean.depth_m.shape == (24, 32) and clean.depth_m.dtype == np.float32
    assert clean.instance_ids.dtype == np.int32
    noisy_cfg = WorldConfig(
        camera=SMALL_CAM,
        noise=NoiseConfig(seed=1, depth_sigma_base_m=0.01, depth_sigma_quadratic_per_m=0.002,
                          depth_dropout=0.2),
    )  # fmt: skip
    a = SimWorld(scene, noisy_cfg).render()
    b = SimWorld(scene, noisy_cfg).render()
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    dropped = np.isnan(a.depth_m) & np.isfinite(clean.depth_m)
    assert 0.1 < dropped.sum() / np.isfinite(clean.depth_m).sum() < 0.3
    both = np.isfinite(a.depth_m) & np.isfinite(clean.depth_m)
    err = (a.depth_m - clean.depth_m)[both]
    assert 0.005 < np.std(err) < 0.2 and (a.instance_ids[np.isnan(a.depth_m)] == 0).all()


def test_pybullet_renderer_option_matches_the_ray_caster():
    scene = generate_scene("small", 2)
    rc = SimWorld(scene, WorldConfig(camera=SMALL_CAM)).render()
    world = SimWorld(scene, WorldConfig(camera=SMALL_CAM, renderer="pybullet"))
    pb = world.render()
    world.close()
    both = np.isfinite(rc.depth_m) & np.isfinite(pb.depth_m)
    assert np.median(np.abs(rc.depth_m - pb.depth_m)[both]) < 0.005


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: CameraConfig(width_px=0), "width_px"),
        (lambda: CameraConfig(hfov_deg=180), "hfov_deg"),
        (lambda: CameraConfig(min_range_m=5.0, max_range_m=1.0), "max_range_m"),
        (lambda: RobotConfig(radius_m=-1), "radius_m"),
        (lambda: RobotConfig(max_substep_m=0.5), "max_substep_m"),
        (lambda: NoiseConfig(depth_dropout=1.5), "depth_dropout"),
        (lambda: WorldConfig(renderer="opengl"), "renderer"),
        (lambda: SimBridgeConfig(split="huge"), "split"),
        (lambda: SimBridgeConfig(real_time_factor=0.0), "real_time_factor"),
        (lambda: SimBridgeConfig(camera_rate_hz=100.0), "camera_rate_hz"),
        (lambda: SimBridgeConfig(diagnostics_rate_hz=60.0), "diagnostics_rate_hz"),
        (lambda: SimBridgeConfig.from_flat({"camera.colour": 1}), "colour"),
        (lambda: SimBridgeConfig.from_flat({"bogus": 1}), "bogus"),
    ],
)
def test_config_validation_names_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_flat_parameters_round_trip():
    cfg = SimBridgeConfig(
        split="medium", seed=4, world=WorldConfig(camera=CameraConfig(tilt_deg=10))
    )
    assert SimBridgeConfig.from_flat(cfg.to_flat()) == cfg


def test_camera_poses_match_the_world_camera():
    world = SimWorld(generate_scene("small", 0), WorldConfig(camera=CameraConfig(tilt_deg=15)))
    from scanbot_sim_bridge.core.world import camera_poses

    T = camera_poses([[world.x, world.y, world.yaw]], world.config.camera)
    np.testing.assert_allclose(T[0], world.T_map_camera, atol=1e-12)
    with pytest.raises(ValueError, match="base_poses"):
        camera_poses([[0.0, math.nan, 0.0]], world.config.camera)


def test_set_pose_checks_the_footprint():
    world = SimWorld(box_room(), WorldConfig(camera=SMALL_CAM))
    world.set_pose(3.5, 2.5, 1.0)
    assert (world.x, world.y) == (3.5, 2.5)
    np.testing.assert_array_equal(world.T_odom_base, np.eye(4))
    for bad in ((2.0, 1.5, 0.0), (0.1, 1.5, 0.0), (math.nan, 1.0, 0.0)):
        with pytest.raises(ValueError, match="set_pose"):
            world.set_pose(*bad)
    assert (world.x, world.y) == (3.5, 2.5)


def test_publish_due_keeps_the_mean_rate_when_it_does_not_divide_the_sim_rate():
    due = [n for n in range(1, 101) if publish_due(n, 4.0, 50.0)]
    assert due == [13, 25, 38, 50, 63, 75, 88, 100]  # 4 Hz exactly, not every 12 (4.17 Hz)
    assert [n for n in range(1, 21) if publish_due(n, 10.0, 50.0)] == [5, 10, 15, 20]
    assert all(publish_due(n, 50.0, 50.0) for n in range(1, 10))
    for bad in ((0, 4.0, 50.0), (1, 0.0, 50.0), (1, 60.0, 50.0)):
        with pytest.raises(ValueError):
            publish_due(*bad)


@given(
    st.floats(0.1, 100.0, allow_nan=False),
    st.sampled_from([20.0, 50.0, 100.0, 120.0]),
    st.integers(1, 3000),
)
def test_publish_due_count_and_spacing(rate, sim_rate, n_steps):
    rate = min(rate, sim_rate)
    due = np.array([n for n in range(1, n_steps + 1) if publish_due(n, rate, sim_rate)])
    expected = n_steps * rate / sim_rate
    assert abs(len(due) - expected) <= 1.0  # the mean rate is the configured one
    if len(due) > 1:  # intervals are the two integers around sim_rate / rate
        gaps = np.diff(due)
        assert gaps.max() - gaps.min() <= 1
        assert math.floor(sim_rate / rate + 1e-6) <= gaps.min() + 1e-9
        assert gaps.max() <= math.ceil(sim_rate / rate - 1e-6)
