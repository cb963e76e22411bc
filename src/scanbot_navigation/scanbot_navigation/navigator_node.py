"""The navigator node: occupancy + pose + goals in; /cmd_vel, path, per-goal results out.

The control loop's pose (``node.pose_source``): the SLAM pose topic (the default), or every
odometry message composed with the latest map→odom on /tf (REP-105, as Nav2 controls), so
between two SLAM updates the robot is still placed at the odometry rate (the robot graph's).

Thin wrapper of :class:`scanbot_navigation.core.navigator.Navigator`. Results are
``std_msgs/String`` JSON (one object per goal: goal_id, source, status, reason, distance_m,
turns_left, turns_right, replans, ...), and the latest one is repeated in ``/diagnostics``.
``~/reset`` drops the goal, the costmap and the pose for the next scan of the same graph.
"""

from __future__ import annotations

import json
import math
import time
from typing import NamedTuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rcl_interfaces.msg import SetParametersResult
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from scanbot_common.conversions import (
    make_header,
    occupancy_to_grid,
    odometry_to_transform,
    pose_stamped_to_transform,
    tf_to_transform,
    transform_to_pose_stamped,
)
from scanbot_common.core.transforms import check_finite, matrix_to_se2, se2_to_matrix
from scanbot_common.node_utils import (
    JumpAwareTime,
    ManagedNode,
    RejectCounter,
    add_reset_service,
    run_node,
)
from scanbot_common.qos import TF, qos_from_name
from scanbot_navigation.config import NavigatorConfig
from scanbot_navigation.core.navigator import Navigator, NavResult


class _PendingGoal(NamedTuple):
    """A goal received before the first occupancy grid (``recovery.map_wait_s``)."""

    x: float
    y: float
    yaw: float | None
    frame: str
    source: str
    wall_s: float  # time.monotonic() when it arrived


class NavigatorNode(ManagedNode):
    def __init__(self, **kwargs):
        super().__init__("navigator", **kwargs)
        defaults = NavigatorConfig().flat()
        for name, value in defaults.items():
            self.declare_parameter(name, value)
        self.cfg = NavigatorConfig().with_flat(
            {name: self.get_parameter(name).value for name in defaults}
        )
        self.nav = Navigator(self.cfg)
        self.time = JumpAwareTime(self)
        nc = self.cfg.node
        self.create_subscription(
            OccupancyGrid, nc.occupancy_topic, self._on_occupancy, qos_from_name(nc.occupancy_qos)
        )
        if nc.pose_source == "pose_topic":
            self.create_subscription(
                Odometry, nc.pose_topic, self._on_pose, qos_from_name(nc.pose_qos)
            )
        else:
            self.create_subscription(
                Odometry, nc.odom_topic, self._on_odom, qos_from_name(nc.pose_qos)
            )
            self.create_subscription(TFMessage, "/tf", self._on_tf, TF)
        goal_qos = qos_from_name(nc.goal_qos)
        self.create_subscription(
            PoseStamped, nc.roi_goal_topic, lambda m: self._on_goal(m, "roi"), goal_qos
        )
        self.create_subscription(
            PoseStamped, nc.nbv_goal_topic, lambda m: self._on_goal(m, "nbv"), goal_qos
        )
        self.cmd_pub = self.create_publisher(
            Twist, nc.cmd_vel_topic, qos_from_name(nc.cmd_vel_qos)
        )
        self.path_pub = self.create_publisher(Path, nc.path_topic, qos_from_name(nc.path_qos))
        self.result_pub = self.create_publisher(
            String, nc.result_topic, qos_from_name(nc.result_qos)
        )
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._pose: tuple[float, float, float] | None = None
        self._pose_time_s = -math.inf
        self._T_map_odom = None  # latest map→odom (pose_source odometry_tf) and when it came
        self._map_odom_time_s = -math.inf
        self.pose_updates = 0  # poses the control loop has been given
        self.rejects = RejectCounter(self)  # skipped inputs by reason, in /diagnostics
        self._stopped = True
        self._last_level = DiagnosticStatus.OK
        self._pending: _PendingGoal | None = None
        add_reset_service(self, self.reset_scan)
        self.create_timer(1.0 / nc.control_rate_hz, self._on_control)
        self.create_timer(1.0 / nc.diagnostics_rate_hz, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"navigator: goals on {nc.roi_goal_topic}, {nc.nbv_goal_topic}; results on "
            f"{nc.result_topic}"
        )
        self.start_lifecycle()

    # ---------------------------------------------------------------- helpers
    def _now_s(self) -> float:
        """Node time for ages and timeouts: a jump of the clock is not elapsed time."""
        return self.time.now_s()

    def _on_set_parameters(self, params) -> SetParametersResult:
        try:
            new = self.cfg.with_flat({p.name: p.value for p in params})
        except ValueError as e:
            return SetParametersResult(successful=False, reason=str(e))
        if new.node != self.cfg.node:
            return SetParametersResult(
                successful=False, reason="node.* parameters (topics, QoS, rates) need a restart"
            )
        self.cfg = new
        self.nav.reconfigure(new)
        return SetParametersResult(successful=True)

    def on_inactive(self) -> None:
        """Deactivated (or shut down): the goal — and a goal held for the first map — ends
        with a result (``aborted: navigator inactive (lifecycle)``), the base is stopped; the
        costmap and pose stay. Goals that come while inactive are rejected with a result."""
        reason = "navigator inactive (lifecycle)"
        p, self._pending = self._pending, None
        if p is not None:
            self._reject(p.source, reason, xy=(p.x, p.y), count=False)
        self._publish_result(self.nav.cancel(reason, self._now_s()))
        self.cmd_pub.publish(Twist())
        self._stopped = True

    def reset_scan(self) -> str:
        """``~/reset``: the next scan of the run. The goal (and a held one) is dropped without a
        result, the base stopped, the costmap, pose and map→odom forgotten until new ones come
        (the robot is somewhere else now); parameters and rejection counts are kept."""
        goal = self.nav.goal
        self.nav = Navigator(self.cfg)
        self._pending = None
        self._pose, self._pose_time_s = None, -math.inf
        self._T_map_odom, self._map_odom_time_s = None, -math.inf
        self.cmd_pub.publish(Twist())
        self._stopped = True
        self._last_level = DiagnosticStatus.OK
        return "goal dropped, base stopped" if goal is not None else "idle, base stopped"

    # ---------------------------------------------------------------- callbacks
    def _on_occupancy(self, msg: OccupancyGrid) -> None:
        try:
            grid = occupancy_to_grid(msg)
            self.nav.set_map(grid)
        except ValueError as e:
            self.rejects("bad_occupancy", str(e))
            return
        if self._pending is not None:
            p, self._pending = self._pending, None
            self._start_goal(p.x, p.y, p.yaw, p.frame, p.source)

    def _on_pose(self, msg: Odometry) -> None:
        try:
            st = odometry_to_transform(msg)
        except ValueError as e:
            self.rejects("bad_pose", str(e))
            return
        if st.frame_id != self.cfg.node.map_frame:
            self.rejects("wrong_pose_frame",
                         f"frame {st.frame_id!r} is not {self.cfg.node.map_frame!r}")  # fmt: skip
            return
        self._set_pose(st.T)

    def _pose_input(self) -> str:
        nc = self.cfg.node
        if nc.pose_source == "pose_topic":
            return nc.pose_topic
        return f"{nc.odom_topic} + map→odom on /tf"

    def _set_pose(self, T_map_base) -> None:
        self._pose = matrix_to_se2(T_map_base)
        self._pose_time_s = self._now_s()
        self.pose_updates += 1

    def _on_tf(self, msg: TFMessage) -> None:
        nc = self.cfg.node
        for edge in msg.transforms:
            if edge.header.frame_id != nc.map_frame or edge.child_frame_id != nc.odom_frame:
                continue
            try:
                self._T_map_odom = tf_to_transform(edge).T
            except ValueError as e:
                self.rejects("bad_map_odom", str(e))
                continue
            self._map_odom_time_s = self._now_s()

    def _on_odom(self, msg: Odometry) -> None:
        """odom→base_link composed with the latest map→odom: the pose at the odometry rate."""
        nc = self.cfg.node
        try:
            st = odometry_to_transform(msg)
        except ValueError as e:
            self.rejects("bad_odometry", str(e))
            return
        if st.frame_id != nc.odom_frame:
            self.rejects("wrong_odometry_frame", f"frame {st.frame_id!r} is not {nc.odom_frame!r}")
            return
        if self._T_map_odom is None:
            return  # not localised yet
        if self._now_s() - self._map_odom_time_s > nc.map_odom_timeout_s:
            self.get_logger().warning(
                f"map→odom on /tf is {self._now_s() - self._map_odom_time_s:.1f} s old "
                f"(> {nc.map_odom_timeout_s} s): not placing the robot on odometry alone",
                throttle_duration_sec=5.0,
            )
            return
        self._set_pose(self._T_map_odom @ st.T)

    def _on_goal(self, msg: PoseStamped, source: str) -> None:
        if not self.active:
            self.drop_inactive(f"goal_{source}")  # counted there, not as a bad input
            self._reject(source, f"navigator is {self.lifecycle_state} (lifecycle)", count=False)
            return
        q = msg.pose.orientation
        try:
            if (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 0.0):  # "any heading" (a common idiom)
                p = msg.pose.position
                x, y, _ = check_finite([p.x, p.y, p.z], "PoseStamped.pose.position")
                yaw = None
            else:
                x, y, yaw = matrix_to_se2(pose_stamped_to_transform(msg).T)
        except ValueError as e:
            self._reject(source, f"invalid goal: {e}")
            return
        if self.nav.costmap is None and self.cfg.recovery.map_wait_s > 0:
            p = self._pending
            if p is not None:
                self._reject(p.source, "replaced by a newer goal before the first occupancy "
                             "grid", xy=(p.x, p.y))  # fmt: skip
            self._pending = _PendingGoal(x, y, yaw, msg.header.frame_id, source, time.monotonic())
            self.get_logger().info(
                f"goal from {source} ({x:.2f}, {y:.2f}) held until the first occupancy grid"
            )
            return
        self._start_goal(x, y, yaw, msg.header.frame_id, source)

    def _start_goal(self, x, y, yaw, frame: str, source: str) -> None:
        now = self._now_s()
        decision = self.nav.set_goal(x, y, yaw, frame, source, now)
        if decision.preempted is not None:
            self._publish_result(decision.preempted)
        if not decision.accepted:
            self._reject(source, decision.reason, decision.goal_id, (x, y))
            return
        self.get_logger().info(f"goal {decision.goal_id} from {source}: ({x:.2f}, {y:.2f})")

    def _reject(self, source, reason, goal_id=None, xy=None, count: bool = True) -> None:
        if count:
            self.rejects(f"goal_{source}", reason)  # counted, logged; the result says why too
        out = {"goal_id": goal_id, "source": source, "status": "rejected", "reason": reason,
               "goal_xy": None if xy is None else [float(v) for v in xy]}  # fmt: skip
        self._last_level = DiagnosticStatus.WARN
        self.result_pub.publish(String(data=json.dumps(out, allow_nan=False)))

    def _on_control(self) -> None:
        if not self.active:
            return  # on_inactive stopped the base and ended the goal
        now = self._now_s()
        wait = self.cfg.recovery.map_wait_s
        p = self._pending
        if p is not None and time.monotonic() - p.wall_s > wait:
            self._pending = None
            self._reject(p.source, f"no occupancy grid received in {wait:.1f} s", xy=(p.x, p.y))
        if self.nav.goal is None:
            if not self._stopped:
                self.cmd_pub.publish(Twist())
                self._stopped = True
            return
        rec = self.cfg.recovery
        if self._pose is None or now - self._pose_time_s > rec.pose_timeout_s:
            self.cmd_pub.publish(Twist())  # hold still until the pose is back
            if now - max(self._pose_time_s, self.nav.goal.t0) > rec.pose_lost_abort_s:
                res = self.nav.cancel(
                    f"no pose from {self._pose_input()} for {rec.pose_lost_abort_s:.1f} s", now
                )
                self._publish_result(res)
            else:
                self.get_logger().warning(
                    f"no pose from {self._pose_input()} for {rec.pose_timeout_s:.1f} s: "
                    "holding the goal, base stopped", throttle_duration_sec=5.0,
                )  # fmt: skip
            return
        out = self.nav.step(*self._pose, now)
        cmd = Twist()
        cmd.linear.x = out.command.linear_mps
        cmd.angular.z = out.command.angular_radps
        self.cmd_pub.publish(cmd)
        self._stopped = False
        if out.path_xy is not None:
            self._publish_path(out.path_xy, self.get_clock().now().nanoseconds)
        for res in out.results:
            self._publish_result(res)

    def _publish_path(self, path_xy, stamp_ns: int) -> None:
        frame = self.cfg.node.map_frame
        msg = Path(header=make_header(frame, stamp_ns))
        msg.poses = [
            transform_to_pose_stamped(se2_to_matrix(float(x), float(y), 0.0), frame, stamp_ns)
            for x, y in path_xy
        ]
        self.path_pub.publish(msg)

    def _publish_result(self, res: NavResult | None) -> None:
        if res is None:
            return
        d = res.to_dict()
        self.get_logger().info(
            f"goal {res.goal_id} {res.status}: {res.reason} ({res.distance_m:.2f} m, "
            f"turns L{res.turns_left}/R{res.turns_right}, {res.replans} replans"
            + (", narrow-passage retry)" if res.narrow_passage else ")")
        )
        self._last_level = (
            DiagnosticStatus.OK if res.status == "succeeded" else DiagnosticStatus.WARN
        )
        self.result_pub.publish(String(data=json.dumps(d, allow_nan=False)))
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        st = dict(self.nav.status())
        st["pose_source"] = self._pose_input()
        st["rejected_total"] = self.rejects.total
        st["last_rejection"] = self.rejects.last_reason
        st.update({f"rejected.{k}": v for k, v in sorted(self.rejects.counts.items())})
        st["pose_updates"] = self.pose_updates
        st["clock_jumps"] = self.time.jumps
        st.update(self.lifecycle_diagnostics())
        if self.cfg.node.pose_source == "odometry_tf":
            age = self._now_s() - self._map_odom_time_s
            st["map_odom_age_s"] = round(age, 3) if math.isfinite(age) else "never"
        status = DiagnosticStatus(
            level=self._last_level, name="scanbot/navigator", hardware_id="scanbot",
            message=str(st["state"]),
        )  # fmt: skip
        status.values = [
            KeyValue(key=k, value=json.dumps(v) if not isinstance(v, str) else v)
            for k, v in st.items()
        ]
        msg = DiagnosticArray(header=make_header("", self.get_clock().now().nanoseconds))
        msg.status = [status]
        self.diag_pub.publish(msg)


def main(args=None):
    run_node(NavigatorNode, args)


if __name__ == "__main__":
    main()
