"""Each metric on a case small enough to compute by hand."""

import math

import numpy as np
import pytest

from scanbot_bringup.core import metrics
from scanbot_common.core.grid import GridMap


def test_map_completeness_masks_the_numerator_by_gt_free():
    gt = GridMap(np.array([[0, 0, 100], [0, 0, -1]], np.int8), 0.05, (0.0, 0.0))  # 4 free cells
    explored = np.full((2, 3), -1, np.int8)
    explored[0, 0] = 0  # free seen
    explored[1, 1] = 100  # an obstacle seen where GT is free still counts as explored
    explored[0, 2] = 100  # explored but not GT free: must not count
    explored[1, 2] = 0
    mc = metrics.map_completeness(GridMap(explored, 0.05, (0.0, 0.0)), gt)
    assert mc == pytest.approx(2 / 4)


def test_map_completeness_across_resolutions_and_origins():
    gt = GridMap(np.zeros((4, 4), np.int8), 0.05, (0.0, 0.0))  # 20 cm × 20 cm, 16 free cells
    # online map at 10 cm with origin shifted by −10 cm: covers x,y ∈ [−0.1, 0.1) only
    online = GridMap(np.zeros((2, 2), np.int8), 0.1, (-0.1, -0.1))
    assert metrics.map_completeness(online, gt) == pytest.approx(4 / 16)


def test_scene_completeness_weights_and_epsilons():
    gt = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    w = np.array([1.0, 2.0, 1.0])
    recon = np.array([[0.01, 0, 0], [1.04, 0, 0], [2.2, 0, 0]])
    sc = metrics.scene_completeness(gt, w, recon)
    assert sc[0.025] == pytest.approx(1 / 4)
    assert sc[0.05] == pytest.approx(3 / 4)
    assert sc[0.10] == pytest.approx(3 / 4)
    assert metrics.scene_completeness(gt, w, np.zeros((0, 3)))[0.05] == 0.0
    with pytest.raises(ValueError):
        metrics.scene_completeness(gt, w[:2], recon)


def test_object_scores_need_right_instance_and_voxel():
    v = 0.02
    gt_c = (np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 5, 0]]) + 0.5) * v
    gt_i = np.array([7, 7, 7, 9])
    obs_c = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [0.5, 5.5, 0.5], [3.5, 0.5, 0.5]]) * v
    obs_i = np.array([7, 8, 9, 7])  # second has the wrong instance, fourth is not GT
    obs_q = np.array([0.5, 1.0, 0.25, 1.0])
    s = metrics.object_scores(gt_c, gt_i, obs_c, obs_i, obs_q, v)
    assert s.oc == pytest.approx(2 / 4)
    assert s.oq == pytest.approx((0.5 + 0.25) / 4)
    assert s.per_instance_oc == {7: pytest.approx(1 / 3), 9: 1.0}
    assert s.per_instance_oq[9] == pytest.approx(0.25)
    empty = metrics.object_scores(gt_c, gt_i, np.zeros((0, 3)), np.zeros(0), np.zeros(0), v)
    assert empty.oc == 0.0 and empty.oq == 0.0


def test_travel_time_and_time_to_threshold():
    assert metrics.travel_time_s(10.0, math.pi) == pytest.approx(40 + 2 * math.pi)
    d = [0, 5, 10, 15]
    t = [0, 20, 40, 60]
    sc = [0.1, 0.75, 0.8, 0.9]
    mc = [0.1, 0.5, 0.65, 0.9]
    assert metrics.time_to_threshold(d, t, sc, mc) == (10.0, 40.0)
    assert all(math.isnan(x) for x in metrics.time_to_threshold(d, t, sc, [0.1] * 4))


def test_area_under_curve_is_step_held_mean():
    # value 0 until 5 m, then 1 → mean over a 10 m budget ≈ 0.5
    auc = metrics.area_under_curve([0, 5], [0, 1], 10.0)
    assert auc == pytest.approx(0.5, abs=2e-3)
    assert metrics.area_under_curve([0], [0.8], 4.0) == pytest.approx(0.8)
