"""The local_policy node: answers ``~/select`` with a next-best view, or STOP.

Thin wrapper of :class:`scanbot_local_planner.core.greedy_nbv.GreedyNbvPolicy` (``policy:
greedy``) or :class:`scanbot_local_planner.core.learned_nbv.LearnedNbvPolicy` (``policy:
learned``, weights from ``model_path``, read with ``weights_only``). Inputs: the
object map (``/scanbot/object_map``: PointCloud2 x, y, z voxel centres, ``instance``,
``quality``), the occupancy grid, the pose, and the current ROI (the last ``/scanbot/roi_goal``).
A ``std_srvs/Trigger`` call on ``/local_policy/select`` returns the view as JSON and publishes it
on ``/scanbot/nbv_goal`` (PoseStamped with the view's heading), or ``success: false`` with
``STOP: <why>``. Markers: every candidate viewpoint (green feasible, red infeasible) and a box per
selected object.
"""

from __future__ import annotations

import json
import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.policy_memory import JsonCheckpoint
from scanbot_common.core.select_protocol import (
    LOCAL_FINALIZED,
    LOCAL_INACTIVE,
    LOCAL_NOT_READY,
    LOCAL_POSE_STALE,
)
from scanbot_common.core.transforms import matrix_to_se2, se2_to_matrix
from scanbot_common.node_utils import (
    JumpAwareTime,
    ManagedNode,
    add_reset_service,
    declare_config,
    run_node,
)
from scanbot_local_planner.config import LocalPolicyNodeConfig
from scanbot_local_planner.core.greedy_nbv import GreedyNbvConfig, GreedyNbvPolicy
from scanbot_local_planner.core.interface import (
    LocalObservation,
    ObjectMapView,
    object_centres_and_sizes,
)


def object_map_from_cloud(msg: PointCloud2) -> ObjectMapView:
    arr = cv.cloud_to_structured(msg)
    for f in ("x", "y", "z", "instance", "quality"):
        if f not in arr.dtype.names:
            raise ValueError(f"PointCloud2.fields: object map needs {f!r} (has {arr.dtype.names})")
    centres = np.stack([arr["x"], arr["y"], arr["z"]], axis=1).astype(np.float64)
    q = arr["quality"].astype(np.float32)
    if not (np.isfinite(centres).all() and np.isfinite(q).all()):
        raise ValueError("PointCloud2.data: object map has NaN or inf")
    return ObjectMapView(centres, arr["instance"].astype(np.int64), q)


class LocalPolicyNode(ManagedNode):
    def __init__(self, **kwargs):
        super().__init__("local_policy", **kwargs)
        self.cfg = declare_config(self, LocalPolicyNodeConfig)
        greedy = GreedyNbvPolicy(declare_config(self, GreedyNbvConfig, "greedy."))
        if self.cfg.policy == "learned":
            from scanbot_local_planner.core.learned_nbv import LearnedNbvPolicy, find_model_dir

            self.policy = LearnedNbvPolicy.from_dir(find_model_dir(self.cfg.model_path))
        else:
            self.policy = greedy
        c = self.cfg
        self.time = JumpAwareTime(self)
        self.grid = None
        self.objects = ObjectMapView(np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0))
        self.pose = None
        self.pose_time_s = None
        self.roi = None
        self.rejected = 0
        self.selected = 0
        self.last = "idle"
        self.create_subscription(OccupancyGrid, c.occupancy_topic, self._on_occupancy, qos.LATCHED)
        self.create_subscription(PointCloud2, c.object_map_topic, self._on_objects, qos.LATCHED)
        self.create_subscription(Odometry, c.pose_topic, self._on_pose, qos.COMMAND)
        self.create_subscription(PoseStamped, c.roi_goal_topic, self._on_roi, qos.COMMAND)
        self.goal_pub = self.create_publisher(PoseStamped, c.nbv_goal_topic, qos.COMMAND)
        self.marker_pub = self.create_publisher(MarkerArray, c.markers_topic, qos.COMMAND)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.COMMAND)
        self.create_service(Trigger, "~/select", self._on_select)
        add_reset_service(self, self.reset_scan)
        self.create_timer(1.0, self._publish_diagnostics)
        self.memory_file = JsonCheckpoint(c.output_dir, "local_policy.json")
        if c.restore_checkpoint:
            self._restore()
        self.start_lifecycle()

    # ------------------------------------------------------------------ checkpoint

    def checkpoint(self) -> bool:
        """Write the policy's memory (a few hundred bytes: after every decision); False when
        there is no ``output_dir`` or the write failed (logged, the node goes on)."""
        return self.memory_file.try_write(
            {"policy": self.cfg.policy, "selected": self.selected, "memory": self.policy.memory()},
            lambda m: self.get_logger().error(m, throttle_duration_sec=30.0))  # fmt: skip

    def _restore(self) -> None:
        """Resume the memory of the run directory's checkpoint, if there is a usable one."""
        try:
            data = self.memory_file.read_for(self.cfg.policy)
            if data is None:
                return
            self.policy.restore_memory(data.get("memory"))
            self.selected = int(data.get("selected", 0))
        except (OSError, ValueError, TypeError) as exc:
            self.get_logger().warning(f"checkpoint {self.memory_file.path} not restored: {exc}; "
                                      "starting with no memory of taken views")  # fmt: skip
            self.policy.reset(0)
            self.selected = 0
            return
        self.get_logger().info(f"restored the policy's memory from {self.memory_file.path} "
                               f"({self.selected} views selected before)")  # fmt: skip

    def reset_scan(self) -> str:
        """``~/reset``: the next scan of the run — the policy's memory of taken views cleared
        (and its checkpoint deleted), the map, object map, pose and ROI forgotten until new
        ones come."""
        self.policy.reset(0)  # both policies are deterministic: only their memory is cleared
        self.grid = self.pose = self.pose_time_s = self.roi = None
        self.objects = ObjectMapView(np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0))
        self.selected = 0
        self.last = "idle"
        self.memory_file.delete()
        return f"policy '{self.cfg.policy}' reset"

    def _now_s(self) -> float:
        """Node time for the pose's age: a jump of the clock is not elapsed time."""
        return self.time.now_s()

    def _reject(self, what: str, exc: Exception) -> None:
        self.rejected += 1
        self.get_logger().warning(f"{what} rejected: {exc}", throttle_duration_sec=5.0)

    def _on_occupancy(self, msg) -> None:
        try:
            self.grid = cv.occupancy_to_grid(msg)
        except ValueError as exc:
            self._reject("occupancy", exc)

    def _on_objects(self, msg) -> None:
        try:
            self.objects = object_map_from_cloud(msg)
        except ValueError as exc:
            self._reject("object map", exc)

    def _on_pose(self, msg) -> None:
        try:
            self.pose = matrix_to_se2(cv.odometry_to_transform(msg).T)
            self.pose_time_s = self._now_s()
        except ValueError as exc:
            self._reject("pose", exc)

    def _on_roi(self, msg) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        if msg.header.frame_id != self.cfg.map_frame or not (
            math.isfinite(p.x) and math.isfinite(p.y)
        ):
            self._reject("ROI", ValueError(f"frame {msg.header.frame_id!r} or NaN position"))
            return
        if (q.x, q.y, q.z, q.w) != (0.0, 0.0, 0.0, 0.0):  # zero: "any heading", as the navigator
            try:
                cv.pose_to_matrix(msg.pose, "PoseStamped.pose")  # the same check as the navigator
            except ValueError as exc:
                self._reject("ROI", exc)
                return
        self.roi = (p.x, p.y)

    def _on_select(self, request, response):
        del request
        if not self.active:
            self.drop_inactive("select")
            final = self.lifecycle_state == "finalized"
            response.success = False
            response.message = LOCAL_FINALIZED if final else LOCAL_INACTIVE
        elif self.grid is None or self.pose is None or self.roi is None:
            response.success, response.message = False, LOCAL_NOT_READY
        elif self._now_s() - self.pose_time_s > self.cfg.pose_timeout_s:
            response.success, response.message = False, LOCAL_POSE_STALE
        else:
            obs = LocalObservation(self.objects, self.grid, self.pose, self.roi)
            d = self.policy.select(obs)
            self._publish_markers(d)
            if d.stop:
                response.success = False
                response.message = "STOP: " + d.info.get("why", "")
            else:
                x, y, yaw = d.view
                stamp = self.get_clock().now().nanoseconds
                self.goal_pub.publish(cv.transform_to_pose_stamped(
                    se2_to_matrix(x, y, yaw), self.cfg.map_frame, stamp))  # fmt: skip
                self.selected += 1
                self.checkpoint()
                response.success = True
                response.message = json.dumps({"x": x, "y": y, "yaw": yaw,
                                               "objects": list(d.selected_objects), **d.info})  # fmt: skip
        self.last = response.message
        return response

    def _publish_markers(self, d) -> None:
        """Candidate views as arrows (cyan feasible, magenta not) and the selected objects'
        voxel bounding boxes as translucent orange cubes."""
        header = cv.make_header(self.cfg.map_frame, self.get_clock().now().nanoseconds)
        markers = [Marker(header=header, ns="candidates", action=Marker.DELETEALL)]
        for k, c in enumerate(d.candidates):
            m = Marker(header=header, ns="candidates", id=k, type=Marker.ARROW, action=Marker.ADD)
            m.pose = cv.matrix_to_pose(se2_to_matrix(*c.xy_yaw, 0.3))
            m.scale.x, m.scale.y, m.scale.z = 0.4, 0.06, 0.06
            m.color.r, m.color.g, m.color.a = (0.1, 0.9, 0.9) if c.feasible else (0.9, 0.1, 0.9)
            markers.append(m)
        boxes = object_centres_and_sizes(self.objects) if d.selected_objects else {}
        for inst in d.selected_objects:
            if int(inst) not in boxes:
                continue
            lo, hi = boxes[int(inst)][2]
            m = Marker(header=header, ns="objects", id=int(inst), type=Marker.CUBE,
                       action=Marker.ADD)  # fmt: skip
            T = np.eye(4)
            T[:3, 3] = (lo + hi) / 2
            m.pose = cv.matrix_to_pose(T)
            m.scale.x, m.scale.y, m.scale.z = (float(v) for v in np.maximum(hi - lo, 0.02))
            m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.6, 0.1, 0.35
            markers.append(m)
        self.marker_pub.publish(MarkerArray(markers=markers))

    def _publish_diagnostics(self) -> None:
        st = DiagnosticStatus(level=DiagnosticStatus.OK, name=self.get_fully_qualified_name(),
                              message=self.last[:200], hardware_id="scanbot")  # fmt: skip
        st.values = [KeyValue(key=k, value=str(v)) for k, v in {
            "policy": self.cfg.policy, "selected": self.selected, "object_voxels": self.objects.size,
            "rejected_inputs": self.rejected, **self.lifecycle_diagnostics(),
        }.items()]  # fmt: skip
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def main(args=None) -> None:
    run_node(LocalPolicyNode, args)


if __name__ == "__main__":
    main()
