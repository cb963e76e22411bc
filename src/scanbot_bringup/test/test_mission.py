"""The mission state machine: every transition and every termination reason."""

import math

import pytest

from scanbot_bringup.core.mission import (
    CommandKind,
    Mission,
    MissionConfig,
    State,
    Termination,
)


def test_full_cycle_roi_nbvs_stop_then_nothing_left():
    m = Mission(MissionConfig(max_nbvs_per_roi=2))
    assert m.start().kind is CommandKind.LOOK_AROUND
    assert m.on_look_around_done().kind is CommandKind.REQUEST_ROI
    cmd = m.on_roi((1.0, 2.0))
    assert cmd.kind is CommandKind.NAVIGATE and cmd.goal_kind == "roi"
    assert math.isnan(cmd.goal[2])
    assert m.on_navigation_result(True).kind is CommandKind.REQUEST_NBV
    assert m.on_nbv((1.5, 2.0, 0.3)).goal == (1.5, 2.0, 0.3)
    assert m.on_navigation_result(True).kind is CommandKind.REQUEST_NBV
    assert m.on_nbv((1.6, 2.0, 0.3)).kind is CommandKind.NAVIGATE
    # the second NBV spent max_nbvs_per_roi = 2: back to the global policy without asking the
    # local one for a view it would not take (a node publishes its answer as a goal at once:
    # the graph's mission preempted its own next goal this way)
    assert m.on_navigation_result(False, (1.6, 2.0)).kind is CommandKind.REQUEST_ROI
    fin = m.on_roi(None)
    assert fin.kind is CommandKind.FINISH and fin.reason is Termination.NO_REACHABLE_GOAL
    assert (m.stats.rois, m.stats.nbvs, m.stats.failed_goals) == (1, 2, 1)
    assert m.stats.failed_goal_xy == [(1.6, 2.0)]


def test_stop_returns_to_global_and_failed_roi_skips_local_steps():
    m = Mission(MissionConfig(look_around=False))
    assert m.start().kind is CommandKind.REQUEST_ROI
    m.on_roi((0.0, 1.0))
    assert m.on_navigation_result(False, (0.0, 1.0), "unreachable").kind is CommandKind.REQUEST_ROI
    m.on_roi((2.0, 1.0))
    m.on_navigation_result(True)
    assert m.on_nbv(None).kind is CommandKind.REQUEST_ROI


def test_consecutive_failures_end_with_no_reachable_goal():
    m = Mission(MissionConfig(look_around=False, max_consecutive_failures=3))
    m.start()
    for i in range(3):
        m.on_roi((float(i), 0.0))
        cmd = m.on_navigation_result(False, (float(i), 0.0), "unreachable")
    assert cmd.kind is CommandKind.FINISH
    assert m.termination is Termination.NO_REACHABLE_GOAL and "3 goals" in m.detail


def test_roi_budget():
    m = Mission(MissionConfig(look_around=False, max_rois=1, max_nbvs_per_roi=0))
    m.start()
    m.on_roi((1.0, 1.0))
    cmd = m.on_navigation_result(True)  # max_nbvs_per_roi = 0 → straight to ROI selection
    assert cmd.kind is CommandKind.FINISH and m.termination is Termination.BUDGET_SPENT


@pytest.mark.parametrize(
    "cfg, progress, reason",
    [
        (MissionConfig(max_distance_m=10), (10.0, 0.0, 0.0), Termination.BUDGET_SPENT),
        (MissionConfig(max_time_s=60), (1.0, 61.0, 0.0), Termination.BUDGET_SPENT),
        (MissionConfig(coverage_target=0.9), (1.0, 1.0, 0.95), Termination.COVERAGE_REACHED),
    ],
)
def test_budgets_and_coverage_end_the_mission(cfg, progress, reason):
    m = Mission(cfg)
    m.start()
    m.on_look_around_done()
    m.on_roi((1.0, 1.0))
    assert m.on_progress(1.0, 1.0, 0.0) is None
    cmd = m.on_progress(*progress)
    assert cmd.kind is CommandKind.FINISH and m.termination is reason and m.finished


def test_abort_and_wrong_order_calls():
    m = Mission()
    with pytest.raises(RuntimeError, match="expected look_around"):
        m.on_look_around_done()
    m.start()
    with pytest.raises(RuntimeError, match="navigation result"):
        m.on_navigation_result(True)
    cmd = m.abort("operator pressed stop")
    assert cmd.reason is Termination.ABORTED and m.state is State.FINISHED
    assert m.on_progress(100.0, 100.0) is None


def test_config_validation():
    with pytest.raises(ValueError):
        MissionConfig(max_rois=0)
    with pytest.raises(ValueError):
        MissionConfig(max_distance_m=0)
