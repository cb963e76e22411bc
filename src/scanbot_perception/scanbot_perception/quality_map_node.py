"""quality_map: frame clouds + poses → the latched 2D quality map and occupancy grid.

Subscribes /scanbot/frame_cloud (map frame, x y z instance), /scanbot/pose and the category
table; publishes /scanbot/quality_map (UInt8MultiArray C×H×W, channel names in dim[0].label),
/scanbot/occupancy and /diagnostics; serves <quality_map_topic>/save (PNG + .npz) and
~/reset (the next scan of the run starts with no map).
The map is centred on the first pose. Bad input is logged, counted and skipped.
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String, UInt8MultiArray
from std_srvs.srv import Trigger

from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.safe_files import output_file
from scanbot_common.node_utils import (
    JumpAwareTime,
    ManagedNode,
    RejectCounter,
    add_reset_service,
    declare_config,
    run_node,
    scan_output_dir,
    start_checkpointing,
)
from scanbot_perception.config import QualityMapConfig, QualityMapNodeConfig
from scanbot_perception.core.quality_map import QualityMap
from scanbot_perception.core.render import render_png
from scanbot_perception.node_support import (
    StampedBuffer,
    diagnostics,
    parse_categories,
    reject_runtime_changes,
)


class QualityMapNode(ManagedNode):
    def __init__(self, **kwargs):
        super().__init__("quality_map", **kwargs)
        self.cfg = declare_config(self, QualityMapNodeConfig)
        self.map_cfg = declare_config(self, QualityMapConfig, "map.")
        self.declare_parameter("output_dir", "runs/perception")
        reject_runtime_changes(self)
        self.rejects = RejectCounter(self)
        self.categories: dict[int, str] = {}
        self.last_cloud_ns: int | None = None
        self.scan = 1  # scans of this run so far (each ~/reset starts the next)
        self._new_map()
        self.time = JumpAwareTime(self, on_jump=self._on_clock_jump)
        cfg = self.cfg
        self.create_subscription(PointCloud2, cfg.frame_cloud_topic, self._on_cloud, qos.SENSOR)
        self.create_subscription(Odometry, cfg.pose_topic, self._on_pose, qos.COMMAND)
        self.create_subscription(String, cfg.categories_topic, self._on_categories, qos.LATCHED)
        self.map_pub = self.create_publisher(UInt8MultiArray, cfg.quality_map_topic, qos.LATCHED)
        self.grid_pub = self.create_publisher(OccupancyGrid, cfg.occupancy_topic, qos.LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.COMMAND)
        self.create_service(Trigger, cfg.quality_map_topic + "/save", self._on_save)
        self.create_timer(cfg.diagnostics_period_s, self._publish_diagnostics)
        add_reset_service(self, self.reset_scan)
        self.checkpoint_path = Path(self.get_parameter("output_dir").value) / "checkpoint" / (
            "quality_map.npz")  # fmt: skip
        start_checkpointing(self, cfg.restore_checkpoint, self._restore,
                            cfg.checkpoint_period_s, self.checkpoint,
                            cfg.checkpoint_max_share)  # fmt: skip
        self.start_lifecycle()

    def _new_map(self) -> None:
        """A scan's start: no map (the next pose creates it there), nothing buffered."""
        self.map: QualityMap | None = None
        self.poses = StampedBuffer()
        self.pending: deque[tuple[int, np.ndarray, np.ndarray | None]] = deque(maxlen=20)
        self.frames = 0
        self._published_ns: dict[str, int] = {}  # stamp of each map's last publication
        self._checkpointed_updates = -1

    def _on_clock_jump(self, delta_ns: int) -> None:
        """A clock that jumped back: clear the time-ordered buffers (the new stamps are older
        than theirs and would be refused from now on); the map stays."""
        if delta_ns < 0:
            self.poses = StampedBuffer()
            self.pending.clear()
            self.last_cloud_ns = None
            self._published_ns = {}

    def reset_scan(self) -> str:
        """``~/reset``: the next scan of this run starts with no map. The last cloud stamp is
        kept (older clouds in flight are refused) and the buffered poses dropped, so nothing of
        the previous scan reaches the new map; the checkpoint goes; outputs of scan n ≥ 2 go to
        ``scan_<n>/``."""
        frames = self.frames
        self._new_map()
        self.scan += 1
        self.checkpoint_path.unlink(missing_ok=True)
        return f"scan {self.scan}: map of {frames} frames dropped"

    # ------------------------------------------------------------------ checkpoint

    def checkpoint(self) -> bool:
        """Write the map (and the frame count) if it changed since the last checkpoint."""
        if self.map is None or self.map.updates == self._checkpointed_updates:
            return False
        try:
            with output_file(self.checkpoint_path.parent, self.checkpoint_path.name) as tmp:
                np.savez(tmp, frames=np.int64(self.frames), scan=np.int64(self.scan),
                         **self.map.state())  # fmt: skip
        except (OSError, ValueError) as exc:
            self.get_logger().error(f"checkpoint failed: {exc}", throttle_duration_sec=30.0)
            return False
        self._checkpointed_updates = self.map.updates
        return True

    def _restore(self) -> None:
        """Resume from the run directory's checkpoint, if there is a usable one."""
        if not self.checkpoint_path.is_file():
            return
        try:
            with np.load(self.checkpoint_path, allow_pickle=False) as z:
                self.map = QualityMap.from_state(self.map_cfg, z)
                self.frames = int(z["frames"])
                self.scan = int(z["scan"]) if "scan" in z.files else 1
        except (OSError, ValueError, KeyError) as exc:
            self.get_logger().warning(f"checkpoint {self.checkpoint_path} not restored: {exc}; "
                                      "starting with an empty map")  # fmt: skip
            self.map, self.frames = None, 0
            return
        self.map.set_categories(self.categories)
        self._checkpointed_updates = self.map.updates
        self.get_logger().info(f"restored the quality map from {self.checkpoint_path} "
                               f"({self.frames} frames)")  # fmt: skip

    # ------------------------------------------------------------------ inputs

    def _on_categories(self, msg: String) -> None:
        try:
            self.categories = parse_categories(msg.data)
        except ValueError as exc:
            self.rejects("bad_categories", str(exc))
            return
        if self.map is not None:
            self.map.set_categories(self.categories)

    def _on_pose(self, msg: Odometry) -> None:
        try:
            st = cv.odometry_to_transform(msg)
        except ValueError as exc:
            self.rejects("bad_pose", str(exc))
            return
        if not self.poses.push(st.stamp_ns, st.T):
            self.rejects("pose_stamp_not_newer", f"{st.stamp_ns} ns ≤ {self.poses.last_stamp} ns")
            return
        if self.map is None:
            self.map = QualityMap(self.map_cfg, (st.T[0, 3], st.T[1, 3]))
            self.map.set_categories(self.categories)
        self._drain()

    def _on_cloud(self, msg: PointCloud2) -> None:
        if not self.active:  # a lifecycle manager paused the map: it stays as it is
            self.drop_inactive("frame_cloud")
            return
        try:
            stamp = cv.time_to_ns(msg.header.stamp)
            xyz, inst = cv.cloud_to_points(msg)
        except ValueError as exc:
            self.rejects("bad_cloud", str(exc))
            return
        if not np.isfinite(xyz).all():
            self.rejects(
                "non_finite_cloud", f"{int((~np.isfinite(xyz)).any(axis=1).sum())} points"
            )
            return
        if len(xyz) == 0:
            self.rejects("empty_frame", "frame cloud without points")
            return
        newest = max([self.last_cloud_ns or -1] + [s for s, _, _ in self.pending])
        if stamp <= newest:
            self.rejects("cloud_stamp_not_newer", f"{stamp} ns ≤ {newest} ns")
            return
        self.pending.append((stamp, xyz, inst))
        self._drain()

    def _drain(self) -> None:
        """Fuse the pending clouds whose pose has arrived; drop those it never will."""
        tol = int(self.cfg.max_pose_age_s * 1e9)
        while self.pending and self.map is not None:
            stamp, xyz, inst = self.pending[0]
            T = self.poses.at(stamp, tol)
            if T is None:
                if self.poses.last_stamp is not None and self.poses.last_stamp > stamp + tol:
                    self.pending.popleft()
                    self.rejects("no_pose", f"no pose within {self.cfg.max_pose_age_s} s")
                    continue
                return
            self.pending.popleft()
            # any frame's x axis turns with the heading: yaw differences advance the clock
            self.map.update(xyz, inst, (T[0, 3], T[1, 3]), math.atan2(T[1, 0], T[0, 0]))
            self.last_cloud_ns = stamp
            self.frames += 1
        self._publish()

    # ------------------------------------------------------------------ outputs

    def _due(self, which: str, period_s: float) -> bool:
        """True (and noted) when ``which`` is to be published for the newest fused cloud: its
        stamp is ``period_s`` past that map's last publication (0: every new cloud)."""
        stamp, last = self.last_cloud_ns, self._published_ns.get(which)
        if stamp is None or stamp == last or (last is not None and stamp - last < period_s * 1e9):
            return False
        self._published_ns[which] = stamp
        return True

    def _publish(self) -> None:
        """Publish the maps, stamped with the newest fused cloud, each at its period."""
        if self.map is None:
            return
        if self._due("occupancy", self.cfg.occupancy_period_s):
            self.grid_pub.publish(cv.grid_to_occupancy(self.map.occupancy(), self.last_cloud_ns))
        if self._due("quality", self.cfg.publish_period_s):
            self.map_pub.publish(cv.chw_to_multiarray(self.map.to_uint8(), self.map.names))

    def _publish_diagnostics(self) -> None:
        values = {"frames": self.frames, "pending_clouds": len(self.pending)}
        if self.map is not None:
            values["explored_cells"] = int((self.map.layers[1] > 0).sum())
        msg = "running" if self.frames else "waiting for frame clouds and poses"
        self.diag_pub.publish(diagnostics(self, msg, values, self.rejects))

    def _on_save(self, request, response):
        if self.map is None:
            response.success, response.message = False, "nothing to save: no pose yet"
            return response
        out = scan_output_dir(self.get_parameter("output_dir").value, self.scan)
        png, npz = out / "quality_map.png", out / "quality_map.npz"
        try:  # fixed names in the run directory, written aside and renamed in (safe_files)
            with output_file(out, png.name) as tmp:
                render_png(self.map.channels(), self.map.names, tmp,
                           cell_m=self.map_cfg.cell_size_m)  # fmt: skip
            with output_file(out, npz.name) as tmp:
                np.savez_compressed(
                    tmp, channels=self.map.to_uint8(), names=np.array(self.map.names),
                    origin_xy_m=np.array(self.map.origin_xy_m), cell_size_m=self.map_cfg.cell_size_m,
                )  # fmt: skip
        except (OSError, ValueError) as exc:
            response.success, response.message = False, f"save failed: {exc}"
            return response
        response.success, response.message = True, f"{png}, {npz}"
        return response


def main(args=None):
    run_node(QualityMapNode, args)


if __name__ == "__main__":
    main()
