"""Loop closure over keyframes (core/loop_closure.py): a synthetic revisit corrects a drifted
pose graph."""

import math

import numpy as np
import pytest
from synthetic import MOUNT, base_pose
from test_pose import _frame, _loop_trajectory

from scanbot_common.core import transforms
from scanbot_perception.config import PoseConfig
from scanbot_perception.core.loop_closure import KeyframeGraph, planar
from scanbot_perception.core.se3 import yaw_of


def _errors(T_est, T_gt):
    D = transforms.invert(T_gt) @ T_est
    return float(np.hypot(D[0, 3], D[1, 3])), abs(yaw_of(D))


def _drifting(gt: np.ndarray) -> np.ndarray:
    """The tracked poses of a drifting tracker along ``gt``: 1 % too much of every turn and
    0.006 rad of heading per metre (≈ 7° and 0.4 m by the end of the loop)."""
    est = [gt[0]]
    for a, b in zip(gt[:-1], gt[1:], strict=True):
        d = transforms.invert(a) @ b
        dx, dyaw = d[0, 3], math.atan2(d[1, 0], d[0, 0])
        est.append(est[-1] @ base_pose(dx, d[1, 3], 1.01 * dyaw + 0.006 * abs(dx)))
    return np.array(est)


def _revisit() -> np.ndarray:
    """test_pose's loop around the room, then a turn back to the start's heading and 1 m
    along the first leg again: the revisit."""
    gt = list(_loop_trajectory())
    x, y = gt[-1][0, 3], gt[-1][1, 3]
    yaw = math.atan2(gt[-1][1, 0], gt[-1][0, 0])
    while abs(yaw) > 1e-6:
        yaw = yaw - math.copysign(min(0.25, abs(yaw)), yaw)
        gt.append(base_pose(x, y, yaw))
    for _ in range(7):
        x += 0.15
        gt.append(base_pose(x, y, 0.0))
    return np.array(gt)


def _drive(cfg):
    """The loop of test_pose around the synthetic room, the keyframes' points rendered at the
    true poses and placed at the drifting odometry's; a verified loop is closed at once and
    its correction applied to the later poses. Returns (graph, gt, est, drifted)."""
    gt = _revisit()
    odo = _drifting(gt)
    g = KeyframeGraph(cfg)
    fix = np.eye(4)  # the correction closures applied so far (map ← drifted map)
    est, travel = [], 0.0
    for k, (Tg, To) in enumerate(zip(gt, odo, strict=True)):
        if k:
            travel += float(np.linalg.norm((transforms.invert(odo[k - 1]) @ To)[:2, 3]))
        T = fix @ To
        est.append(T)
        if not g.due(T):
            continue
        pts, nrm = _frame(Tg)
        g.add(k, T, pts @ MOUNT[:3, :3].T + MOUNT[:3, 3], nrm @ MOUNT[:3, :3].T, travel)
        lc = g.detect()
        if lc is not None and g.worth_closing(lc):
            before = g.keyframes[-1].T_map_base.copy()
            g.optimise(lc)
            fix = (g.keyframes[-1].T_map_base @ transforms.invert(before)) @ fix
    return g, gt, np.array(est), odo


def test_a_revisit_corrects_the_drifted_pose_graph():
    cfg = PoseConfig(mode="odometry_model", loop_closure=True, loop_min_travel_m=6.0,
                     loop_search_radius_m=1.0, loop_max_correction_rad=0.3)  # fmt: skip
    g, gt, est, odo = _drive(cfg)
    kf_gt = [gt[kf.frame] for kf in g.keyframes]
    drift = [_errors(odo[kf.frame], T) for kf, T in zip(g.keyframes, kf_gt, strict=True)]
    after = [_errors(kf.T_map_base, T) for kf, T in zip(g.keyframes, kf_gt, strict=True)]
    assert g.loops and g.closures >= 1
    lc = g.loops[0]
    assert g.keyframes[lc.old].travel_m + 6.0 <= g.keyframes[lc.new].travel_m
    # the last keyframes (the revisit) are pulled back onto the truth
    d_last, y_last = drift[-1]
    a_last, ya_last = after[-1]
    assert d_last > 0.15, "the test needs a drift worth closing"
    assert a_last < 0.35 * d_last and ya_last < 0.5 * y_last + 0.01
    # and the whole graph is better on average
    assert np.mean([a for a, _ in after]) < 0.6 * np.mean([d for d, _ in drift])
    # planar: z, roll, pitch of every corrected pose as they were
    for kf in g.keyframes:
        assert abs(kf.T_map_base[2, 0]) < 1e-9 and abs(kf.T_map_base[2, 1]) < 1e-9


def test_no_revisit_no_loop_and_recent_keyframes_are_not_candidates():
    cfg = PoseConfig(mode="odometry_model", loop_closure=True, loop_min_travel_m=100.0)
    g, *_ = _drive(cfg)
    assert not g.loops and g.closures == 0 and len(g.keyframes) > 20
    assert g.candidates() == []


def test_a_wrong_loop_is_refused_by_the_verification():
    """A keyframe placed 0.3 m / 0.35 rad off is not 'verified' against a submap it does not
    fit: the correction bound refuses it (or ICP finds the truth within the bound)."""
    cfg = PoseConfig(mode="odometry_model", loop_closure=True, loop_min_travel_m=0.0,
                     loop_max_correction_m=0.05, loop_max_correction_rad=0.05)  # fmt: skip
    gt = _revisit()
    g = KeyframeGraph(cfg)
    pts, nrm = _frame(gt[0])
    base = (pts @ MOUNT[:3, :3].T + MOUNT[:3, 3], nrm @ MOUNT[:3, :3].T)
    g.add(0, gt[0], *base, 0.0)
    off = gt[0] @ transforms.se2_to_matrix(0.3, 0.0, 0.35)
    g.add(1, off, *base, 20.0)  # the same view, claimed from elsewhere
    assert g.candidates() == [0]
    assert g.detect() is None


def test_planar_and_config_checks():
    T = transforms.se2_to_matrix(1.0, 2.0, 0.3)
    T[2, 3] = 0.5
    assert np.allclose(planar(T), transforms.se2_to_matrix(1.0, 2.0, 0.3))
    assert math.isclose(yaw_of(planar(T)), 0.3)
    with pytest.raises(ValueError, match="loop_keyframe_m"):
        PoseConfig(loop_keyframe_m=0.0)
    with pytest.raises(ValueError, match="loop_min_fitness"):
        PoseConfig(loop_min_fitness=1.5)


def test_the_pipeline_keeps_keyframes_and_reintegrates_its_maps_in_place():
    """Mode 'odometry_model' with loop_closure: keyframes with their images; re-integration
    rebuilds the TSDF and object map in place (the objects everyone holds stay the same, the
    TSDF's uid changes so cached surfaces are re-read) and stored_clouds gives the quality
    map's input at the frames' poses."""
    from synthetic import render
    from test_pose import BOXES, INTR, ROOM

    from scanbot_perception.config import TSDFConfig
    from scanbot_perception.core.pipeline import PerceptionPipeline

    cfg = PoseConfig(mode="odometry_model", loop_closure=True)
    pipe = PerceptionPipeline(MOUNT, cfg, TSDFConfig(voxel_size_m=0.05, block_count=4000))
    tsdf, objects = pipe.tsdf, pipe.objects
    for a in np.arange(0.0, 1.6, 0.2):
        T = base_pose(-1.5, -1.0, a)
        depth, ids = render(INTR, T @ MOUNT, ROOM, BOXES, 6.0)
        out = pipe.process(depth, INTR, T, ids)
        assert not out.loop_closed
    last = out.estimate.T_map_base
    n = len(pipe.loop.keyframes)
    assert 4 <= n <= 8 and len(pipe._stored) == 8  # keyframes every 0.26 rad; all 8 frames kept
    uid, voxels = tsdf.uid, len(objects)
    # a keyframe moved: the frames anchored to it move with it
    k = pipe._stored[-1][0]
    pipe.reintegrate()
    assert pipe.tsdf is tsdf and pipe.objects is objects and tsdf.uid != uid
    # every frame back at its pose (float16 depth moves a few 2 cm voxels)
    assert tsdf.frames == 8 and abs(len(objects) - voxels) < 0.1 * voxels
    clouds = list(pipe.stored_clouds())
    assert len(clouds) == 8 and all(len(p) == len(i) for p, i, _ in clouds)
    np.testing.assert_allclose(clouds[-1][2], last, atol=1e-9)
    shift = transforms.se2_to_matrix(0.5, 0.0, 0.0)
    pipe.loop.keyframes[k].T_map_base = shift @ pipe.loop.keyframes[k].T_map_base
    np.testing.assert_allclose(list(pipe.stored_frames())[-1][3],
                               shift @ last, atol=1e-9)  # fmt: skip
    # keyframes only: the frames between them are not kept
    few = PerceptionPipeline(MOUNT, PoseConfig(mode="odometry_model", loop_closure=True,
                                               loop_keep_frames=False),
                             TSDFConfig(voxel_size_m=0.05, block_count=4000))  # fmt: skip
    for a in np.arange(0.0, 1.6, 0.2):
        T = base_pose(-1.5, -1.0, a)
        few.process(render(INTR, T @ MOUNT, ROOM, BOXES, 6.0)[0], INTR, T)
    assert len(few._stored) == len(few.loop.keyframes) < 8
    off = PerceptionPipeline(MOUNT, PoseConfig(mode="odometry_model"))
    assert off.loop is None
