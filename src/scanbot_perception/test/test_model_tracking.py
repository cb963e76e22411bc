"""Frame-to-model tracking against the TSDF and the planar Kalman filter that fuses it with
odometry (mode 'odometry_model')."""

import math

import numpy as np
import pytest
from synthetic import MOUNT, base_pose, render
from test_pose import BOXES, INTR, ROOM, _loop_trajectory, noisy_odometry

from scanbot_common.core import transforms
from scanbot_perception.config import PoseConfig, TSDFConfig
from scanbot_perception.core import metrics
from scanbot_perception.core.model_tracking import FrameToModelTracker, PlanarFilter, se2_of
from scanbot_perception.core.pipeline import PerceptionPipeline
from scanbot_perception.core.pose import LOW_FITNESS, TRACKING_FAILED, PoseEstimator
from scanbot_perception.core.tsdf import TSDFFusion


def _depth(T_map_base):
    return render(INTR, T_map_base @ MOUNT, ROOM, BOXES, 6.0)[0]


def _model(poses):
    tsdf = TSDFFusion(TSDFConfig(voxel_size_m=0.03, block_count=4000))
    for T in poses:
        tsdf.integrate(_depth(T), INTR, T @ MOUNT)
    return tsdf


def test_tracking_recovers_a_known_perturbation_of_a_rendered_frame():
    views = [base_pose(-1.5, -1.0, a) for a in (0.0, 0.4, 0.8)]
    tsdf = _model(views)
    truth = base_pose(-1.4, -0.95, 0.5)
    tracker = FrameToModelTracker(PoseConfig(mode="odometry_model"))
    for dx, dy, dyaw in ((0.06, -0.04, 0.03), (-0.05, 0.05, -0.04)):
        pred = truth @ transforms.se2_to_matrix(dx, dy, dyaw)
        reg = tracker.register(tsdf, _depth(truth), INTR, pred @ MOUNT)
        assert reg.T_map_camera is not None, reg.reason
        assert reg.fitness > 0.5 and reg.model_share > 0.5
        found = reg.T_map_camera @ transforms.invert(MOUNT)
        err_before = np.linalg.norm(se2_of(pred)[:2] - se2_of(truth)[:2])
        err_after = np.linalg.norm(se2_of(found)[:2] - se2_of(truth)[:2])
        yaw_after = abs(transforms.wrap_angle(se2_of(found)[2] - se2_of(truth)[2]))
        # back to within the model's own accuracy: the 3 cm TSDF's surfaces sit up to a voxel
        # off the true ones (measured on this room: wall +1.0 cm, wall −2.4 cm, floor −3 cm)
        assert err_before > 0.06 and err_after < 0.015, (err_before, err_after)
        assert yaw_after < 0.012 < abs(dyaw), yaw_after


def test_an_empty_model_or_an_empty_frame_fails_with_a_reason():
    tracker = FrameToModelTracker(PoseConfig(mode="odometry_model"))
    empty = TSDFFusion(TSDFConfig(voxel_size_m=0.03, block_count=100))
    T = base_pose(0, 0, 0) @ MOUNT
    reg = tracker.register(empty, _depth(base_pose(0, 0, 0)), INTR, T)
    assert reg.T_map_camera is None and reg.reason == "no_model"
    nothing = np.full((INTR.height, INTR.width), np.nan)
    reg = tracker.register(_model([base_pose(0, 0, 0)]), nothing, INTR, T)
    assert reg.T_map_camera is None and reg.reason == "no_depth"


def test_the_filter_weighs_a_registration_by_the_pose_uncertainty():
    cfg = PoseConfig(mode="odometry_model")
    f = PlanarFilter(cfg)
    pred = base_pose(1.0, 2.0, 0.3)
    meas = base_pose(1.03, 2.0, 0.31)
    # no uncertainty yet: the registration moves nothing
    T, _, ok = f.update(pred, meas)
    assert ok and np.allclose(se2_of(T), se2_of(pred), atol=1e-3)
    # after 20 m and ten full turns of odometry the pose is uncertain: the registration wins
    for _ in range(200):
        f.predict(transforms.se2_to_matrix(0.1, 0.0, 2 * math.pi / 20))
    T, _, ok = f.update(pred, meas)
    assert ok and abs(T[0, 3] - 1.03) < 0.008 and abs(se2_of(T)[2] - 0.31) < 0.002
    assert f.P[0, 0] < 0.03**2  # the covariance shrank
    # a registration far outside the uncertainty is gated
    T, d2, ok = f.update(pred, base_pose(2.0, 2.0, 0.3))
    assert not ok and d2 > cfg.model_gate_chi2 and np.array_equal(T, pred)


def test_a_direction_the_structure_leaves_free_is_not_corrected():
    f = PlanarFilter(PoseConfig(mode="odometry_model"))
    f.P[:3, :3] = np.diag([0.1**2, 0.1**2, 0.05**2])  # (the bias states keep their prior)
    pred = base_pose(0.0, 0.0, 0.0)
    # a wall along base x: the registration's x says nothing, its y does
    T, _, ok = f.update(pred, base_pose(0.08, 0.08, 0.0), weak_base=np.array([1.0, 0.0, 0.0]))
    assert ok and abs(T[0, 3]) < 0.005 and T[1, 3] > 0.07


def test_update_model_flags_failures_and_keeps_odometry():
    est = PoseEstimator(PoseConfig(mode="odometry_model"), MOUNT)
    T0 = base_pose(0, 0, 0)
    est.update_model(T0, lambda pred: pytest.fail("no registration on the first frame"))
    T1 = base_pose(0.1, 0, 0)
    from scanbot_perception.core.model_tracking import Registration

    e = est.update_model(T1, lambda pred: Registration(None, 0.0, 0.0, "render: empty"))
    # one failed registration 0.1 m into the drive: odometry kept, the pose still certain
    assert not e.degraded and e.reason == TRACKING_FAILED and np.allclose(e.T_map_base, T1)
    e = est.update_model(base_pose(0.2, 0, 0),
                         lambda pred: Registration(pred @ MOUNT, 0.1, 0.9))  # fmt: skip
    assert not e.degraded and e.reason == LOW_FITNESS
    # 30 m more on odometry alone (σ grows by the odometry's noise model, 3 % of each
    # 0.1 m increment): past 5 cm → degraded
    for k in range(300):
        e = est.update_model(base_pose(0.3 + 0.1 * k, 0, 0),
                             lambda pred: Registration(None, 0.0, 0.0, "render: empty"))  # fmt: skip
    assert e.degraded and e.reason == TRACKING_FAILED
    with pytest.raises(ValueError, match="update_model"):
        est.update(T1)
    with pytest.raises(ValueError, match="mode is 'odometry_icp'"):
        PoseEstimator(PoseConfig(), MOUNT).update_model(T0, lambda p: None)


def _slip_drive(cfg):
    """20 frames of 0.1 m along x; in frames 5–9 the base moves 0.03 m while the wheels
    report 0.1 m (a slip burst, factor 0.3); registrations report the true pose."""
    from scanbot_perception.core.model_tracking import Registration

    est = PoseEstimator(cfg, MOUNT)
    x_true = x_odo = 0.0
    est.update_model(base_pose(0, 0, 0), lambda pred: None)
    flags = []
    for k in range(20):
        x_odo += 0.1
        x_true += 0.03 if 5 <= k < 10 else 0.1
        truth = base_pose(x_true, 0, 0)
        e = est.update_model(base_pose(x_odo, 0, 0),
                             lambda pred, t=truth: Registration(t @ MOUNT, 0.9, 0.9))  # fmt: skip
        flags.append(e.degraded)
    return abs(e.T_map_base[0, 3] - x_true), flags


def test_a_wheel_slip_burst_is_corrected_once_registrations_agree_on_it():
    err, flags = _slip_drive(PoseConfig(mode="odometry_model"))
    assert err < 0.02, err
    assert any(flags[5:12]), "the slip is reported as degraded while the filter catches up"
    assert not any(flags[:5]) and not flags[-1], flags
    # the old filter (no inflation on a rejection, no doubt state) keeps every later
    # registration gated out; the doubt state alone corrects it too
    err_old, _ = _slip_drive(PoseConfig(mode="odometry_model", model_reject_inflation=0.0,
                                        model_doubt_search_steps=0))  # fmt: skip
    assert err_old > 0.25, err_old
    err_doubt, _ = _slip_drive(PoseConfig(mode="odometry_model", model_reject_inflation=0.0))
    assert err_doubt < 0.02, err_doubt


def test_a_single_wild_registration_does_not_move_the_pose():
    from scanbot_perception.core.model_tracking import Registration

    est = PoseEstimator(PoseConfig(mode="odometry_model"), MOUNT)
    est.update_model(base_pose(0, 0, 0), lambda pred: None)
    for k in range(1, 6):
        T = base_pose(0.1 * k, 0, 0)
        wild = base_pose(0.1 * k + (0.5 if k == 3 else 0.0), 0.0, 0.0)
        e = est.update_model(T, lambda pred, w=wild: Registration(w @ MOUNT, 0.9, 0.9))
        assert abs(e.T_map_base[0, 3] - 0.1 * k) < 0.01, (k, e.T_map_base[0, 3])


def test_two_wild_registrations_that_disagree_do_not_move_the_pose():
    from scanbot_perception.core.model_tracking import Registration

    est = PoseEstimator(PoseConfig(mode="odometry_model"), MOUNT)
    est.update_model(base_pose(0, 0, 0), lambda pred: None)
    offsets = {3: (0.4, 0.0), 4: (0.0, -0.4), 5: (-0.4, 0.3)}  # one wild story per frame
    for k in range(1, 9):
        T = base_pose(0.1 * k, 0, 0)
        dx, dy = offsets.get(k, (0.0, 0.0))
        wild = base_pose(0.1 * k + dx, dy, 0.0)
        e = est.update_model(T, lambda pred, w=wild: Registration(w @ MOUNT, 0.9, 0.9))
        assert abs(e.T_map_base[0, 3] - 0.1 * k) < 0.01 and abs(e.T_map_base[1, 3]) < 0.01, k


def test_model_tracking_beats_noisy_odometry_on_a_loop():
    gt = _loop_trajectory()
    odo = noisy_odometry(gt, turn_scale_sigma=0.0)
    # the filter is told this odometry's noise (5 % of each turn, 0.05 rad per metre)
    cfg = PoseConfig(mode="odometry_model", odom_yaw_sigma_per_rad=0.07, odom_yaw_sigma_per_m=0.05,
                     odom_sigma_per_m=0.05)  # fmt: skip
    pipe = PerceptionPipeline(MOUNT, cfg,
                              TSDFConfig(voxel_size_m=0.03, block_count=4000))  # fmt: skip
    out = np.array([pipe.process(_depth(g), INTR, o).estimate.T_map_base
                    for g, o in zip(gt, odo, strict=True)])  # fmt: skip
    ate_odo, ate = metrics.ate_rmse(odo, gt), metrics.ate_rmse(out, gt)
    assert ate < 0.5 * ate_odo, f"ATE model {ate:.3f} m vs odometry {ate_odo:.3f} m"
    assert ate < 0.01 * metrics.path_length(gt)


def test_pose_config_checks_the_tracking_parameters():
    with pytest.raises(ValueError, match="model_min_fitness"):
        PoseConfig(model_min_fitness=1.5)
    with pytest.raises(ValueError, match="model_sigma_xy_m"):
        PoseConfig(model_sigma_xy_m=0.0)
    with pytest.raises(ValueError, match="model_reject_inflation"):
        PoseConfig(model_reject_inflation=-1.0)
    with pytest.raises(ValueError, match="model_degraded_sigma_m"):
        PoseConfig(model_degraded_sigma_m=0.0)
    with pytest.raises(ValueError, match="mode"):
        PoseConfig(mode="icp")


def test_surface_of_blocks_is_open3ds_surface_with_normals_that_face_the_camera():
    tsdf = _model([base_pose(-1.5, -1.0, a) for a in (0.0, 0.8, 1.6)])
    pts, nrm, keys = tsdf.surface_of_blocks()
    ref = tsdf.surface_points().astype(np.float64)
    assert len(pts) == len(ref) > 1000
    from scipy.spatial import cKDTree

    assert cKDTree(ref).query(pts)[0].max() < 1e-5  # the same points
    # the floor's normals point up (free space above it), the wall y = 2.5 has y normals
    floor = np.abs(pts[:, 2]) < 0.05
    wall = np.abs(pts[:, 1] - 2.5) < 0.04
    assert np.nanmedian(nrm[floor, 2]) > 0.9 and np.nanmedian(np.abs(nrm[wall, 1])) > 0.9
    # each point's block contains it (a crossing toward +x/+y/+z may end one voxel outside)
    block_m = tsdf.cfg.block_resolution * tsdf.cfg.voxel_size_m
    rel = pts / block_m - keys
    assert rel.min() >= -1e-9 and rel.max() <= 1.0 + 1.0 / tsdf.cfg.block_resolution + 1e-9
    some = np.unique(keys, axis=0)[:5]
    p5, _, k5 = tsdf.surface_of_blocks(some)
    assert len(p5) == sum(int((keys == k).all(axis=1).sum()) for k in some)


def test_the_incremental_model_equals_a_fresh_read():
    views = [base_pose(-1.5, -1.0, a) for a in (0.0, 0.5, 1.0, 1.5, 2.0)]
    tsdf = TSDFFusion(TSDFConfig(voxel_size_m=0.03, block_count=4000))
    cfg = PoseConfig(mode="odometry_model", model_refresh_frames=1)
    tracker = FrameToModelTracker(cfg)
    for T in views:
        tsdf.integrate(_depth(T), INTR, T @ MOUNT)
        tracker._refresh(tsdf, (-1.5, -1.0))
    fresh = FrameToModelTracker(cfg)
    fresh._refresh(tsdf, (-1.5, -1.0))
    a = tracker._model_pts[np.lexsort(tracker._model_pts.T)]
    b = fresh._model_pts[np.lexsort(fresh._model_pts.T)]
    np.testing.assert_allclose(a, b, atol=1e-9)


@pytest.mark.parametrize("skip", [True, False])
def test_a_frame_the_gate_rejects_is_kept_out_of_the_maps(skip):
    """Odometry claims 0.1 m the base did not drive: the registration (the true pose) is gated
    out, and the frame — at the wrong, predicted pose — is not fused (unless told to)."""
    cfg = PoseConfig(
        mode="odometry_model",
        model_skip_gated_frames=skip,
        model_reject_inflation=0.0,
        model_refresh_frames=1,
        model_doubt_search_steps=0,
    )  # fmt: skip (the doubt state keeps it out too)
    pipe = PerceptionPipeline(MOUNT, cfg, TSDFConfig(voxel_size_m=0.03, block_count=4000))
    for a in (0.0, 0.4, 0.8):  # a model from a turn on the spot
        pipe.process(_depth(base_pose(-1.5, -1.0, a)), INTR, base_pose(-1.5, -1.0, a))
    frames = pipe.tsdf.frames
    out = pipe.process(_depth(base_pose(-1.4, -0.95, 0.5)), INTR, base_pose(-1.3, -0.95, 0.5))
    assert out.estimate.reason == "correction_too_large"
    assert out.fused is not skip and (len(out.points_map) == 0) is skip
    assert pipe.tsdf.frames == frames + (0 if skip else 1)
    assert pipe.frames == 4, "a skipped frame still counts as a processed frame"


@pytest.mark.parametrize("steps", [0, 3])
def test_a_heading_lost_to_a_slipping_turn_is_found_by_the_yaw_search(steps):
    """The wheels report a 0.1 rad turn, the base turned 0.45 rad (a wheel dragged): the
    registration from the prediction is 0.35 rad off, beyond its basin. With the yaw search
    (±0.15 rad steps) it is found again and, once registrations agree, the pose follows;
    without, the pose keeps the odometry's heading. (Until 2026-12-21 the wheels reported
    0.8 rad: with the TSDF half a pixel off, that registration failed too; on the corrected
    model it converges part of the way, so the basin is wider that side.)"""
    tsdf = _model([base_pose(-1.5, -1.0, a) for a in np.arange(0.0, 2 * np.pi, 0.5)])
    tracker = FrameToModelTracker(PoseConfig(mode="odometry_model"))
    # (the doubt state off: its search only looks as far as the wheels reported — a base
    # turned *more* than they say, as here, is beyond it)
    cfg = PoseConfig(mode="odometry_model", model_yaw_search_steps=steps,
                     model_doubt_search_steps=0)  # fmt: skip
    est = PoseEstimator(cfg, MOUNT)
    est.update_model(base_pose(-1.5, -1.0, 0.0), lambda pred: None)
    truth = base_pose(-1.5, -1.0, 0.45)
    calls = []

    def register(pred):
        calls.append(pred)
        return tracker.register(tsdf, _depth(truth), INTR, pred @ MOUNT)

    first = register(base_pose(-1.5, -1.0, 0.1))
    assert first.T_map_camera is None or first.fitness < cfg.model_min_fitness
    calls.clear()
    for _ in range(4):  # the base stands still: the same frame again
        e = est.update_model(base_pose(-1.5, -1.0, 0.1), register)
    yaw_err = abs(transforms.wrap_angle(se2_of(e.T_map_base)[2] - 0.45))
    if steps:
        assert yaw_err < 0.02, yaw_err
        assert len(calls) > 4  # the search ran while the prediction was off
    else:
        assert yaw_err > 0.3 and len(calls) == 4
    with pytest.raises(ValueError, match="model_yaw_search"):
        PoseConfig(model_yaw_search_steps=-1)


def test_a_turn_on_the_spot_refreshes_the_model():
    """A look-around registers against a model that holds what the turn saw so far: the
    model is re-read after model_refresh_rad of turning, not only after model_refresh_frames
    frames or model_refresh_m of travel (without it the frames of a look-around failed to
    register for ~120° and were fused at the odometry's heading)."""
    tsdf = TSDFFusion(TSDFConfig(voxel_size_m=0.03, block_count=4000))
    cfg = PoseConfig(mode="odometry_model", model_refresh_frames=100, model_refresh_rad=0.35)
    tracker = FrameToModelTracker(cfg)
    T0 = base_pose(-1.5, -1.0, 0.0)
    tsdf.integrate(_depth(T0), INTR, T0 @ MOUNT)
    tracker._refresh(tsdf, (-1.5, -1.0), 0.0)
    n0 = len(tracker._model_pts)
    T1 = base_pose(-1.5, -1.0, 1.2)  # a view of another part of the room
    tsdf.integrate(_depth(T1), INTR, T1 @ MOUNT)
    tracker._refresh(tsdf, (-1.5, -1.0), 0.2)  # turned less than model_refresh_rad: kept
    assert len(tracker._model_pts) == n0
    tracker._refresh(tsdf, (-1.5, -1.0), 0.4)
    assert len(tracker._model_pts) > n0 * 1.2
    with pytest.raises(ValueError, match="model_refresh_rad"):
        PoseConfig(model_refresh_rad=0.0)


def _look_arounds(cfg, scale=1.03, turns=3, seed=0):
    """``turns`` 360° look-arounds on the spot, 0.1 rad a frame; the wheels report ``scale`` ×
    every turn; registrations report the true heading with 0.3° of noise. Returns (the
    estimator, the heading error of a *prediction* across the last turn's frames (rad))."""
    from scanbot_perception.core.model_tracking import Registration

    rng = np.random.default_rng(seed)
    est = PoseEstimator(cfg, MOUNT)
    est.update_model(base_pose(0, 0, 0), lambda pred: None)
    yaw = yaw_odo = 0.0
    pred_err = []
    for _ in range(int(turns * 2 * np.pi / 0.1)):
        yaw += 0.1
        yaw_odo += 0.1 * scale
        noisy = base_pose(0, 0, yaw + rng.normal(0, math.radians(0.3)))
        seen = []

        def register(pred, t=noisy, seen=seen):
            seen.append(se2_of(pred)[2])
            return Registration(t @ MOUNT, 0.9, 0.9)

        est.update_model(base_pose(0, 0, yaw_odo), register)
        pred_err.append(abs(transforms.wrap_angle(seen[0] - yaw)))
    return est, float(np.mean(pred_err[-int(2 * np.pi / 0.1) :]))


def test_the_filter_learns_the_wheels_turn_scale_error():
    """With the fourth state the filter learns the wheels' 3 % turn-scale error from the
    registrations and divides it out: the last look-around's predictions are closer to the
    truth than without it (the prediction is what a frame without a registration keeps)."""
    est, err = _look_arounds(PoseConfig(mode="odometry_model", odom_turn_scale_sigma=0.03))
    assert abs(est.filter.turn_scale - 0.03) < 0.006, est.filter.turn_scale
    _, err_off = _look_arounds(PoseConfig(mode="odometry_model", odom_turn_scale_sigma=0.0))
    assert err < 0.8 * err_off, (err, err_off)
    off = PoseEstimator(PoseConfig(mode="odometry_model", odom_turn_scale_sigma=0.0,
                                   odom_yaw_rate_sigma=0.0, odom_distance_scale_sigma=0.0),
                        MOUNT)  # fmt: skip
    assert off.filter.n == 3 and off.filter.P.shape == (3, 3)
    with pytest.raises(ValueError, match="odom_turn_scale_sigma"):
        PoseConfig(odom_turn_scale_sigma=-0.1)


def _straight_drive(cfg, drift_radps=0.002, seconds=240.0, rate_hz=5.0, seed=0):
    """Driving straight at 0.25 m/s for ``seconds``; the wheels' heading creeps by
    ``drift_radps`` (a gyro-free base: the realistic sensor's odom_yaw_drift_radps);
    registrations report the true pose with 0.3° / 1 cm of noise. Returns (the estimator, the
    mean |heading error| of the *estimate* over the last quarter (rad))."""
    from scanbot_perception.core.model_tracking import Registration

    rng = np.random.default_rng(seed)
    est = PoseEstimator(cfg, MOUNT)
    dt = 1.0 / rate_hz
    est.update_model(base_pose(0, 0, 0), lambda pred: None, stamp_s=0.0)
    x_odo = y_odo = th_odo = 0.0
    errs = []
    n = int(seconds * rate_hz)
    for k in range(1, n + 1):
        x = 0.25 * dt * k  # the truth: straight along x
        th_odo += drift_radps * dt  # the odometry's heading creeps ...
        x_odo += 0.25 * dt * math.cos(th_odo)  # ... and its position follows it
        y_odo += 0.25 * dt * math.sin(th_odo)
        noisy = base_pose(x + rng.normal(0, 0.01), rng.normal(0, 0.01),
                          rng.normal(0, math.radians(0.3)))  # fmt: skip
        e = est.update_model(base_pose(x_odo, y_odo, th_odo),
                             lambda pred, t=noisy: Registration(t @ MOUNT, 0.9, 0.9),
                             stamp_s=k * dt)  # fmt: skip
        if k > 0.75 * n:
            errs.append(abs(se2_of(e.T_map_base)[2]))
    return est, float(np.mean(errs))


def test_the_filter_learns_the_odometrys_yaw_drift():
    """With the yaw-drift state the filter learns a constant 0.002 rad/s heading creep from the
    registrations and takes it out of each increment: the estimate's heading lags the truth
    less than without it (a constant drift against a filter that trusts the odometry's heading
    leaves a steady lag every frame, and the model is built at it)."""
    on = PoseConfig(mode="odometry_model", odom_yaw_rate_sigma=0.005)
    est, err = _straight_drive(on)
    assert est.filter.i_rate == 4  # after (x, y, yaw) and the turn scale
    assert abs(est.filter.yaw_rate - 0.002) < 0.0005, est.filter.yaw_rate
    _, err_off = _straight_drive(PoseConfig(mode="odometry_model", odom_yaw_rate_sigma=0.0))
    assert err < 0.7 * err_off, (err, err_off)
    # without stamps nothing is taken out (dt = 0): the same as the state switched off
    from scanbot_perception.core.model_tracking import Registration

    plain = PoseEstimator(on, MOUNT)
    plain.update_model(base_pose(0, 0, 0), lambda pred: None)
    e = plain.update_model(base_pose(0.1, 0, 0.01), lambda pred: Registration(None, 0.0, 0.0))
    assert plain.filter.yaw_rate == 0.0 and abs(se2_of(e.T_map_base)[2] - 0.01) < 1e-9
    with pytest.raises(ValueError, match="odom_yaw_rate_sigma"):
        PoseConfig(odom_yaw_rate_sigma=-1.0)


def _scaled_drive(cfg, scale=1.03, seed=0):
    """A 20 m square circuit at 0.05 m a frame (turning on the spot at the corners); the wheels
    report ``scale`` × every distance; registrations report the true pose with 1 cm / 0.3° of
    noise. Returns (the estimator, the mean position error of a *prediction* over the last
    side (m))."""
    from scanbot_perception.core.model_tracking import Registration

    rng = np.random.default_rng(seed)
    est = PoseEstimator(cfg, MOUNT)
    est.update_model(base_pose(0, 0, 0), lambda pred: None, stamp_s=0.0)
    x = y = yaw = 0.0
    xo = yo = 0.0
    k = 0
    errs = []
    for side in range(4):
        for _ in range(100):  # 5 m
            k += 1
            x += 0.05 * math.cos(yaw)
            y += 0.05 * math.sin(yaw)
            xo += 0.05 * scale * math.cos(yaw)
            yo += 0.05 * scale * math.sin(yaw)
            noisy = base_pose(x + rng.normal(0, 0.01), y + rng.normal(0, 0.01),
                              yaw + rng.normal(0, math.radians(0.3)))  # fmt: skip
            seen = []

            def register(pred, t=noisy, seen=seen):
                seen.append(se2_of(pred)[:2])
                return Registration(t @ MOUNT, 0.9, 0.9)

            est.update_model(base_pose(xo, yo, yaw), register, stamp_s=0.2 * k)
            if side == 3:
                errs.append(float(np.hypot(seen[0][0] - x, seen[0][1] - y)))
        yaw += math.pi / 2
    return est, float(np.mean(errs))


def test_the_filter_learns_the_wheels_distance_scale_error():
    """With the distance-scale state the filter learns the wheels' 3 % over-reported distance
    from the registrations and divides it out: the last side's predictions are closer to the
    truth than without it."""
    on = PoseConfig(mode="odometry_model", odom_distance_scale_sigma=0.03)
    est, err = _scaled_drive(on)
    assert est.filter.i_dist == est.filter.n - 1
    assert abs(est.filter.distance_scale - 0.03) < 0.006, est.filter.distance_scale
    _, err_off = _scaled_drive(PoseConfig(mode="odometry_model", odom_distance_scale_sigma=0.0))
    assert err < 0.7 * err_off, (err, err_off)
    with pytest.raises(ValueError, match="odom_distance_scale_sigma"):
        PoseConfig(odom_distance_scale_sigma=-1.0)


@pytest.mark.parametrize("steps", [0, 6])
def test_a_slip_during_a_turn_is_kept_out_of_the_model_and_relocalised(steps):
    """The wheels report 4× the turn the base makes for four frames (a slip burst on a turn,
    as in the training houses' traces: the gate rejects the registrations as the error grows).
    Without the doubt state those frames are fused at the slipped heading and the next
    registration locks onto them: 0.42 rad off for good. With it (``model_doubt_search_steps``)
    the frames in doubt are flagged degraded and not fused, and the heading is found again."""
    cfg = PoseConfig(mode="odometry_model", model_doubt_search_steps=steps,
                     model_refresh_frames=1)  # fmt: skip
    pipe = PerceptionPipeline(MOUNT, cfg, TSDFConfig(voxel_size_m=0.03, block_count=4000))
    for a in np.arange(0.0, 2 * np.pi, 0.5):  # a model from a turn on the spot
        pipe.process(_depth(base_pose(-1.5, -1.0, a)), INTR, base_pose(-1.5, -1.0, a))
    a0 = 2 * np.pi
    truth = [a0 + 0.05 * k for k in range(1, 5)] + [a0 + 0.2] * 4
    odom = [a0 + 0.2 * k for k in range(1, 5)] + [a0 + 0.8] * 4
    outs = [pipe.process(_depth(base_pose(-1.5, -1.0, t)), INTR, base_pose(-1.5, -1.0, o))
            for t, o in zip(truth, odom)]  # fmt: skip
    err = abs(transforms.wrap_angle(se2_of(outs[-1].estimate.T_map_base)[2] - truth[-1]))
    doubted = [o for o in outs if o.estimate.in_doubt]
    if steps:
        assert err < 0.03, err
        assert doubted and all(not o.fused and o.estimate.degraded for o in doubted)
        assert pipe.estimator.doubts == pipe.estimator.relocalisations >= 1
    else:
        assert err > 0.3, err
        assert not doubted and all(o.fused for o in outs)


def test_a_doubt_no_registration_settles_ends_after_its_frame_limit():
    cfg = PoseConfig(mode="odometry_model", model_doubt_search_steps=2, model_doubt_max_frames=3)
    est = PoseEstimator(cfg, MOUNT)
    est.update_model(base_pose(0.0, 0.0, 0.0), lambda pred: None)
    est.doubt_frames, est.doubts = 1, 1  # (a gated registration began it)
    from scanbot_perception.core.model_tracking import Registration

    flags = [est.update_model(base_pose(0.0, 0.0, 0.0), lambda pred: Registration(None, 0.0, 0.0,
                                                                                   "no_model"))
             .in_doubt for _ in range(4)]  # fmt: skip
    assert flags == [True, True, False, False]  # frames 2, 3 in doubt; the 4th gives up
    assert est.doubt_timeouts == 1 and est.relocalisations == 0 and est._doubt_nu is None
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="model_doubt_search_steps"):
            PoseConfig(model_doubt_search_steps=bad)
    with pytest.raises(ValueError, match="model_doubt_max_frames"):
        PoseConfig(model_doubt_max_frames=-2)


def test_set_pose_config_reaches_every_holder_and_keeps_the_mode():
    pipe = PerceptionPipeline(MOUNT, PoseConfig(mode="odometry_model"),
                              TSDFConfig(voxel_size_m=0.03, block_count=500))  # fmt: skip
    cfg = PoseConfig(mode="odometry_model", model_doubt_search_steps=0)
    pipe.set_pose_config(cfg)
    holders = (pipe.pose_cfg, pipe.estimator.cfg, pipe.estimator.filter.cfg, pipe.tracker.cfg)
    assert all(h is cfg for h in holders)
    with pytest.raises(ValueError, match="set_pose_config: mode"):
        pipe.set_pose_config(PoseConfig(mode="odometry"))
