"""KISS-ICP on odometry: input guards (SIGABRT is uncatchable, so these must hold), modes,
and ICP beating noisy odometry on an analytic room."""

import math

import numpy as np
import pytest
from synthetic import MOUNT, base_pose, render

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.config import PoseConfig
from scanbot_perception.core import metrics, pose
from scanbot_perception.core.cloud import depth_normals, depth_to_cloud

INTR = CameraIntrinsics.from_fov(80, 60, 60.0)
ROOM = ((-3.0, -2.5, 0.0), (3.0, 2.5, 2.5))
BOXES = [
    ((1.5, -2.5, 0), (2.5, -1.8, 0.9)),
    ((-3, 1.0, 0), (-2.2, 2.0, 1.8)),
    ((0.2, 0.8, 0), (0.8, 1.4, 0.75)),
    ((-1.0, -1.2, 0), (-0.6, -0.8, 1.1)),
    ((2.4, 1.0, 0), (3.0, 2.5, 2.0)),
]


def _frame(T_map_base):
    depth, _ = render(INTR, T_map_base @ MOUNT, ROOM, BOXES, 6.0)
    c = depth_to_cloud(depth, INTR, 0.1, 6.0)
    return c.points, depth_normals(depth, INTR)[c.pixels[:, 0], c.pixels[:, 1]]


def _started():
    est = pose.PoseEstimator(PoseConfig(), MOUNT)
    T0 = base_pose(-1.5, -1.5, 0.3)
    est.update(T0, *_frame(T0))
    return est, T0


@pytest.mark.parametrize(
    "name, points",
    [
        ("empty", np.zeros((0, 3))),
        ("one point", np.array([[0.0, 0.0, 1.0]])),
        ("five points", np.random.default_rng(0).normal(0, 1, (5, 3)) + [0, 0, 2]),
        ("all NaN", np.full((500, 3), np.nan)),
        ("all inf", np.full((500, 3), np.inf)),
        ("constant", np.tile([[0.1, 0.2, 1.5]], (5000, 1))),
        (
            "a line",
            np.column_stack([np.linspace(-1, 1, 3000), np.zeros(3000), np.full(3000, 2.0)]),
        ),
        ("out of range", np.random.default_rng(1).uniform(50, 100, (3000, 3))),
    ],
)
def test_guards_keep_odometry_and_flag_degraded(name, points):
    est, T0 = _started()
    T1 = T0 @ base_pose(0.1, 0.0, 0.05)
    out = est.update(T1, points, None)
    assert out.degraded, f"{name}: expected a degraded pose"
    assert out.reason in (pose.TOO_FEW_POINTS, pose.TOO_SMALL_EXTENT)
    np.testing.assert_allclose(out.T_map_base, T1, atol=1e-9)
    # the estimator keeps working afterwards
    T2 = T1 @ base_pose(0.1, 0.0, 0.0)
    again = est.update(T2, *_frame(T2))
    assert np.linalg.norm(again.T_map_base[:3, 3] - T2[:3, 3]) < 0.05


def test_a_single_wall_is_degenerate_and_icp_cannot_slide_along_it():
    est = pose.PoseEstimator(PoseConfig(), MOUNT)
    room = ((-10.0, -10.0, -10.0), (2.2, 10.0, 10.0))  # only the wall x = 2.2 is in range

    def wall(T):
        depth, _ = render(INTR, T @ MOUNT, room, (), 6.0)
        c = depth_to_cloud(depth, INTR, 0.1, 6.0)
        return c.points, depth_normals(depth, INTR)[c.pixels[:, 0], c.pixels[:, 1]]

    T0 = base_pose(0.2, 0.0, 0.0)
    est.update(T0, *wall(T0))
    # true motion 0 but odometry says 0.1 m along the wall (y): ICP must not undo it from
    # structure it cannot see, and the frame is flagged
    out = est.update(T0 @ base_pose(0.0, 0.1, 0.0), *wall(T0))
    assert out.degraded and out.reason == pose.DEGENERATE
    assert out.T_map_base[1, 3] == pytest.approx(0.1, abs=1e-6)
    assert out.T_map_base[0, 3] == pytest.approx(0.2, abs=0.02)  # the constrained direction


def test_rejects_large_corrections_and_keeps_them_out_of_the_map():
    # odometry says 5 cm more than the robot moved; ICP finds the truth, but a correction
    # above max_correction_m is refused: odometry is kept and the frame flagged
    cfg = PoseConfig(max_correction_m=0.01, min_constraint_ratio=0.0)
    est = pose.PoseEstimator(cfg, MOUNT)
    T0 = base_pose(-1.5, -1.5, 0.3)
    est.update(T0, *_frame(T0))
    map_before = len(est.icp.local_map.point_cloud())
    true1 = T0 @ base_pose(0.10, 0.0, 0.0)
    odo1 = T0 @ base_pose(0.15, 0.0, 0.0)
    out = est.update(odo1, *_frame(true1))
    assert out.degraded and out.reason == pose.CORRECTION_TOO_LARGE
    assert out.correction_m > 0.03  # ICP did see the 5 cm
    np.testing.assert_allclose(out.T_map_base, odo1, atol=1e-9)
    assert len(est.icp.local_map.point_cloud()) >= map_before
    # with the default limit the same correction is accepted
    est2 = pose.PoseEstimator(PoseConfig(min_constraint_ratio=0.0), MOUNT)
    est2.update(T0, *_frame(T0))
    ok = est2.update(odo1, *_frame(true1))
    assert not ok.degraded and ok.icp_used and ok.correction_m == pytest.approx(out.correction_m)


def test_external_and_odometry_modes():
    ext = pose.PoseEstimator(PoseConfig(mode="external"), MOUNT)
    T = base_pose(1.0, 2.0, 0.5)
    assert ext.update_external(T).T_map_base is not T
    np.testing.assert_array_equal(ext.update_external(T).T_map_base, T)
    with pytest.raises(ValueError, match="external"):
        ext.update(T, np.zeros((300, 3)))
    with pytest.raises(ValueError, match="T_map_base"):
        ext.update_external(np.full((4, 4), np.nan))
    odo = pose.PoseEstimator(PoseConfig(mode="odometry"), MOUNT)
    odo.update(base_pose(0, 0, 0), *_frame(base_pose(0, 0, 0)))
    out = odo.update(base_pose(0.3, 0, 0.1), *_frame(base_pose(0, 0, 0)))
    np.testing.assert_allclose(out.T_map_base, base_pose(0.3, 0, 0.1), atol=1e-12)


def test_blend_and_planar_merge():
    a, b = base_pose(0, 0, 0), base_pose(1.0, 2.0, 0.4)
    np.testing.assert_allclose(pose.blend(a, b, 1.0), b, atol=1e-12)
    np.testing.assert_allclose(pose.blend(a, b, 0.5)[:2, 3], [0.5, 1.0])
    assert pose.yaw_of(pose.blend(a, b, 0.5)) == pytest.approx(0.2)
    tilted = b.copy()
    tilted[2, 3] = 0.3
    m = pose.planar_merge(tilted, a)
    assert m[2, 3] == 0 and pose.yaw_of(m) == pytest.approx(0.4)


def _loop_trajectory():
    gt, (x, y, yaw) = [], (-1.5, -1.5, 0.0)
    for wx, wy in [(1.5, -1.3), (1.6, 1.5), (-1.5, 1.5), (-1.5, -1.5)]:
        while math.hypot(wx - x, wy - y) >= 0.15:
            target = math.atan2(wy - y, wx - x)
            dyaw = (target - yaw + math.pi) % (2 * math.pi) - math.pi
            if abs(dyaw) > 0.25:
                yaw += 0.25 * np.sign(dyaw)
            else:
                yaw = target
                x, y = x + 0.15 * math.cos(yaw), y + 0.15 * math.sin(yaw)
            gt.append(base_pose(x, y, yaw))
    return np.array(gt)


def noisy_odometry(gt: np.ndarray, seed: int = 0, turn_scale_sigma: float = 0.05) -> np.ndarray:
    """Wheel odometry along ``gt``: 5 % distance noise, lateral slip, a yaw error per turn
    (random scale error of σ ``turn_scale_sigma``, or a fixed 5 % when 0) and 0.05 rad/m."""
    rng = np.random.default_rng(seed)
    odo = [gt[0]]
    for a, b in zip(gt[:-1], gt[1:], strict=True):
        d = np.linalg.inv(a) @ b
        dx, dyaw = d[0, 3], math.atan2(d[1, 0], d[0, 0])
        fwd, side = dx * (1 + rng.normal(0, 0.05)), rng.normal(0, 0.01) * abs(dx)
        scale = 1 + (rng.normal(0, turn_scale_sigma) if turn_scale_sigma > 0 else 0.05)
        noisy = base_pose(fwd, side, dyaw * scale + rng.normal(0, 0.005) + 0.05 * abs(dx))
        odo.append(odo[-1] @ noisy)
    return np.array(odo)


def test_icp_beats_noisy_odometry_on_a_loop():
    gt = _loop_trajectory()
    odo = noisy_odometry(gt)
    est = pose.PoseEstimator(PoseConfig(), MOUNT)
    out = np.array([est.update(o, *_frame(g)).T_map_base for g, o in zip(gt, odo, strict=True)])
    ate_odo, ate_slam = metrics.ate_rmse(odo, gt), metrics.ate_rmse(out, gt)
    assert ate_slam < 0.5 * ate_odo, f"ATE slam {ate_slam:.3f} m vs odometry {ate_odo:.3f} m"
    assert ate_slam < 0.01 * metrics.path_length(gt)


def test_metrics_on_known_trajectories():
    gt = np.array([base_pose(0.1 * i, 0, 0) for i in range(50)])
    shifted = np.array([base_pose(0.1 * i + 1.0, 0.5, 0) for i in range(50)])
    assert metrics.ate_rmse(shifted, gt) == pytest.approx(0.0, abs=1e-9)  # aligned away
    noisy = gt.copy()
    noisy[::2, 1, 3] += 0.1
    noisy[1::2, 1, 3] -= 0.1
    assert metrics.ate_rmse(noisy, gt) == pytest.approx(0.1, abs=1e-3)
    assert metrics.path_length(gt) == pytest.approx(4.9)
    t, r = metrics.rpe(gt, gt, 1.0)
    assert t == pytest.approx(0.0) and r == pytest.approx(0.0)
