"""Perception on the simulator's houses (scanbot_sim_bridge core): TSDF completeness with
ground-truth poses, and KISS-ICP on noisy odometry against odometry alone."""

import numpy as np
from scipy.spatial import cKDTree

from scanbot_perception.config import PoseConfig, TSDFConfig
from scanbot_perception.core import metrics
from scanbot_perception.core.cloud import (
    depth_normals,
    depth_to_cloud,
    transform_points,
    voxel_downsample,
)
from scanbot_perception.core.pose import PoseEstimator
from scanbot_perception.core.tsdf import TSDFFusion
from scanbot_sim_bridge.config import NoiseConfig, WorldConfig
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.scene import generate_scene
from scanbot_sim_bridge.core.world import SimWorld


def _frames(world, v_mps, w_radps, seconds, every=5):
    """Step the base with a constant command; a frame every ``every`` steps (10 Hz)."""
    out = []
    for k in range(int(seconds / world.dt_s)):
        world.step(v_mps, w_radps)
        if k % every == 0:
            out.append((world.render(), world.T_map_base, world.T_odom_base))
    return out


def test_tsdf_of_a_simulated_scan_with_gt_poses_is_complete_where_seen():
    scene = generate_scene("small", 0)
    world = SimWorld(scene, WorldConfig())
    frames = _frames(world, 0.0, 0.5, 2 * np.pi / 0.5)  # one full turn on the spot
    cfg = TSDFConfig(voxel_size_m=0.05, block_count=6000)
    fusion = TSDFFusion(cfg)
    seen = []
    for frame, _, _ in frames:
        fusion.integrate(frame.depth_m, world.intrinsics, frame.T_map_camera)
        c = depth_to_cloud(frame.depth_m, world.intrinsics, 0.1, cfg.max_depth_m)
        seen.append(transform_points(frame.T_map_camera, c.points))
    assert fusion.capacity_used < 1.0
    (seen,) = voxel_downsample(np.concatenate(seen), 0.01)
    samples = gt.surface_samples(scene, density_per_m2=400.0, seed=0)
    # the surfaces the camera saw: GT samples with a measured point within 2 cm
    d_seen, _ = cKDTree(seen).query(samples.points, distance_upper_bound=0.02)
    saw = np.isfinite(d_seen)
    assert saw.sum() > 2000, "the turn should see a good part of the room"
    surf = fusion.surface_points()
    d, _ = cKDTree(surf).query(samples.points[saw])
    w = samples.weights_m2[saw]
    sc = float(np.sum(w * (d <= 0.05)) / np.sum(w))
    assert sc >= 0.95, f"SC@5cm on the seen surfaces {sc:.3f} < 0.95"


def test_kiss_icp_on_noisy_odometry_beats_odometry_in_a_simulated_house():
    scene = generate_scene("medium", 3)
    noise = NoiseConfig(
        seed=3,
        depth_sigma_base_m=0.002,
        depth_sigma_quadratic_per_m=0.002,
        depth_dropout=0.01,
        odom_linear_sigma=0.3,
        odom_angular_sigma=0.3,
        odom_yaw_drift_radps=0.03,
    )
    world = SimWorld(scene, WorldConfig(noise=noise))
    frames = _frames(world, 0.0, 0.5, 3.0) + _frames(world, 0.2, 0.25, 12.0)
    est = PoseEstimator(PoseConfig(), world.T_base_camera)
    out = []
    for frame, _, T_odom in frames:
        c = depth_to_cloud(frame.depth_m, world.intrinsics, 0.2, 6.0)
        n = depth_normals(frame.depth_m, world.intrinsics)[c.pixels[:, 0], c.pixels[:, 1]]
        out.append(est.update(T_odom, c.points, n).T_map_base)
    gt_T = np.array([T for _, T, _ in frames])
    odo = np.array([T for _, _, T in frames])
    assert metrics.path_length(gt_T) > 2.0, "the drive should move the robot"
    ate_odo = metrics.ate_rmse(odo, gt_T)
    ate_slam = metrics.ate_rmse(np.array(out), gt_T)
    assert ate_slam < 0.75 * ate_odo, f"ATE slam {ate_slam:.3f} m vs odometry {ate_odo:.3f} m"
