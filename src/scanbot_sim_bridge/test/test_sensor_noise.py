"""The structured-light depth model and wheel-odometry biases of NoiseConfig, and the named
sensor presets (``sensor_preset``): statistics on walls of known geometry, determinism,
validation, parameter round trips."""

import json
import math
from dataclasses import asdict, replace

import numpy as np
import pytest

from scanbot_common.core.transforms import invert, matrix_to_se2
from scanbot_sim_bridge.config import (
    SENSOR_NAMES,
    CameraConfig,
    NoiseConfig,
    SimBridgeConfig,
    WorldConfig,
    sensor_preset,
)
from scanbot_sim_bridge.core.scene import Pose2D, Room, Scene, SceneObject, generate_scene
from scanbot_sim_bridge.core.world import (
    SimWorld,
    apply_depth_noise,
    depth_edges,
    incidence_angle_deg,
)

H = 2.5
PILLAR_ID = 5


def open_room(x1: float = 8.0, pillar_x: float | None = None) -> Scene:
    """An empty room x 0..x1, y −5..5 (0.2 m walls), optionally a 0.6 m floor-to-ceiling pillar
    whose front face is at x = pillar_x (centred on y = 0)."""
    t = 0.2
    walls = (
        (-t, -5 - t, 0.0, x1 + t, -5.0, H),
        (-t, 5.0, 0.0, x1 + t, 5 + t, H),
        (-t, -5.0, 0.0, 0.0, 5.0, H),
        (x1, -5.0, 0.0, x1 + t, 5.0, H),
    )
    objs = ()
    if pillar_x is not None:
        objs = (
            SceneObject(PILLAR_ID, "shelf", 1, ((pillar_x, -0.3, 0.0, pillar_x + 0.6, 0.3, H),)),
        )
    return Scene(
        wall_height_m=H,
        bounds_m=(-t, -5 - t, x1 + t, 5 + t),
        rooms=(Room(1, "living", (0.0, -5.0, x1, 5.0)),),
        doors=(),
        walls_m=walls,
        objects=objs,
        start=Pose2D(1.0, 0.0, 0.0),
    )


def frames(scene, camera, noise, pose):
    """(ideal frame, noisy frame) from the base pose (x, y, yaw)."""
    out = []
    for nz in (NoiseConfig(), noise):
        world = SimWorld(scene, WorldConfig(camera=camera, noise=nz))
        world.set_pose(*pose)
        out.append(world.render())
    return out


# ------------------------------------------------------------------ presets


def test_preset_numbers_and_names():
    assert SENSOR_NAMES == ("realistic", "ideal")
    cam, nz = sensor_preset("realistic", seed=7)
    assert (cam.min_range_m, cam.max_range_m) == (0.35, 4.0)
    assert replace(cam, min_range_m=0.1, max_range_m=10.0) == CameraConfig()
    assert nz.seed == 7 and nz.enabled and nz.depth_enabled and nz.odom_enabled
    assert (nz.depth_sigma_base_m, nz.depth_sigma_quadratic_per_m, nz.depth_sigma_offset_m) == (
        0.0012, 0.0019, 0.4,
    )  # fmt: skip
    assert (nz.grazing_dropout_start_deg, nz.grazing_dropout_full_deg) == (70.0, 85.0)
    assert (nz.edge_dropout_m, nz.edge_dropout_prob) == (0.1, 0.5)
    assert (nz.odom_linear_sigma, nz.odom_angular_sigma, nz.odom_yaw_drift_radps) == (
        0.02, 0.05, 0.002,
    )  # fmt: skip
    assert (nz.odom_linear_bias, nz.odom_turn_bias) == (0.01, 0.02)
    cam_i, nz_i = sensor_preset("ideal", seed=7)
    assert cam_i == CameraConfig() and nz_i == NoiseConfig(seed=7) and not nz_i.enabled
    with pytest.raises(ValueError, match="realistic, ideal"):
        sensor_preset("kinect")


def test_ideal_is_bit_identical_to_no_noise():
    scene = generate_scene("small", 4)
    cam, nz = sensor_preset("ideal", seed=3)
    a, b = SimWorld(scene, WorldConfig(camera=cam, noise=nz)), SimWorld(scene, WorldConfig())
    for k in range(60):
        ra, rb = a.step(0.5, 0.6 * math.sin(k / 10)), b.step(0.5, 0.6 * math.sin(k / 10))
        np.testing.assert_array_equal(ra.T_odom_base, rb.T_odom_base)
        if k % 20 == 0:
            fa, fb = a.render(), b.render()
            np.testing.assert_array_equal(fa.depth_m, fb.depth_m)
            np.testing.assert_array_equal(fa.instance_ids, fb.instance_ids)


def test_realistic_frames_and_odometry_are_deterministic_for_a_seed():
    scene = generate_scene("small", 4)
    cam, nz = sensor_preset("realistic", seed=11)
    runs = []
    for noise in (nz, nz, replace(nz, seed=12)):
        world = SimWorld(scene, WorldConfig(camera=cam, noise=noise))
        out = []
        for k in range(40):
            r = world.step(0.4, 0.5 * math.cos(k / 8))
            if k % 10 == 0:
                out.append(world.render())
        runs.append((r.T_odom_base, out))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    for f0, f1 in zip(runs[0][1], runs[1][1], strict=True):
        np.testing.assert_array_equal(f0.depth_m, f1.depth_m)
        np.testing.assert_array_equal(f0.instance_ids, f1.instance_ids)
    assert not np.array_equal(runs[0][0], runs[2][0])
    assert not np.array_equal(runs[0][1][0].depth_m, runs[2][1][0].depth_m, equal_nan=True)


# ------------------------------------------------------------------ depth


@pytest.mark.parametrize("z_m", [1.0, 3.0])
def test_realistic_axial_sigma_matches_the_kinect_model(z_m):
    cam, nz = sensor_preset("realistic", seed=int(z_m))
    ideal, noisy = frames(open_room(8.0), cam, nz, (8.0 - z_m, 0.0, 0.0))
    wall = np.abs(ideal.depth_m - z_m) < 1e-4  # the fronto-parallel wall: constant optical depth
    ok = wall & np.isfinite(noisy.depth_m)
    assert wall.sum() > 5000 and ok.sum() > 0.99 * wall.sum(), "a head-on wall keeps its returns"
    err = (noisy.depth_m - ideal.depth_m)[ok].astype(np.float64)
    expected = 0.0012 + 0.0019 * (z_m - 0.4) ** 2  # 1.88 mm at 1 m, 14.04 mm at 3 m
    # std of the sample std ≈ σ/√(2N) < 1 %
    assert abs(np.std(err) / expected - 1.0) < 0.05, (np.std(err), expected)
    assert abs(np.mean(err)) < 4 * expected / math.sqrt(ok.sum())


def test_incidence_angle_from_the_depth_image_matches_the_geometry():
    cam = CameraConfig(width_px=64, height_px=48, hfov_deg=60.0, max_range_m=20.0)
    scene = open_room(8.0)
    world = SimWorld(scene, WorldConfig(camera=cam))
    world.set_pose(6.0, -1.0, math.radians(50.0))
    f = world.render()
    # rays in map: the angle to the far wall's normal (−x) for pixels on that wall
    R = f.T_map_camera[:3, :3]
    intr = world.intrinsics
    u, v = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u, float)], -1)
    d_map = rays @ R.T
    hit = f.T_map_camera[:3, 3] + d_map * f.depth_m[..., None]
    on_wall = np.abs(hit[..., 0] - 8.0) < 1e-3
    truth = np.degrees(np.arccos(np.abs(d_map[..., 0]) / np.linalg.norm(d_map, axis=-1)))
    est = incidence_angle_deg(f.depth_m, intr)
    err = np.abs(est - truth)[on_wall]
    assert on_wall.sum() > 300 and not np.isnan(err).any()
    # exact on the plane (1/z is affine there); only pixels on the creases with the ceiling
    # and the side wall may take the neighbouring surface's normal
    assert np.mean(err < 0.01) > 0.95
    assert np.percentile(err, 90) < 0.01
    # the floor far away is grazing, the wall seen square-on is not
    assert np.nanmin(est) < 40.0 and np.nanmax(est) > 75.0


def test_grazing_surfaces_lose_returns():
    cam = CameraConfig(width_px=64, height_px=64, hfov_deg=8.0, min_range_m=0.35, max_range_m=4.0)
    nz = replace(sensor_preset("realistic", seed=5)[1], edge_dropout_prob=0.0)
    scene = open_room(8.0)
    lost = {}
    for angle in (0.0, 80.0):
        # the centre ray meets the far wall (x = 8) at `angle` incidence 2 m away; at 80° the
        # base is 0.35 m from the wall and the 84° rays are 3.3 m long (< 4 m range)
        a = math.radians(angle)
        ideal, noisy = frames(scene, cam, nz, (8.0 - 2.0 * math.cos(a), -2.0 * math.sin(a), a))
        valid = np.isfinite(ideal.depth_m)
        assert valid.sum() > 0.9 * valid.size
        lost[angle] = float(np.mean(np.isnan(noisy.depth_m[valid])))
        assert (noisy.instance_ids[np.isnan(noisy.depth_m)] == 0).all()
    # ramp 70° → 85°: 80° ± 4° loses ≈ 2/3, head-on nothing
    assert lost[0.0] == 0.0
    assert 0.5 < lost[80.0] < 0.85, lost


def test_grazing_dropout_follows_the_ramp_per_pixel():
    """Lost pixels vs the expected count Σ p(α) from the estimated incidence, on a wide view."""
    cam = CameraConfig(max_range_m=20.0)
    nz = NoiseConfig(seed=2, grazing_dropout_start_deg=60.0, grazing_dropout_full_deg=85.0)
    ideal, noisy = frames(open_room(8.0), cam, nz, (5.0, -3.5, math.radians(40.0)))
    valid = np.isfinite(ideal.depth_m)
    ang = incidence_angle_deg(ideal.depth_m, CameraConfig().intrinsics())
    p = np.clip((np.nan_to_num(ang) - 60.0) / 25.0, 0.0, 1.0)[valid]
    lost = np.isnan(noisy.depth_m[valid])
    assert p.sum() > 500
    assert abs(lost.sum() - p.sum()) < 5 * math.sqrt(np.sum(p * (1 - p))) + 1
    assert not lost[p == 0].any() and lost[p == 1].all()
    # no axial noise configured: the survivors are exact
    np.testing.assert_array_equal(noisy.depth_m[valid][~lost], ideal.depth_m[valid][~lost])


def test_edges_lose_returns():
    # pillar front 1.5 m away, the wall behind it at 3 m: a 100 % depth jump at its sides
    scene = open_room(6.0, pillar_x=4.5)
    cam, nz = sensor_preset("realistic", seed=9)
    ideal, noisy = frames(scene, cam, nz, (3.0, 0.0, 0.0))
    ids, z = ideal.instance_ids, ideal.depth_m
    # the silhouette: horizontal pillar / background neighbours more than 10 % apart (where
    # the pillar stands in front of the floor near its foot the jump is smaller); nothing else
    # in the room (floor, walls, ceiling meet without jumps) may count as an edge
    side = np.zeros(ids.shape, bool)
    change = (ids[:, 1:] == PILLAR_ID) != (ids[:, :-1] == PILLAR_ID)
    change &= np.abs(z[:, 1:] - z[:, :-1]) > 0.1 * np.fmin(z[:, 1:], z[:, :-1])
    side[:, 1:] |= change
    side[:, :-1] |= change
    assert side.sum() > 100
    np.testing.assert_array_equal(depth_edges(z, 0.1), side)
    valid = np.isfinite(z)
    lost_edge = np.mean(np.isnan(noisy.depth_m[side]))
    lost_rest = np.mean(np.isnan(noisy.depth_m[valid & ~side]))
    assert 0.35 < lost_edge < 0.65, lost_edge  # p = 0.5 on both sides of the jump
    assert lost_rest < 0.05, lost_rest  # (the far floor corners are beyond 70° incidence)
    # edges alone, probability 1: every silhouette pixel is lost, and only those
    _, all_edges = frames(scene, cam, NoiseConfig(edge_dropout_m=0.1), (3.0, 0.0, 0.0))
    np.testing.assert_array_equal(np.isnan(all_edges.depth_m) & valid, side)


def test_range_clip_after_noise_and_before_nothing():
    """Noise that carries a pixel out of [min, max] invalidates it (NaN, id 0)."""
    depth = np.full((8, 8), 3.99, np.float32)
    depth[:4] = 0.36
    ids = np.full((8, 8), 4, np.int32)
    nz = NoiseConfig(depth_sigma_base_m=0.05)
    d, i = apply_depth_noise(depth, ids, nz, np.random.default_rng(0), 4.0, min_range_m=0.35)
    bad = np.isnan(d)
    assert bad.any() and (i[bad] == 0).all() and (i[~bad] == 4).all()
    assert np.nanmin(d) >= 0.35 and np.nanmax(d) <= 4.0
    assert np.isfinite(depth).all(), "inputs are not modified"
    with pytest.raises(ValueError, match="intrinsics"):
        apply_depth_noise(depth, ids, NoiseConfig(grazing_dropout_start_deg=70.0),
                          np.random.default_rng(0), 4.0)  # fmt: skip


def _legacy_apply_depth_noise(depth, ids, noise, rng, max_range_m):
    """The model before the structured-light fields (commit a804d93), for reproducibility."""
    depth, ids = depth.copy(), ids.copy()
    valid = np.isfinite(depth)
    d = depth[valid].astype(np.float64)
    sigma = noise.depth_sigma_base_m + noise.depth_sigma_quadratic_per_m * d * d
    d = d + sigma * rng.standard_normal(d.shape)
    depth[valid] = d.astype(np.float32)
    drop = valid & (rng.random(depth.shape) < noise.depth_dropout)
    drop |= valid & ((depth <= 0) | (depth > max_range_m))
    depth[drop] = np.nan
    ids[drop] = 0
    return depth, ids


def test_configurations_without_the_new_fields_reproduce_earlier_frames():
    world = SimWorld(generate_scene("medium", 3), WorldConfig())
    f = world.render()
    nz = NoiseConfig(depth_sigma_base_m=0.002, depth_sigma_quadratic_per_m=0.002,
                     depth_dropout=0.01)  # fmt: skip
    a = apply_depth_noise(f.depth_m, f.instance_ids, nz, np.random.default_rng(4), 10.0)
    b = _legacy_apply_depth_noise(f.depth_m, f.instance_ids, nz, np.random.default_rng(4), 10.0)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


# ------------------------------------------------------------------ odometry


def _drive(noise, v, w, steps):
    world = SimWorld(open_room(8.0), WorldConfig(camera=CameraConfig(width_px=8, height_px=8),
                                                 noise=noise))  # fmt: skip
    world.set_pose(2.0, 0.0, 0.0)
    T0 = world.T_map_base
    for _ in range(steps):
        r = world.step(v, w)
    assert not world.collisions
    return matrix_to_se2(r.T_odom_base), matrix_to_se2(invert(T0) @ r.T_map_base)


def test_odometry_bias_is_a_scale_error_of_distance_and_rotation():
    # straight 2 m: only the distance scales
    (ox, oy, oyaw), (gx, gy, gyaw) = _drive(NoiseConfig(odom_linear_bias=0.05), 0.5, 0.0, 200)
    assert gx == pytest.approx(2.0, abs=1e-6) and ox == pytest.approx(1.05 * gx, rel=1e-9)
    assert abs(oy) < 1e-9 and abs(oyaw) < 1e-12
    # in place, 2.5 rad: only the rotation scales
    (ox, oy, oyaw), (gx, gy, gyaw) = _drive(NoiseConfig(odom_turn_bias=-0.03), 0.0, 1.0, 125)
    assert gyaw == pytest.approx(2.5, abs=1e-6) and oyaw == pytest.approx(0.97 * gyaw, rel=1e-9)
    assert math.hypot(ox, oy) < 1e-9


def test_realistic_odometry_drifts_a_few_percent():
    nz = sensor_preset("realistic", seed=1)[1]
    (ox, _, _), (gx, _, _) = _drive(nz, 0.5, 0.0, 200)
    # +1 % bias; 2 % random per step averages to 0.02/√200 = 0.14 %
    assert ox / gx - 1.0 == pytest.approx(0.01, abs=0.006)
    (_, _, oyaw), (_, _, gyaw) = _drive(nz, 0.0, 1.0, 125)
    # +2 % bias (2.9° on this 143° turn); 5 %/√125 = 0.45 % random, 0.005 rad drift
    assert oyaw / gyaw - 1.0 == pytest.approx(0.02, abs=0.015)


# ------------------------------------------------------------------ configuration


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"depth_sigma_offset_m": -0.4}, "depth_sigma_offset_m"),
        ({"depth_sigma_offset_m": math.nan}, "depth_sigma_offset_m"),
        ({"grazing_dropout_start_deg": -5.0}, "grazing_dropout_start_deg"),
        ({"grazing_dropout_full_deg": 95.0}, "grazing_dropout_full_deg"),
        (
            {"grazing_dropout_start_deg": 80.0, "grazing_dropout_full_deg": 70.0},
            "grazing_dropout_full_deg",
        ),  # fmt: skip
        ({"grazing_dropout_start_deg": math.nan}, "grazing_dropout_start_deg"),
        ({"edge_dropout_m": -0.1}, "edge_dropout_m"),
        ({"edge_dropout_prob": 1.5}, "edge_dropout_prob"),
        ({"edge_dropout_prob": -0.1}, "edge_dropout_prob"),
        ({"odom_linear_bias": 1.0}, "odom_linear_bias"),
        ({"odom_linear_bias": "0.01"}, "odom_linear_bias"),
        ({"odom_turn_bias": math.inf}, "odom_turn_bias"),
        ({"odom_turn_bias": -1.0}, "odom_turn_bias"),
        ({"odom_yaw_drift_radps": math.nan}, "odom_yaw_drift_radps"),
    ],
)
def test_noise_validation_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        NoiseConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, depth, odom",
    [
        ({}, False, False),
        ({"depth_sigma_offset_m": 0.4}, False, False),  # shapes σ, adds none
        ({"grazing_dropout_start_deg": 70.0}, True, False),
        ({"grazing_dropout_full_deg": 80.0, "grazing_dropout_start_deg": 80.0}, True, False),
        ({"edge_dropout_m": 0.1}, True, False),
        ({"edge_dropout_m": 0.1, "edge_dropout_prob": 0.0}, False, False),
        ({"odom_linear_bias": 0.01}, False, True),
        ({"odom_turn_bias": -0.02}, False, True),
    ],
)
def test_enabled_reflects_every_field(kwargs, depth, odom):
    nz = NoiseConfig(**kwargs)
    assert (nz.depth_enabled, nz.odom_enabled, nz.enabled) == (depth, odom, depth or odom)


def test_new_fields_round_trip_as_parameters_and_json():
    cam, nz = sensor_preset("realistic", seed=5)
    cfg = SimBridgeConfig(world=WorldConfig(camera=cam, noise=nz))
    flat = cfg.to_flat()
    for k in ("depth_sigma_offset_m", "grazing_dropout_start_deg", "grazing_dropout_full_deg",
              "edge_dropout_m", "edge_dropout_prob", "odom_linear_bias", "odom_turn_bias"):  # fmt: skip
        assert isinstance(flat[f"noise.{k}"], float)
    assert flat["camera.max_range_m"] == 4.0
    assert SimBridgeConfig.from_flat(flat) == cfg
    assert NoiseConfig(**json.loads(json.dumps(asdict(nz)))) == nz


def _drive_for(world, v, w, seconds):
    for _ in range(round(seconds / world.dt_s)):
        world.step(v, w)


def test_wheel_slip_bursts_move_the_base_less_than_the_odometry_says():
    scene = open_room()
    nz = NoiseConfig(slip_rate_hz=1e6, slip_duration_s=10.0, slip_factor=0.5)
    world = SimWorld(scene, WorldConfig(noise=nz))
    x0 = world.x
    _drive_for(world, 0.4, 0.0, 2.0)
    moved, odo = world.x - x0, world.ox
    assert world.slips == 1
    assert moved == pytest.approx(0.4, rel=0.05) and odo == pytest.approx(0.8, rel=0.05)
    # off (the default): no slip, and the random streams are not touched (same as before)
    a = SimWorld(scene, WorldConfig(noise=replace(sensor_preset("realistic")[1], seed=3)))
    b = SimWorld(scene, WorldConfig(noise=replace(sensor_preset("realistic")[1], seed=3,
                                                  slip_rate_hz=0.0)))  # fmt: skip
    _drive_for(a, 0.4, 0.3, 1.0)
    _drive_for(b, 0.4, 0.3, 1.0)
    assert (a.ox, a.oy, a.oyaw) == (b.ox, b.oy, b.oyaw) and a.slips == 0


def test_a_frozen_camera_delivers_no_frame_for_its_duration():
    scene = open_room()
    world = SimWorld(scene, WorldConfig(noise=NoiseConfig(freeze_rate_hz=1e6,
                                                          freeze_duration_s=1.0)))  # fmt: skip
    assert world.render() is not None, "no time has passed: no freeze yet"
    _drive_for(world, 0.0, 0.0, 0.1)
    assert world.render() is None and world.freezes == 1
    _drive_for(world, 0.0, 0.0, 0.5)
    assert world.render() is None, "still within the 1 s freeze"
    _drive_for(world, 0.0, 0.0, 0.6)
    world.config = replace(world.config, noise=NoiseConfig())  # no new freeze from here on
    assert world.render() is not None


def test_slip_and_freeze_settings_are_validated():
    with pytest.raises(ValueError, match="slip_factor"):
        NoiseConfig(slip_factor=0.0)
    with pytest.raises(ValueError, match="freeze_rate_hz"):
        NoiseConfig(freeze_rate_hz=-1.0)
    with pytest.raises(ValueError, match="slip_duration_s"):
        NoiseConfig(slip_duration_s=float("nan"))
