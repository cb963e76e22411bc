"""The navigator node with real rclpy, in-process, on a private ROS domain."""

import json
import math
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from scanbot_common.conversions import (
    grid_to_occupancy,
    tf_message,
    transform_to_odometry,
    transform_to_tf,
)
from scanbot_common.core.grid import GridMap
from scanbot_common.core.transforms import se2_to_matrix
from scanbot_common.qos import COMMAND, LATCHED, TF
from scanbot_navigation.navigator_node import NavigatorNode


def goal_msg(x, y, frame="map", yaw=0.0):
    m = PoseStamped()
    m.header.frame_id = frame
    m.pose.position.x, m.pose.position.y = float(x), float(y)
    m.pose.orientation.z, m.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return m


class Harness:
    """The navigator node and a probe node that feeds it and records what it publishes."""

    def __init__(self, ctx, pose_source="pose_topic", node_cls=NavigatorNode):
        self.node = node_cls(
            context=ctx, parameter_overrides=[Parameter("node.pose_source", value=pose_source)]
        )
        self.probe = probe = rclpy.create_node("probe", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(probe)
        self.results, self.paths, self.cmds = [], [], []
        probe.create_subscription(String, "/scanbot/navigation_result",
                                  lambda m: self.results.append(json.loads(m.data)), COMMAND)  # fmt: skip
        probe.create_subscription(Path, "/scanbot/path", self.paths.append, COMMAND)
        probe.create_subscription(Twist, "/cmd_vel", self.cmds.append, COMMAND)
        self.map_pub = probe.create_publisher(OccupancyGrid, "/scanbot/occupancy", LATCHED)
        self.pose_pub = probe.create_publisher(Odometry, "/scanbot/pose", COMMAND)
        self.odom_pub = probe.create_publisher(Odometry, "/odom", COMMAND)
        self.tf_pub = probe.create_publisher(TFMessage, "/tf", TF)
        self.roi_pub = probe.create_publisher(PoseStamped, "/scanbot/roi_goal", COMMAND)
        self.nbv_pub = probe.create_publisher(PoseStamped, "/scanbot/nbv_goal", COMMAND)

    def spin_until(self, cond, timeout=10.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not cond():
            self.ex.spin_once(timeout_sec=0.05)
        return cond()

    def drive_a_goal(self):
        """An empty grid, a pose at (0.5, 0.5) and an NBV goal at (3, 2), until the node
        drives; returns the pose message (to send again)."""
        assert self.spin_until(lambda: self.nbv_pub.get_subscription_count() > 0)
        self.map_pub.publish(grid_to_occupancy(GridMap(np.zeros((60, 80), np.int8), 0.05)))
        assert self.spin_until(lambda: self.node.nav.costmap is not None)
        pose = transform_to_odometry(se2_to_matrix(0.5, 0.5, 0.0), "map", "base_link")
        self.pose_pub.publish(pose)
        self.nbv_pub.publish(goal_msg(3.0, 2.0))
        assert self.spin_until(lambda: any(c.linear.x or c.angular.z for c in self.cmds))
        return pose

    def close(self):
        self.ex.shutdown()
        self.probe.destroy_node()
        self.node.destroy_node()


def test_node_rejects_bad_goals_survives_and_publishes_a_path(rclpy_context):
    h = Harness(rclpy_context)
    node, results, paths, cmds = h.node, h.results, h.paths, h.cmds
    map_pub, pose_pub, roi_pub, nbv_pub = h.map_pub, h.pose_pub, h.roi_pub, h.nbv_pub
    spin_until = h.spin_until
    node.set_parameters([Parameter("costmap.robot_radius_m", value=0.2),
                         Parameter("recovery.pose_lost_abort_s", value=3.0),
                         Parameter("recovery.map_wait_s", value=1.0)])  # fmt: skip
    try:
        # Before any map: held for recovery.map_wait_s (1 s here), then rejected with a reason.
        assert spin_until(lambda: roi_pub.get_subscription_count() > 0)
        t0 = time.monotonic()
        roi_pub.publish(goal_msg(1.0, 1.0))
        assert spin_until(lambda: len(results) == 1)
        assert time.monotonic() - t0 >= 0.9, "rejected before map_wait_s"
        assert results[0]["status"] == "rejected" and "no occupancy grid" in results[0]["reason"]

        data = np.zeros((60, 80), np.int8)
        data[:, 40] = 100
        data[20:40, 40] = 0  # a 1 m door
        map_pub.publish(grid_to_occupancy(GridMap(data, 0.05)))
        assert spin_until(lambda: node.nav.costmap is not None)
        pose_pub.publish(transform_to_odometry(se2_to_matrix(0.5, 0.5, 0.0), "map", "base_link"))

        bad = [goal_msg(float("nan"), 1.0), goal_msg(1.0, 1.0, frame="odom"),
               goal_msg(10.0, 1.0), goal_msg(-1.0, 1.0)]  # fmt: skip
        for m in bad:
            roi_pub.publish(m)
        assert spin_until(lambda: len(results) == 5)
        reasons = [r["reason"] for r in results[1:]]
        assert all(r["status"] == "rejected" for r in results[1:])
        assert "NaN" in reasons[0] and "frame" in reasons[1]
        assert "outside" in reasons[2] and "outside" in reasons[3]

        # A good goal through the door: a path and motion commands come out.
        nbv_pub.publish(goal_msg(3.5, 1.5, yaw=1.0))
        assert spin_until(lambda: len(paths) > 0 and any(c.angular.z or c.linear.x for c in cmds))
        path = np.array([[p.pose.position.x, p.pose.position.y] for p in paths[-1].poses])
        assert paths[-1].header.frame_id == "map" and len(path) > 20
        assert np.allclose(path[-1], [3.5, 1.5])
        assert (np.abs(path[:, 0] - 2.025) > 0.2).all() or (
            (path[np.abs(path[:, 0] - 2.025) < 0.2][:, 1] > 1.0).all()
            and (path[np.abs(path[:, 0] - 2.025) < 0.2][:, 1] < 2.0).all()
        ), "the path must pass through the door"

        # A new goal preempts; the old one is reported aborted.
        roi_pub.publish(goal_msg(0.5, 2.5))
        assert spin_until(lambda: any(r["status"] == "aborted" for r in results))
        pre = [r for r in results if r["status"] == "aborted"][0]
        assert "preempted" in pre["reason"] and pre["source"] == "nbv"
        # Without fresh poses the robot is stopped at once (pose_timeout_s) but the goal is
        # held; it is aborted only when the pose stays missing for pose_lost_abort_s.
        t0 = time.monotonic()
        assert spin_until(lambda: cmds[-1].linear.x == 0.0 and cmds[-1].angular.z == 0.0)
        n_before = len(results)
        assert spin_until(lambda: any("no pose" in r["reason"] for r in results), timeout=8.0)
        assert time.monotonic() - t0 > 1.5, "aborted before pose_lost_abort_s"
        assert len(results) == n_before + 1 and "3.0 s" in results[-1]["reason"]
        assert cmds[-1].linear.x == 0.0 and cmds[-1].angular.z == 0.0

        # Parameters are validated with a reason; the node survives all of this.
        res = node.set_parameters([Parameter("controller.arrival_radius_m", value=-1.0)])
        assert not res[0].successful and "arrival_radius_m" in res[0].reason
        res = node.set_parameters([Parameter("controller.arrival_radius_m", value=0.25)])
        assert res[0].successful and node.nav.cfg.controller.arrival_radius_m == 0.25
        res = node.set_parameters([Parameter("costmap.robot_radius_m", value=0.25)])
        assert res[0].successful and node.nav.costmap.cfg.robot_radius_m == 0.25
    finally:
        h.close()


def test_a_goal_that_overtakes_the_first_grid_is_started_when_the_grid_arrives(rclpy_context):
    """Regression: at startup the mission's first look-around goal reached the navigator
    before the first occupancy grid did and was rejected; the scan then ended at once."""
    h = Harness(rclpy_context)
    node, results, paths = h.node, h.results, h.paths
    map_pub, pose_pub, nbv_pub, spin_until = h.map_pub, h.pose_pub, h.nbv_pub, h.spin_until
    try:
        assert spin_until(lambda: nbv_pub.get_subscription_count() > 0)
        nbv_pub.publish(goal_msg(1.0, 2.0))  # superseded by the next one: reported
        nbv_pub.publish(goal_msg(1.5, 1.0, yaw=0.5))
        assert spin_until(lambda: len(results) == 1)
        assert results[0]["status"] == "rejected" and "replaced" in results[0]["reason"]
        spin_until(lambda: False, 0.5)
        assert len(results) == 1 and node.nav.goal is None  # held, not rejected
        pose_pub.publish(transform_to_odometry(se2_to_matrix(0.5, 0.5, 0.0), "map", "base_link"))
        map_pub.publish(grid_to_occupancy(GridMap(np.zeros((60, 80), np.int8), 0.05)))
        assert spin_until(lambda: node.nav.goal is not None and len(paths) > 0)
        assert (node.nav.goal.x, node.nav.goal.y) == (1.5, 1.0) and node.nav.goal.source == "nbv"
        assert len(results) == 1
    finally:
        h.close()


def test_the_control_loop_gets_a_fresh_pose_every_step_from_odometry_and_map_to_odom(
    rclpy_context,
):
    """pose_source odometry_tf (the robot graph's): the SLAM pose comes once (map→odom), odometry
    keeps coming at 50 Hz, and every 10 Hz control step drives on a pose younger than one
    odometry period; the pose is map→odom ∘ odom→base_link, and a map→odom older than its
    timeout places the robot no more."""
    from scanbot_navigation.config import NodeConfig

    assert NodeConfig().pose_source == "pose_topic", "the default: it scanned better in sim"
    ages, poses = [], []

    class Watched(NavigatorNode):
        def _on_control(self):  # what each control step is given
            ages.append(self._now_s() - self._pose_time_s)
            poses.append(self._pose)
            super()._on_control()

    h = Harness(rclpy_context, pose_source="odometry_tf", node_cls=Watched)
    try:
        g = GridMap(np.zeros((100, 100), np.int8), 0.05, (0.0, 0.0))
        h.map_pub.publish(grid_to_occupancy(g))
        T_map_odom = se2_to_matrix(1.0, 2.0, math.pi / 2)
        h.tf_pub.publish(tf_message(transform_to_tf(T_map_odom, "map", "odom")))
        assert h.spin_until(lambda: h.node._T_map_odom is not None)
        ages.clear()
        poses.clear()
        h.nbv_pub.publish(goal_msg(3.5, 3.5))
        t_end = time.monotonic() + 2.0
        x = 0.0
        while time.monotonic() < t_end:
            x += 0.005  # odometry creeping forward at 50 Hz
            h.odom_pub.publish(transform_to_odometry(se2_to_matrix(x, 0.0, 0.0), "odom",
                                                     "base_link"))  # fmt: skip
            end = time.monotonic() + 0.02
            while time.monotonic() < end:
                h.ex.spin_once(timeout_sec=0.005)
        steps = [a for a in ages if math.isfinite(a)]
        assert len(steps) >= 10, ages
        assert max(steps[1:]) < 0.1, steps  # fresher than one control period, every step
        assert len({p for p in poses if p is not None}) >= len(steps) - 2, "a new pose each step"
        px, py, pyaw = h.node._pose
        assert abs(px - 1.0) < 1e-6 and abs(py - (2.0 + x)) < 0.02  # map→odom ∘ odometry
        assert abs(pyaw - math.pi / 2) < 1e-6
        # a stale map→odom: the pose is no longer refreshed from odometry
        h.node._map_odom_time_s -= 10.0
        before = h.node.pose_updates
        h.odom_pub.publish(transform_to_odometry(se2_to_matrix(x, 0.0, 0.0), "odom", "base_link"))
        h.spin_until(lambda: False, timeout=0.3)
        assert h.node.pose_updates == before
    finally:
        h.close()


def test_reset_drops_the_goal_and_the_map_and_stops_the_base(rclpy_context):
    """~/reset (between two scans of one graph): the goal goes without a result, the base gets
    a stop command, the costmap and pose are forgotten; a goal after the reset waits for a
    new grid, and with one it is driven."""
    from std_srvs.srv import Trigger

    h = Harness(rclpy_context)
    node, results, cmds, spin_until = h.node, h.results, h.cmds, h.spin_until
    try:
        pose = h.drive_a_goal()
        cli = h.probe.create_client(Trigger, "/navigator/reset")
        assert spin_until(cli.service_is_ready)
        n_results = len(results)
        fut = cli.call_async(Trigger.Request())
        assert spin_until(fut.done) and fut.result().success
        assert "goal dropped" in fut.result().message
        assert node.nav.goal is None and node.nav.costmap is None and node._pose is None
        assert spin_until(lambda: cmds[-1].linear.x == 0.0 and cmds[-1].angular.z == 0.0)
        stop = len(cmds)
        spin_until(lambda: False, 0.3)
        assert len(results) == n_results, "a dropped goal is not reported"
        assert all(c.linear.x == 0.0 and c.angular.z == 0.0 for c in cmds[stop:])
        h.nbv_pub.publish(goal_msg(1.0, 1.0))  # held until the new scan's first grid
        spin_until(lambda: False, 0.3)
        assert node.nav.goal is None and node._pending is not None
        h.map_pub.publish(grid_to_occupancy(GridMap(np.zeros((60, 80), np.int8), 0.05)))
        h.pose_pub.publish(pose)
        assert spin_until(lambda: node.nav.goal is not None)
    finally:
        h.close()


def test_a_clock_that_jumps_ahead_neither_aborts_the_goal_nor_stops_the_robot(rclpy_context):
    """/clock 30 s ahead (more than pose_lost_abort_s, 10 s) while driving on fresh poses:
    before, the pose looked 30 s old at the next control step and the goal was aborted
    ("no pose for 10.0 s"); the jump is not elapsed time, so the goal goes on."""
    from rosgraph_msgs.msg import Clock

    from scanbot_common.conversions import ns_to_time

    def sim_time_node(context, parameter_overrides):
        return NavigatorNode(context=context, parameter_overrides=[
            *parameter_overrides, Parameter("use_sim_time", value=True)])  # fmt: skip

    h = Harness(rclpy_context, node_cls=sim_time_node)
    node, results, cmds, spin_until = h.node, h.results, h.cmds, h.spin_until
    clock = h.probe.create_publisher(Clock, "/clock", 10)
    t = [10.0]

    def advance(dt, steps, poses=True):
        for _ in range(steps):
            t[0] += dt
            clock.publish(Clock(clock=ns_to_time(round(t[0] * 1e9))))
            if poses:
                h.pose_pub.publish(transform_to_odometry(
                    se2_to_matrix(0.5, 0.5, 0.0), "map", "base_link", round(t[0] * 1e9)))  # fmt: skip
            spin_until(lambda: False, 0.05)

    try:
        assert spin_until(lambda: h.nbv_pub.get_subscription_count() > 0)
        advance(0.05, 5)
        h.map_pub.publish(grid_to_occupancy(GridMap(np.zeros((60, 80), np.int8), 0.05)))
        assert spin_until(lambda: node.nav.costmap is not None)
        h.nbv_pub.publish(goal_msg(3.0, 2.0))
        advance(0.05, 20)
        assert node.nav.goal is not None and any(c.linear.x or c.angular.z for c in cmds)
        t[0] += 30.0  # the jump; the next pose comes a few control steps later (SLAM: 10 Hz)
        advance(0.05, 4, poses=False)
        advance(0.05, 20)
        assert node.time.jumps == 1
        assert node.nav.goal is not None, [r["reason"] for r in results]
        assert not any("no pose" in r["reason"] for r in results)
        assert any(c.linear.x or c.angular.z for c in cmds[-5:])
    finally:
        h.close()


def test_lifecycle_deactivate_ends_the_goal_refuses_new_ones_and_activate_resumes(rclpy_context):
    """The navigator is a managed node, driven here over DDS as a lifecycle manager would:
    deactivated mid-goal, the goal ends with a result and the base stops; a goal sent while
    inactive is answered "rejected" (counted as an inactive drop, not a bad input) and never
    driven; activated again, the next goal is driven; cleanup drops the costmap."""
    from scanbot_common.testing import lifecycle_state, lifecycle_transition

    h = Harness(rclpy_context)
    node, results, cmds, spin_until = h.node, h.results, h.cmds, h.spin_until
    try:
        assert lifecycle_state(h.probe, "navigator", spin_until) == "active"  # autostart
        pose = h.drive_a_goal()

        assert lifecycle_transition(h.probe, "navigator", "deactivate", spin_until)
        assert spin_until(lambda: any(r["status"] == "aborted" for r in results))
        ended = [r for r in results if r["status"] == "aborted"][-1]
        assert "inactive" in ended["reason"]
        assert node.nav.goal is None and node.nav.costmap is not None  # the map stays
        assert spin_until(lambda: cmds[-1].linear.x == 0.0 and cmds[-1].angular.z == 0.0)
        stop = len(cmds)
        n_results = len(results)
        rejects = node.rejects.total
        h.nbv_pub.publish(goal_msg(1.0, 1.0))
        assert spin_until(lambda: len(results) > n_results)
        assert results[-1]["status"] == "rejected" and "inactive" in results[-1]["reason"]
        spin_until(lambda: False, 0.3)
        assert node.nav.goal is None
        assert all(c.linear.x == 0.0 and c.angular.z == 0.0 for c in cmds[stop:])
        assert node.inactive_drops["goal_nbv"] == 1 and node.rejects.total == rejects
        assert node.lifecycle_diagnostics()["lifecycle_state"] == "inactive"

        assert lifecycle_transition(h.probe, "navigator", "activate", spin_until)
        h.pose_pub.publish(pose)
        h.nbv_pub.publish(goal_msg(3.0, 2.0))
        assert spin_until(lambda: node.nav.goal is not None)
        assert spin_until(lambda: any(c.linear.x or c.angular.z for c in cmds[stop:]))

        assert lifecycle_transition(h.probe, "navigator", "deactivate", spin_until)
        assert lifecycle_transition(h.probe, "navigator", "cleanup", spin_until)
        assert lifecycle_state(h.probe, "navigator", spin_until) == "unconfigured"
        assert node.nav.costmap is None and node._pose is None
        assert not lifecycle_transition(
            h.probe, "navigator", "activate", spin_until
        )  # not from unconfigured
    finally:
        h.close()


def test_with_autostart_false_the_navigator_waits_unconfigured(rclpy_context):
    """``autostart:=false``: the node comes up unconfigured and drives nothing until a
    lifecycle manager configures and activates it."""
    from scanbot_common.testing import lifecycle_state, lifecycle_transition, spinner

    node = NavigatorNode(context=rclpy_context,
                         parameter_overrides=[Parameter("autostart", value=False)])  # fmt: skip
    probe = rclpy.create_node("probe", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(probe)
    spin_until = spinner(ex)
    try:
        assert lifecycle_state(probe, "navigator", spin_until) == "unconfigured"
        assert not node.active
        assert lifecycle_transition(probe, "navigator", "configure", spin_until)
        assert lifecycle_transition(probe, "navigator", "activate", spin_until)
        assert node.active and lifecycle_state(probe, "navigator", spin_until) == "active"
    finally:
        ex.shutdown()
        probe.destroy_node()
        node.destroy_node()
