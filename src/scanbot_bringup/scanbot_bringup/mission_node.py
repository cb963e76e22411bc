"""The mission node: runs the mission state machine over the ROS graph, then exits.

It asks the planners through their ``std_srvs/Trigger`` services (``/global_policy/select``,
``/local_policy/select``), which publish the goals the navigator drives to, and follows the
navigator's ``/scanbot/navigation_result``. The start look-around is a few in-place heading
goals. It publishes its state as JSON on ``/scanbot/mission`` and in ``/diagnostics``, logs
progress (state, distance, explored area), calls the save services when the mission ends, and
exits with code 0 — the graph file marks it ``on_exit: shutdown``, so the launcher then stops
every node. With ``scans`` > 1 (a soak) it runs that many scans in the same graph, calling the
``reset_services`` (navigator, simulator, maps, planners) between two; its state carries
``scan`` / ``scans``.
"""

from __future__ import annotations

import json
import math
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger

from scanbot_bringup.config import MissionNodeConfig
from scanbot_bringup.console import format_progress
from scanbot_bringup.core.mission import (
    CommandKind,
    Mission,
    MissionConfig,
    Termination,
    parse_navigation_result,
)
from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.select_protocol import is_finalized, is_inactive, is_not_ready
from scanbot_common.core.transforms import matrix_to_se2, se2_to_matrix, wrap_angle
from scanbot_common.node_utils import JumpAwareTime, declare_config

#: The entries of /scanbot/progress, in order (its layout's dimension label lists them too).
PROGRESS_FIELDS = ("distance_m", "explored_m2", "rois", "nbvs", "failed_goals", "time_s")


def progress_message(state: dict) -> Float64MultiArray:
    """The mission state's numbers as a labelled Float64MultiArray (``data[i]`` =
    ``PROGRESS_FIELDS[i]``), so a plot can follow them without parsing JSON."""
    msg = Float64MultiArray(data=[float(state[k]) for k in PROGRESS_FIELDS])
    msg.layout.dim = [MultiArrayDimension(label=",".join(PROGRESS_FIELDS),
                                          size=len(PROGRESS_FIELDS), stride=len(PROGRESS_FIELDS))]  # fmt: skip
    return msg


class MissionNode(Node):
    def __init__(self, **kwargs):
        super().__init__("mission", **kwargs)
        self.cfg = declare_config(self, MissionNodeConfig)
        self.mission_cfg = declare_config(self, MissionConfig, "mission.")
        self.time = JumpAwareTime(self, on_jump=self._on_clock_jump)
        c = self.cfg
        self.rejected = 0
        self.scan = 0
        self.new_scan()
        self.forget_inputs()
        self.create_subscription(Odometry, c.pose_topic, self._on_pose, qos.COMMAND)
        self.create_subscription(OccupancyGrid, c.occupancy_topic, self._on_grid, qos.LATCHED)
        self.create_subscription(String, c.navigation_result_topic, self._on_result, qos.COMMAND)
        self.goal_pub = self.create_publisher(PoseStamped, c.nbv_goal_topic, qos.COMMAND)
        self.roi_pub = self.create_publisher(PoseStamped, c.roi_goal_topic, qos.COMMAND)
        self.state_pub = self.create_publisher(String, c.mission_topic, qos.LATCHED)
        self.progress_pub = self.create_publisher(Float64MultiArray, c.progress_topic, qos.COMMAND)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.COMMAND)
        self.global_cli = self.create_client(Trigger, c.global_select_service)
        self.local_cli = self.create_client(Trigger, c.local_select_service)

    def new_scan(self) -> None:
        """A fresh mission for the next scan; published before the graph is reset, so in the
        bag everything after the state with the new ``scan`` number belongs to that scan."""
        self.mission = Mission(self.mission_cfg)
        self.scan += 1
        self.reissued = 0
        self.retried_calls = 0  # planner requests sent again (no answer: a restarted server)
        self.paused_selects = 0  # planner answers "inactive (lifecycle)": the scan waited

    def forget_inputs(self) -> None:
        """Pose, map, distance and results start again (after the graph's reset): poses and
        grids stamped up to now belong to the previous scan (the simulator's clock jumps ahead
        on a reset, so the new scan's are later)."""
        self.scan_start_s = 0.0 if self.scan == 1 else self.now_s()
        self.min_stamp_ns = -1 if self.scan == 1 else self.get_clock().now().nanoseconds
        self.pose = None
        self.explored_m2 = 0.0
        self.distance_m = 0.0
        self.results: list[dict] = []

    # ------------------------------------------------------------------ inputs
    def _on_pose(self, msg: Odometry) -> None:
        try:
            st = cv.odometry_to_transform(msg)
            x, y, yaw = matrix_to_se2(st.T)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"pose rejected: {exc}", throttle_duration_sec=5.0)
            return
        if st.stamp_ns <= self.min_stamp_ns:
            return  # the previous scan's
        if self.pose is not None:
            self.distance_m += math.hypot(x - self.pose[0], y - self.pose[1])
        self.pose = (x, y, yaw)

    def _on_grid(self, msg: OccupancyGrid) -> None:
        try:
            g = cv.occupancy_to_grid(msg)
            stamp_ns = cv.time_to_ns(msg.header.stamp)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"occupancy rejected: {exc}", throttle_duration_sec=5.0)
            return
        if stamp_ns <= self.min_stamp_ns:
            return  # the previous scan's
        self.explored_m2 = float(np.count_nonzero(g.data >= 0)) * g.resolution_m**2

    def _on_result(self, msg: String) -> None:
        try:
            self.results.append(parse_navigation_result(msg.data))
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"{exc}: rejected", throttle_duration_sec=5.0)

    # ------------------------------------------------------------------ helpers
    def now_s(self) -> float:
        """Node time for timeouts and the scan's time: a jump of the clock is not elapsed."""
        return self.time.now_s()

    def _on_clock_jump(self, delta_ns: int) -> None:
        if delta_ns < 0:  # stamps from before the jump are later than the new ones
            self.min_stamp_ns = -1

    def scan_time_s(self) -> float:
        """Node-clock time since this scan began (since the clock's 0 for the first)."""
        return self.now_s() - self.scan_start_s

    def state(self) -> dict:
        s = self.mission.stats
        return {
            "state": self.mission.state.value,
            "termination": self.mission.termination.value if self.mission.termination else None,
            "detail": self.mission.detail,
            "rois": s.rois, "nbvs": s.nbvs, "failed_goals": s.failed_goals,
            "distance_m": round(self.distance_m, 3), "explored_m2": round(self.explored_m2, 2),
            "time_s": round(self.scan_time_s(), 2), "rejected_inputs": self.rejected,
            "reissued_goals": self.reissued, "retried_calls": self.retried_calls,
            "paused_selects": self.paused_selects,
            "scan": self.scan, "scans": self.cfg.scans,
        }  # fmt: skip

    def publish_state(self) -> None:
        st = self.state()
        self.state_pub.publish(String(data=json.dumps(st)))
        self.progress_pub.publish(progress_message(st))
        d = DiagnosticStatus(level=DiagnosticStatus.OK, name=self.get_fully_qualified_name(),
                             message=st["state"], hardware_id="scanbot")  # fmt: skip
        d.values = [KeyValue(key=k, value=str(v)) for k, v in st.items()]
        msg = DiagnosticArray(status=[d])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


class MissionRunner:
    """Drives a :class:`MissionNode` synchronously with its own executor (no callbacks race)."""

    def __init__(self, node: MissionNode, executor):
        self.node, self.ex = node, executor
        self._last_progress = -math.inf

    def spin(self, seconds: float = 0.05) -> None:
        self.ex.spin_once(timeout_sec=seconds)
        n = self.node
        if time.monotonic() - self._last_progress >= n.cfg.progress_period_s:
            self._last_progress = time.monotonic()
            st = n.state()
            n.get_logger().info(format_progress(  # the scan's status line parses it
                st["state"], st["distance_m"], n.mission.cfg.max_distance_m, st["explored_m2"],
                st["rois"], st["nbvs"], st["time_s"]))  # fmt: skip
            n.publish_state()

    def wait_ready(self) -> bool:
        n = self.node
        end = time.monotonic() + n.cfg.startup_timeout_s
        while time.monotonic() < end:
            services = n.global_cli.service_is_ready() and (
                not n.cfg.use_local_policy or n.local_cli.service_is_ready()
            )
            if services and n.pose is not None and n.explored_m2 > 0:
                return True
            self.spin(0.1)
        return False

    def call(self, client, resend: bool = False) -> Trigger.Response | None:
        """The service's answer, None after ``service_timeout_s``. The request waits for a
        server; with ``resend`` (the planners' ``select``: quick answers, a repeat costs a
        decision) it is sent again when ``service_retry_s`` pass without an answer — a server
        that was restarted meanwhile never received it (its predecessor died with it). The
        save and reset services are asked once: a save can take longer than the retry
        period, and a repeat would save again."""
        n = self.node
        end = time.monotonic() + n.cfg.service_timeout_s
        while time.monotonic() < end and rclpy.ok(context=n.context):
            if not client.service_is_ready():
                self.spin(0.05)
                continue
            fut = client.call_async(Trigger.Request())
            retry = min(end, time.monotonic() + n.cfg.service_retry_s) if resend else end
            while not fut.done() and time.monotonic() < retry:
                self.spin()
            if fut.done():
                return fut.result()
            client.remove_pending_request(fut)
            n.retried_calls += 1
            n.get_logger().warning(f"{client.service_name}: no answer after "
                                   f"{n.cfg.service_retry_s:.1f} s; asking again")  # fmt: skip
        return None

    def select(self, client, name: str) -> Trigger.Response | None:
        """A planner's select answer; a refusal for inputs it has not received yet is asked
        again every 0.25 s for ``input_wait_s`` (wall time) before it counts; a planner a
        lifecycle manager deactivated is asked again until it is active (the scan pauses)."""
        n = self.node
        end = time.monotonic() + n.cfg.input_wait_s
        while True:
            resp = self.call(client, resend=True)
            if resp is None or not is_not_ready(resp.success, resp.message):
                return resp
            if is_inactive(resp.success, resp.message):
                # paused by a lifecycle manager: the scan waits for its activation (the
                # input wait starts again then), it does not end for "no goal"
                n.paused_selects += 1
                n.get_logger().warning(f"{name}: {resp.message}; the scan waits until it is "
                                       "activated", throttle_duration_sec=10.0)  # fmt: skip
                end = time.monotonic() + n.cfg.input_wait_s
            if time.monotonic() >= end or not rclpy.ok(context=n.context):
                n.get_logger().warning(f"{name}: still '{resp.message}' after "
                                       f"{n.cfg.input_wait_s:.1f} s")  # fmt: skip
                return resp
            n.get_logger().info(f"{name}: {resp.message}; asking again",
                                throttle_duration_sec=2.0)  # fmt: skip
            pause = time.monotonic() + 0.25
            while time.monotonic() < pause:
                self.spin()

    def navigators(self) -> set[bytes]:
        """GIDs of the publishers of navigation results (one per navigator instance)."""
        n = self.node
        infos = n.get_publishers_info_by_topic(n.cfg.navigation_result_topic)
        return {bytes(i.endpoint_gid) for i in infos}

    def goal_readers(self, source: str) -> set[bytes]:
        """GIDs of the subscriptions to the goal topic of ``source`` (roi / nbv)."""
        n = self.node
        topic = n.cfg.roi_goal_topic if source == "roi" else n.cfg.nbv_goal_topic
        return {bytes(i.endpoint_gid) for i in n.get_subscriptions_info_by_topic(topic)}

    def reissue(self, source: str, goal) -> None:
        """Publish ``goal`` (x, y, yaw; NaN yaw = any heading) again on its ``source`` topic."""
        n = self.node
        x, y, yaw = (float(v) for v in goal)
        msg = cv.transform_to_pose_stamped(se2_to_matrix(x, y, 0.0 if math.isnan(yaw) else yaw),
                                           n.cfg.map_frame, n.get_clock().now().nanoseconds)  # fmt: skip
        if math.isnan(yaw):  # the zero quaternion: "any heading", as the planners send it
            q = msg.pose.orientation
            q.x = q.y = q.z = q.w = 0.0
        (n.roi_pub if source == "roi" else n.goal_pub).publish(msg)
        n.reissued += 1
        n.get_logger().warning(f"a new navigator instance appeared: {source} goal "
                               f"({x:.2f}, {y:.2f}) published again")  # fmt: skip

    def wait_result(self, source: str, since: int, goal=None) -> tuple[bool, str, tuple | None]:
        """The first navigation result for ``source`` goals after result number ``since``
        (counted before the goal was requested: a fast result may arrive while the planner's
        service call is still being answered): (succeeded, reason, goal_xy). With ``goal``
        (x, y, yaw), a navigator that restarts meanwhile is sent the goal again."""
        n = self.node
        start = n.now_s()
        seen = since
        known = self.navigators()
        readers = self.goal_readers(source)
        restarted = False  # a new navigator instance appeared; its goal reader not yet seen
        while n.now_s() - start < n.cfg.goal_timeout_s and rclpy.ok(context=n.context):
            for r in n.results[seen:]:
                if r.get("source") == source:
                    return r.get("status") == "succeeded", r.get("reason", ""), r.get("goal_xy")
            seen = len(n.results)
            self.spin()
            if goal is not None and n.cfg.reissue_goal_on_restart:
                now = self.navigators()
                if now - known and known:  # a new instance beside (or after) the known one
                    restarted = True
                known |= now
                # send the goal once the new instance's goal subscription is discovered too
                # (in either order): a goal published before that match is lost (volatile QoS)
                if restarted:
                    now_readers = self.goal_readers(source)
                    if now_readers - readers:
                        self.reissue(source, goal)
                        restarted, readers = False, now_readers
            self._report_progress()
            if n.mission.finished:
                return False, "mission finished", None
        return False, "no navigation result in time", None

    def _report_progress(self) -> None:
        n = self.node
        n.mission.on_progress(n.distance_m, n.scan_time_s())

    def look_around(self) -> None:
        n = self.node
        k = n.cfg.look_around_steps
        for i in range(1, k + 1):
            x, y, yaw = n.pose
            goal = cv.transform_to_pose_stamped(
                se2_to_matrix(x, y, wrap_angle(yaw + 2 * math.pi / k)), n.cfg.map_frame,
                n.get_clock().now().nanoseconds,
            )  # fmt: skip
            mark = len(n.results)
            n.goal_pub.publish(goal)
            ok, reason, _ = self.wait_result("nbv", mark)
            if not ok:
                n.get_logger().warning(f"look-around step {i}/{k}: {reason}")

    def run(self) -> int:
        """Every scan of ``scans``, with the graph reset between them; 0 when all ran."""
        n = self.node
        while True:
            code = self.run_scan()
            if code != 0 or n.scan >= n.cfg.scans or not rclpy.ok(context=n.context):
                return code
            n.new_scan()
            n.publish_state()
            if not self.reset_graph():
                return 1
            n.forget_inputs()

    def reset_graph(self) -> bool:
        """Call ``reset_services`` in order; False (logged) when one is missing or fails."""
        n = self.node
        for name in n.cfg.reset_services:
            cli = n.create_client(Trigger, name)
            try:
                if not cli.wait_for_service(timeout_sec=10.0):
                    n.get_logger().error(f"[mission] {name}: service not available; stopping")
                    return False
                resp = self.call(cli)
            finally:
                n.destroy_client(cli)
            if resp is None or not resp.success:
                why = resp.message if resp is not None else "no answer"
                n.get_logger().error(f"[mission] {name}: {why}; stopping")
                return False
            n.get_logger().info(f"[mission] {name}: {resp.message}")
        return True

    def run_scan(self) -> int:
        n = self.node
        if n.cfg.scans > 1:
            n.get_logger().info(f"[mission] scan {n.scan} of {n.cfg.scans}")
        if not self.wait_ready():
            n.get_logger().error("planners, pose or map not available: mission aborted")
            n.mission.abort("startup timeout")
            n.publish_state()
            return 1
        cmd = n.mission.start()
        mark = 0  # results seen before the goal now being driven was requested
        while cmd.kind is not CommandKind.FINISH and rclpy.ok(context=n.context):
            if cmd.kind is CommandKind.LOOK_AROUND:
                self.look_around()
                cmd = n.mission.on_look_around_done()
            elif cmd.kind is CommandKind.REQUEST_ROI:
                mark = len(n.results)
                resp = self.select(n.global_cli, "global policy")
                goal = None
                if resp is None or is_finalized(resp.success, resp.message):
                    # a planner that never answers (or was shut down) is a fault, not "no
                    # goal left"
                    why = (f"global policy did not answer in {n.cfg.service_timeout_s:.0f} s"
                           if resp is None else resp.message)  # fmt: skip
                    n.get_logger().error(why)
                    cmd = n.mission.abort(why)
                    continue
                if resp.success:
                    g = json.loads(resp.message)
                    goal = (g["x"], g["y"])
                else:
                    n.get_logger().info(f"global policy: {resp.message}")
                cmd = n.mission.on_roi(goal)
            elif cmd.kind is CommandKind.REQUEST_NBV:
                view = None
                mark = len(n.results)
                if n.cfg.use_local_policy:
                    resp = self.select(n.local_cli, "local policy")
                    if resp is None:
                        n.get_logger().error(f"local policy did not answer in "
                                             f"{n.cfg.service_timeout_s:.0f} s; this ROI ends")  # fmt: skip
                    elif resp.success:
                        v = json.loads(resp.message)
                        view = (v["x"], v["y"], v["yaw"])
                cmd = n.mission.on_nbv(view)
            elif cmd.kind is CommandKind.NAVIGATE:
                # the planner already published this goal; wait for the navigator's verdict
                ok, reason, goal_xy = self.wait_result(cmd.goal_kind, mark, cmd.goal)
                if n.mission.finished:
                    break
                gx, gy = (goal_xy or cmd.goal[:2])[:2]
                n.get_logger().info(f"{cmd.goal_kind} goal ({gx:.2f}, {gy:.2f}): "
                                    f"{'reached' if ok else 'failed: ' + reason}")  # fmt: skip
                cmd = n.mission.on_navigation_result(ok, goal_xy or cmd.goal[:2], reason)
        n.publish_state()
        st = n.state()
        n.get_logger().info(f"[mission] finished: {st['termination']} ({st['detail']}); {st}")
        for name in n.cfg.save_services:
            cli = n.create_client(Trigger, name)
            if cli.wait_for_service(timeout_sec=5.0):
                resp = self.call(cli)
                n.get_logger().info(f"[mission] {name}: {resp.message if resp else 'no answer'}")
            else:
                n.get_logger().warning(f"[mission] {name}: service not available")
            n.destroy_client(cli)
        for _ in range(10):  # let the latched final state go out
            self.spin(0.05)
        # a scan a planner fault ended (its outputs are saved above) is not a completed one
        return 1 if n.mission.termination is Termination.ABORTED else 0


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    code = 1
    try:
        node = MissionNode()
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        code = MissionRunner(node, ex).run()
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


if __name__ == "__main__":
    main()
