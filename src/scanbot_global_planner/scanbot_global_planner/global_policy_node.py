"""The global_policy node: answers ``~/select`` with a region of interest and publishes it.

Thin wrapper of the global policy cores (:mod:`scanbot_global_planner.core`). It keeps the
latest occupancy grid, quality map and pose; a ``std_srvs/Trigger`` call on
``/global_policy/select`` runs the policy and, when it finds a ROI, publishes it on
``/scanbot/roi_goal`` (PoseStamped, zero quaternion = any heading) and as a marker; the response
carries the goal as JSON, or ``success: false`` with the reason (no map or pose yet, stale pose,
no goal left). Failed ROI goals (from ``/scanbot/navigation_result``) are blacklisted.
"""

from __future__ import annotations

import json
import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from std_msgs.msg import String, UInt8MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.policy_memory import JsonCheckpoint, float_rows
from scanbot_common.core.select_protocol import (
    GLOBAL_FINALIZED,
    GLOBAL_INACTIVE,
    GLOBAL_NO_QUALITY_MAP,
    GLOBAL_NOT_READY,
    GLOBAL_POSE_STALE,
)
from scanbot_common.core.transforms import matrix_to_se2
from scanbot_common.node_utils import (
    JumpAwareTime,
    ManagedNode,
    add_reset_service,
    declare_config,
    run_node,
)
from scanbot_global_planner.config import GlobalPolicyNodeConfig
from scanbot_global_planner.core.decision_record import save_decision
from scanbot_global_planner.core.frontier import FrontierConfig, FrontierPolicy
from scanbot_global_planner.core.interface import GlobalObservation
from scanbot_global_planner.core.random_roi import RandomRoiConfig, RandomRoiPolicy


def parse_failed_roi(text: str) -> tuple[float, float] | None:
    """A navigator result (JSON object) → the goal of a failed ROI, None for any other result;
    ValueError when it is not a result object, or a failed ROI's ``goal_xy`` is not two finite
    numbers. (A ``null`` here once crashed the node: found by fuzzing.)"""
    try:
        res = json.loads(text)
    except ValueError as exc:
        raise ValueError(f"not JSON: {exc}") from None
    if not isinstance(res, dict):
        raise ValueError(f"not a JSON object: {type(res).__name__}")
    if res.get("source") != "roi" or res.get("status") == "succeeded":
        return None
    g = res.get("goal_xy")
    if not (isinstance(g, list) and len(g) == 2 and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in g)):  # fmt: skip
        raise ValueError(f"failed ROI without a goal_xy of two finite numbers: {g!r}")
    return float(g[0]), float(g[1])


class GlobalPolicyNode(ManagedNode):
    def __init__(self, **kwargs):
        super().__init__("global_policy", **kwargs)
        self.cfg = declare_config(self, GlobalPolicyNodeConfig)
        if self.cfg.policy == "frontier":
            self.policy = FrontierPolicy(declare_config(self, FrontierConfig, "frontier."))
        elif self.cfg.policy == "learned":
            from scanbot_global_planner.core.learned import LearnedPolicy, find_model_dir

            self.policy = LearnedPolicy.from_dir(find_model_dir(self.cfg.model_path))
        else:
            self.policy = RandomRoiPolicy(declare_config(self, RandomRoiConfig, "random."))
        self.policy.reset(self.cfg.seed)
        c = self.cfg
        self.time = JumpAwareTime(self)
        self.grid = None
        self.quality = None
        self.channel_names: tuple[str, ...] = ()
        self.pose = None
        self.pose_time_s = None
        self.failed: list[tuple[float, float]] = []
        self.selected = 0
        self.decisions = 0
        self.rejected = 0
        self.last = "idle"
        self.create_subscription(OccupancyGrid, c.occupancy_topic, self._on_occupancy, qos.LATCHED)
        self.create_subscription(
            UInt8MultiArray, c.quality_map_topic, self._on_quality, qos.LATCHED
        )
        self.create_subscription(Odometry, c.pose_topic, self._on_pose, qos.COMMAND)
        self.create_subscription(String, c.navigation_result_topic, self._on_result, qos.COMMAND)
        self.goal_pub = self.create_publisher(PoseStamped, c.roi_goal_topic, qos.COMMAND)
        self.marker_pub = self.create_publisher(MarkerArray, c.markers_topic, qos.COMMAND)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.COMMAND)
        self.create_service(Trigger, "~/select", self._on_select)
        add_reset_service(self, self.reset_scan)
        self.create_timer(1.0, self._publish_diagnostics)
        self.memory_file = JsonCheckpoint(c.output_dir, "global_policy.json")
        if c.restore_checkpoint:
            self._restore()
        self.get_logger().info(f"global policy '{c.policy}' ready on {self.get_name()}/select")
        self.start_lifecycle()

    # ------------------------------------------------------------------ checkpoint

    def checkpoint(self) -> bool:
        """Write the node's memory (after every decision); False when there is no
        ``output_dir`` or the write failed (logged, the node goes on)."""
        return self.memory_file.try_write({
            "policy": self.cfg.policy, "selected": self.selected,
            "decisions": self.decisions, "failed": [list(f) for f in self.failed],
            "memory": self.policy.memory(),
        }, lambda m: self.get_logger().error(m, throttle_duration_sec=30.0))  # fmt: skip

    def _restore(self) -> None:
        """Resume the memory of the run directory's checkpoint, if there is a usable one."""
        try:
            data = self.memory_file.read_for(self.cfg.policy)
            if data is None:
                return
            failed = float_rows(data, "failed", 2)
            counts = [data.get(k) for k in ("selected", "decisions")]
            if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in counts):
                raise ValueError(f"selected / decisions must be counts ≥ 0, got {counts}")
            self.policy.restore_memory(data.get("memory"))
        except (OSError, ValueError, TypeError) as exc:
            self.get_logger().warning(f"checkpoint {self.memory_file.path} not restored: {exc}; "
                                      "starting with no memory")  # fmt: skip
            self.policy.reset(self.cfg.seed)
            return
        self.failed = failed
        self.selected, self.decisions = counts
        self.get_logger().info(f"restored the policy's memory from {self.memory_file.path} "
                               f"({self.decisions} decisions, {len(failed)} failed goals)")  # fmt: skip

    def reset_scan(self) -> str:
        """``~/reset``: the next scan of the run — the policy reset with its seed (visited ROIs,
        recurrent state), the map, pose and failed goals forgotten until new ones come. The
        decision count goes on (decision records of the next scan do not overwrite these)."""
        self.policy.reset(self.cfg.seed)
        self.grid = self.quality = self.pose = self.pose_time_s = None
        self.failed = []
        self.selected = 0
        self.last = "idle"
        self.checkpoint()  # the reset memory, with the decision count that goes on
        return f"policy '{self.cfg.policy}' reset"

    def _now_s(self) -> float:
        """Node time for the pose's age: a jump of the clock is not elapsed time."""
        return self.time.now_s()

    def _on_occupancy(self, msg: OccupancyGrid) -> None:
        try:
            self.grid = cv.occupancy_to_grid(msg)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"occupancy rejected: {exc}", throttle_duration_sec=5.0)

    def _on_quality(self, msg: UInt8MultiArray) -> None:
        try:
            self.quality, self.channel_names = cv.multiarray_to_chw(msg)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"quality map rejected: {exc}", throttle_duration_sec=5.0)

    def _on_pose(self, msg: Odometry) -> None:
        try:
            self.pose = matrix_to_se2(cv.odometry_to_transform(msg).T)
            self.pose_time_s = self._now_s()
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"pose rejected: {exc}", throttle_duration_sec=5.0)

    def _on_result(self, msg: String) -> None:
        try:
            failed = parse_failed_roi(msg.data)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"navigation result rejected: {exc}",
                                      throttle_duration_sec=5.0)  # fmt: skip
            return
        if failed is not None:
            self.failed.append(failed)

    def _on_select(self, request, response):
        del request
        if not self.active:
            self.drop_inactive("select")
            final = self.lifecycle_state == "finalized"
            response.success = False
            response.message = GLOBAL_FINALIZED if final else GLOBAL_INACTIVE
        elif self.grid is None or self.pose is None:
            response.success, response.message = False, GLOBAL_NOT_READY
        elif self._now_s() - self.pose_time_s > self.cfg.pose_timeout_s:
            response.success, response.message = False, GLOBAL_POSE_STALE
        else:
            obs = GlobalObservation(self.grid, self.pose, self.quality, self.channel_names,
                                    tuple(self.failed))  # fmt: skip
            if self.cfg.policy == "learned" and self.quality is None:
                response.success, response.message = False, GLOBAL_NO_QUALITY_MAP
                self.last = response.message
                return response
            visited = tuple(getattr(self.policy, "visited", ()))  # before this decision
            goal = self.policy.select(obs)
            x, y, _ = self.pose
            if goal is None:
                response.success, response.message = False, "no goal left"
                self.get_logger().info(f"decision {self.decisions}: no goal left at "
                                       f"({x:.2f}, {y:.2f}), {len(self.failed)} failed goals")  # fmt: skip
            else:
                self._publish_goal(goal.xy_m)
                self.selected += 1
                response.success = True
                response.message = json.dumps(
                    {"x": goal.xy_m[0], "y": goal.xy_m[1], "source": goal.source, **goal.info}
                )
                self.get_logger().info(f"decision {self.decisions}: goal ({goal.xy_m[0]:.2f}, "
                                       f"{goal.xy_m[1]:.2f}) from ({x:.2f}, {y:.2f}): "
                                       f"{response.message}")  # fmt: skip
            self._record(obs, response, visited)
            self.checkpoint()
        self.last = response.message
        return response

    def _record(self, obs: GlobalObservation, response, visited) -> None:
        """Write the decision (observation and answer) when ``decisions_dir`` is set."""
        index = self.decisions
        self.decisions += 1
        if not self.cfg.decisions_dir:
            return
        answer = {"success": bool(response.success), "message": response.message}
        try:
            save_decision(self.cfg.decisions_dir, index, obs, answer, visited)
        except (OSError, ValueError) as exc:
            self.get_logger().error(f"decision record not written: {exc}",
                                    throttle_duration_sec=30.0)  # fmt: skip

    def _publish_goal(self, xy) -> None:
        stamp = self.get_clock().now().nanoseconds
        msg = PoseStamped(header=cv.make_header(self.cfg.map_frame, stamp))
        msg.pose.position.x, msg.pose.position.y = float(xy[0]), float(xy[1])
        msg.pose.orientation.w = 0.0  # all-zero quaternion: "any heading" (navigator idiom)
        self.goal_pub.publish(msg)
        m = Marker(header=msg.header, ns="roi", id=0, type=Marker.SPHERE, action=Marker.ADD)
        m.pose.position = msg.pose.position
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = 0.4
        m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.5, 0.0, 0.9
        self.marker_pub.publish(MarkerArray(markers=[m]))

    def _publish_diagnostics(self) -> None:
        st = DiagnosticStatus(level=DiagnosticStatus.OK, name=self.get_fully_qualified_name(),
                              message=self.last[:200], hardware_id="scanbot")  # fmt: skip
        st.values = [KeyValue(key=k, value=str(v)) for k, v in {
            "policy": self.cfg.policy, "selected": self.selected, "failed_goals": len(self.failed),
            "rejected_inputs": self.rejected, **self.lifecycle_diagnostics(), "have_map": self.grid is not None,
        }.items()]  # fmt: skip
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def main(args=None) -> None:
    run_node(GlobalPolicyNode, args)


if __name__ == "__main__":
    main()
