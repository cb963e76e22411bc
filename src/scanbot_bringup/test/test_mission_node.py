"""The mission node with real rclpy, in-process: a driver node plays the rest of the graph
(pose, map, the global policy's Trigger service, the navigator's results, a save service)."""

import json
import time

import numpy as np
import rclpy
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

from scanbot_bringup.mission_node import MissionNode, MissionRunner
from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.grid import GridMap
from scanbot_common.core.select_protocol import GLOBAL_FINALIZED, GLOBAL_INACTIVE, GLOBAL_NOT_READY
from scanbot_common.core.transforms import se2_to_matrix


class Graph:
    """Answers the mission like the planner and navigator nodes would."""

    def __init__(self, ctx, roi_answers, restart_planner_after_s=None):
        self.node = rclpy.create_node("graph", context=ctx)
        self.answers = list(roi_answers)
        self.calls = 0
        self.saved = 0
        self.save_s = 0.0
        self.states: list[dict] = []
        n = self.node
        self.result_pub = n.create_publisher(String, "/scanbot/navigation_result", qos.COMMAND)
        self.pose_pub = n.create_publisher(Odometry, "/scanbot/pose", qos.COMMAND)
        self.grid_pub = n.create_publisher(OccupancyGrid, "/scanbot/occupancy", qos.LATCHED)
        self.dead = None
        if restart_planner_after_s is None:
            n.create_service(Trigger, "/global_policy/select", self._select)
        else:  # a planner that takes requests and never answers (dead), then its respawn
            self.dead = rclpy.create_node("dead_planner", context=ctx)  # never spun
            self.dead.create_service(Trigger, "/global_policy/select", self._select)
            self._respawn = n.create_timer(restart_planner_after_s, self._restart)
        n.create_service(Trigger, "/test/save", self._save)
        n.create_subscription(String, "/scanbot/mission",
                              lambda m: self.states.append(json.loads(m.data)), qos.LATCHED)  # fmt: skip
        n.create_timer(0.1, self._publish_pose)
        self.grid_pub.publish(cv.grid_to_occupancy(GridMap(np.zeros((20, 20), np.int8), 0.1)))

    def _restart(self):
        self._respawn.cancel()
        self.dead.destroy_node()
        self.node.create_service(Trigger, "/global_policy/select", self._select)

    def _publish_pose(self):
        self.pose_pub.publish(cv.transform_to_odometry(se2_to_matrix(1.0, 1.0, 0.0), "map",
                                                       "base_link",
                                                       self.node.get_clock().now().nanoseconds))  # fmt: skip

    def _select(self, request, response):
        self.calls += 1
        goal = self.answers.pop(0) if self.answers else None
        if goal == "not ready":  # the planner has not received the first grid yet
            response.success, response.message = False, GLOBAL_NOT_READY
            return response
        if goal == "inactive":  # a lifecycle manager deactivated the planner
            response.success, response.message = False, GLOBAL_INACTIVE
            return response
        if goal == "finalized":  # ... or shut it down
            response.success, response.message = False, GLOBAL_FINALIZED
            return response
        if goal is None:
            response.success, response.message = False, "no goal left"
            return response
        response.success, response.message = True, json.dumps({"x": goal[0], "y": goal[1]})
        # the navigator reports the goal it was sent (here: at once, as a fast arrival would)
        res = {"source": "roi", "status": goal[2], "reason": "test", "goal_xy": list(goal[:2])}
        self.result_pub.publish(String(data=json.dumps(res)))
        return response

    def _save(self, request, response):
        self.saved += 1
        time.sleep(self.save_s)  # a mesh export takes a while
        response.success, response.message = True, "saved"
        return response


def _mission(ctx, **params):
    base = {"use_local_policy": False, "mission.look_around": False, "startup_timeout_s": 20.0,
            "save_services": ["/test/save"], "progress_period_s": 0.2,
            "goal_timeout_s": 20.0}  # fmt: skip
    base.update(params)
    return MissionNode(context=ctx,
                       parameter_overrides=[Parameter(k, value=v) for k, v in base.items()])  # fmt: skip


def _run(node, graph=None) -> int:
    """Run the mission to its end beside ``graph``; returns its exit code."""
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    if graph is not None:
        ex.add_node(graph.node)
    try:
        code = MissionRunner(node, ex).run()
        for _ in range(20):  # let the latched final state arrive
            ex.spin_once(timeout_sec=0.05)
        return code
    finally:
        ex.shutdown()
        node.destroy_node()
        if graph is not None:
            graph.node.destroy_node()


def test_mission_runs_rois_until_none_is_left_then_saves_and_reports(rclpy_context):
    graph = Graph(rclpy_context, [(1.5, 1.0, "succeeded"), (0.5, 1.5, "unreachable")])
    node = _mission(rclpy_context)
    assert _run(node, graph) == 0
    assert graph.calls == 3 and graph.saved == 1
    final = graph.states[-1]
    assert final["state"] == "finished" and final["termination"] == "no_reachable_goal"
    assert "no goal left" in final["detail"]
    assert (final["rois"], final["failed_goals"]) == (2, 1)
    assert node.mission.stats.failed_goal_xy == [(0.5, 1.5)]


def test_mission_without_planners_aborts_at_startup(rclpy_context):
    node = _mission(rclpy_context, startup_timeout_s=1.0,
                    global_select_service="/nobody/select")  # fmt: skip
    assert _run(node) == 1
    assert node.mission.termination.value == "aborted"
    assert "startup" in node.mission.detail


def test_a_planner_without_inputs_yet_is_asked_again(rclpy_context):
    """Regression: at startup the global policy answered "no occupancy grid or pose yet" (it
    got the first grid a moment after the mission did) and the mission ended at once with
    "no goal left"."""
    graph = Graph(rclpy_context, ["not ready", "not ready", (1.5, 1.0, "succeeded")])
    node = _mission(rclpy_context)
    assert _run(node, graph) == 0
    assert graph.calls == 4  # two refusals, the ROI, then "no goal left"
    assert node.mission.stats.rois == 1 and node.mission.termination.value == "no_reachable_goal"


def test_a_planner_that_never_gets_inputs_counts_as_no_goal_after_input_wait_s(rclpy_context):
    graph = Graph(rclpy_context, ["not ready"] * 100)
    node = _mission(rclpy_context, input_wait_s=1.0)
    t0 = time.monotonic()
    assert _run(node, graph) == 0
    assert 1.0 <= time.monotonic() - t0 < 15.0 and 3 <= graph.calls <= 10
    assert node.mission.termination.value == "no_reachable_goal" and node.mission.stats.rois == 0


def test_a_deactivated_planner_pauses_the_scan_instead_of_ending_it(rclpy_context):
    """A planner a lifecycle manager deactivated answers "inactive" for longer than
    ``input_wait_s``: the mission keeps asking (the scan pauses) and goes on once it answers,
    instead of ending the scan for "no goal left"."""
    graph = Graph(rclpy_context, ["inactive"] * 12 + [(1.5, 1.0, "succeeded")])
    node = _mission(rclpy_context, input_wait_s=1.0)
    t0 = time.monotonic()
    assert _run(node, graph) == 0
    assert time.monotonic() - t0 > 2.5  # 12 refusals 0.25 s apart: past input_wait_s
    assert node.mission.stats.rois == 1 and node.paused_selects == 12
    assert graph.states[-1]["paused_selects"] == 12


def test_a_shut_down_planner_aborts_the_scan_naming_it(rclpy_context):
    """A planner a lifecycle manager shut down (finalized) will never decide again: the
    mission aborts the scan with its answer, not "no goal left" and not an endless pause."""
    graph = Graph(rclpy_context, [(1.5, 1.0, "succeeded"), "finalized"])
    node = _mission(rclpy_context)
    assert _run(node, graph) == 1
    assert node.mission.termination.value == "aborted"
    assert "finalized" in node.mission.detail and node.mission.stats.rois == 1


def test_a_respawned_navigator_is_sent_the_goal_again(rclpy_context):
    """kill -9 of the navigator mid-goal (issue #17): its respawned instance never got the goal;
    the mission sees a new navigator (a new result publisher) and publishes the goal again,
    and the new instance's result ends the wait."""
    import math
    import threading

    from geometry_msgs.msg import PoseStamped

    node = _mission(rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    first = rclpy.create_node("navigator", context=rclpy_context)
    first.create_publisher(String, "/scanbot/navigation_result", qos.COMMAND)
    ex.add_node(first)
    runner = MissionRunner(node, ex)
    end = time.monotonic() + 10
    while not runner.navigators() and time.monotonic() < end:
        runner.spin(0.05)
    assert runner.navigators(), "the first navigator was never discovered"
    out = {}
    t = threading.Thread(target=lambda: out.update(r=runner.wait_result("roi", 0,
                                                                        (2.0, 3.0, math.nan))))  # fmt: skip
    t.start()
    time.sleep(0.5)
    ex.remove_node(first)
    first.destroy_node()  # the navigator dies before it answers
    second = rclpy.create_node("navigator", context=rclpy_context)
    pub = second.create_publisher(String, "/scanbot/navigation_result", qos.COMMAND)
    got = []

    def on_goal(msg):
        got.append((msg.pose.position.x, msg.pose.position.y, msg.pose.orientation.w))
        pub.publish(String(data=json.dumps({"source": "roi", "status": "succeeded",
                                            "reason": "", "goal_xy": [2.0, 3.0]})))  # fmt: skip

    second.create_subscription(PoseStamped, "/scanbot/roi_goal", on_goal, qos.COMMAND)
    ex.add_node(second)
    t.join(timeout=30)
    try:
        assert not t.is_alive(), "the mission never got a result from the new navigator"
        assert out["r"][0] is True and out["r"][2] == [2.0, 3.0]
        assert got and got[0] == (2.0, 3.0, 0.0), "any-heading goal: the zero quaternion"
        assert node.reissued >= 1 and node.state()["reissued_goals"] == node.reissued
    finally:
        ex.shutdown()
        second.destroy_node()
        node.destroy_node()


class ResettingGraph(Graph):
    """Graph plus reset services that log their calls, and a grid published with every frame
    as the quality map does (stamped now: the mission drops maps of the previous scan)."""

    def __init__(self, ctx, roi_answers, fail: str = ""):
        super().__init__(ctx, roi_answers)
        self.resets: list[str] = []
        for name in ("/test/reset_nav", "/test/reset_map"):
            self.node.create_service(Trigger, name, self._reset(name, fail == name))
        self.node.create_timer(0.2, lambda: self.grid_pub.publish(cv.grid_to_occupancy(
            GridMap(np.zeros((20, 20), np.int8), 0.1),
            self.node.get_clock().now().nanoseconds)))  # fmt: skip

    def _reset(self, name, fail):
        def handler(request, response):
            self.resets.append(name)
            response.success, response.message = not fail, "failed on purpose" if fail else "ok"
            return response

        return handler


def test_a_multi_scan_mission_resets_the_graph_between_scans(rclpy_context):
    """scans = 2: each scan runs to its end and is saved, the reset services are called once in
    order between the two, and the second scan starts afresh (its own ROI count, distance and
    time, scan = 2 in its state)."""
    graph = ResettingGraph(rclpy_context, [(1.5, 1.0, "succeeded"), None,
                                           (0.5, 1.5, "succeeded"), (1.0, 0.5, "succeeded")])  # fmt: skip
    node = _mission(rclpy_context, scans=2, reset_services=["/test/reset_nav", "/test/reset_map"])
    assert _run(node, graph) == 0
    assert graph.resets == ["/test/reset_nav", "/test/reset_map"]
    assert graph.saved == 2 and graph.calls == 5
    finals = {s["scan"]: s for s in graph.states if s["state"] == "finished"}
    assert set(finals) == {1, 2} and all(s["scans"] == 2 for s in finals.values())
    assert (finals[1]["rois"], finals[2]["rois"]) == (1, 2)
    assert finals[2]["time_s"] < node.now_s()  # the second scan's clock starts at its reset


def test_a_failed_reset_ends_the_run_before_the_next_scan(rclpy_context):
    graph = ResettingGraph(rclpy_context, [None, (1.5, 1.0, "succeeded")], fail="/test/reset_map")
    node = _mission(rclpy_context, scans=3, reset_services=["/test/reset_nav", "/test/reset_map"])
    assert _run(node, graph) == 1
    assert graph.resets == ["/test/reset_nav", "/test/reset_map"] and graph.calls == 1
    assert graph.saved == 1 and node.mission.stats.rois == 0  # scan 2 never started


def test_service_names_are_checked_when_the_node_starts():
    """A bad reset service name would have raised in create_client after the first scan."""
    import pytest

    from scanbot_bringup.config import MissionNodeConfig

    for bad in ("navigator/reset", "/a//b", "/a/", "/9x", "/a b"):
        with pytest.raises(ValueError, match="reset_services"):
            MissionNodeConfig(reset_services=(bad,))
    with pytest.raises(ValueError, match="save_services"):
        MissionNodeConfig(save_services=("",))
    with pytest.raises(ValueError, match="scans"):
        MissionNodeConfig(scans=0)
    assert MissionNodeConfig(scans=3).reset_services[0] == "/navigator/reset"


def test_a_request_the_restarted_planner_never_got_is_sent_again(rclpy_context):
    """Found by the kill table: the global policy was killed and respawned while the mission
    asked it for the next ROI; the request went to the dead instance, no answer came, and after
    30 s the scan ended "no goal left" at 16.7 m (SC −42 %). A request without an answer after
    service_retry_s is sent again and reaches the new instance."""
    graph = Graph(rclpy_context, [(1.5, 1.0, "succeeded")], restart_planner_after_s=1.5)
    node = _mission(rclpy_context, service_retry_s=0.5, service_timeout_s=15.0)
    t0 = time.monotonic()
    assert _run(node, graph) == 0
    assert time.monotonic() - t0 < 12.0
    assert node.retried_calls >= 2 and graph.states[-1]["retried_calls"] == node.retried_calls
    assert node.mission.stats.rois == 1 and node.mission.termination.value == "no_reachable_goal"


def test_a_planner_that_never_answers_aborts_the_scan_naming_it(rclpy_context):
    graph = Graph(rclpy_context, [], restart_planner_after_s=1000.0)  # dead all along
    node = _mission(rclpy_context, service_retry_s=0.5, service_timeout_s=2.0)
    assert _run(node, graph) == 1, "an aborted scan exits non-zero"
    assert graph.saved == 1, "what was scanned is still saved"
    assert node.mission.termination.value == "aborted"
    assert "global policy did not answer in 2 s" in node.mission.detail
    assert node.retried_calls >= 3


def test_a_slow_save_is_asked_once_not_resent(rclpy_context):
    """Found by the kill table's rerun: the select retry also re-sent the end-of-scan save
    every 5 s while the mesh export ran, and the graph saved again and again."""
    graph = Graph(rclpy_context, [(1.5, 1.0, "succeeded")])
    graph.save_s = 1.5
    node = _mission(rclpy_context, service_retry_s=0.3, service_timeout_s=10.0)
    assert _run(node, graph) == 0
    assert graph.saved == 1 and node.retried_calls == 0
