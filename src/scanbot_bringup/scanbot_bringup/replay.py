"""``scanbot replay BAG``: re-run perception and the metrics offline from a recorded bag.

Reads the bag in time order, pairs every depth image with its instance image (same stamp), the
odometry and — when the bag has them — the ground-truth pose and the scene (``/sim/scene``), and
runs the same perception cores as the live graph (:class:`scanbot_bringup.core.fusion.Fusion`)
as fast as the CPU allows. With the scene in the bag it computes MC, SC, OC and OQ against its
ground truth; without (a robot's bag) those are omitted, never invented, and only what needs no
ground truth is reported. Writes ``replay_metrics.json`` next to the bag (or ``--out``).
"""

from __future__ import annotations

import argparse
import bisect
import json
import sys
import time
from pathlib import Path

import numpy as np


class _Track:
    """Time-stamped 4×4 poses; ``at(stamp)`` is the nearest within a tolerance."""

    def __init__(self):
        self.stamps: list[int] = []
        self.poses: list[np.ndarray] = []

    def add(self, stamp_ns: int, T: np.ndarray) -> None:
        if self.stamps and stamp_ns <= self.stamps[-1]:
            return  # out of order or repeated: keep the first
        self.stamps.append(stamp_ns)
        self.poses.append(T)

    def at(self, stamp_ns: int, tol_ns: int) -> np.ndarray | None:
        i = bisect.bisect_left(self.stamps, stamp_ns)
        near = [j for j in (i - 1, i) if 0 <= j < len(self.stamps)]
        best = min(near, key=lambda j: abs(self.stamps[j] - stamp_ns), default=None)
        if best is not None and abs(self.stamps[best] - stamp_ns) > tol_ns:
            best = None
        return None if best is None else self.poses[best]


def replay(bag: Path, pose_mode: str = "gt", tol_s: float = 0.05) -> dict:
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo, Image
    from std_msgs.msg import String

    from scanbot_bringup.core import metrics
    from scanbot_bringup.core.bag import TYPESTORE, read_bag
    from scanbot_bringup.core.fusion import Fusion, is_slam, map_size_for_scene
    from scanbot_common import conversions as cv
    from scanbot_common.core import transforms

    t0 = time.perf_counter()
    msgs = list(read_bag(bag))
    scene = None
    categories: dict[int, str] = {}
    intr = None
    T_base_camera = None
    odom, gt_track = _Track(), _Track()
    depth_frames, instance_frames = [], {}
    for topic, msgtype, _, raw in msgs:
        raw = bytes(raw)
        if topic == "/sim/scene":
            from scanbot_sim_bridge.core.scene import Scene

            scene = Scene.from_json(deserialize_message(raw, String).data)
        elif topic == "/camera/instances/categories":
            categories = {
                int(k): v for k, v in json.loads(deserialize_message(raw, String).data).items()
            }
        elif topic == "/tf_static" and T_base_camera is None:
            tf = TYPESTORE.deserialize_cdr(raw, msgtype).transforms[0].transform
            q, t = tf.rotation, tf.translation
            T_base_camera = transforms.make_transform(
                transforms.quat_to_matrix([q.x, q.y, q.z, q.w]), [t.x, t.y, t.z]
            )
        elif msgtype == "sensor_msgs/msg/CameraInfo" and intr is None:
            intr = cv.camera_info_to_intrinsics(deserialize_message(raw, CameraInfo))
        elif topic == "/odom" or topic == "/sim/ground_truth/odom":
            st = cv.odometry_to_transform(deserialize_message(raw, Odometry))
            (odom if topic == "/odom" else gt_track).add(st.stamp_ns, st.T)
        elif topic == "/camera/depth/image_raw":
            depth_frames.append(deserialize_message(raw, Image))
        elif topic == "/camera/instances/image_raw":
            img = deserialize_message(raw, Image)
            instance_frames[cv.time_to_ns(img.header.stamp)] = img
    if intr is None or T_base_camera is None:
        raise ValueError(f"{bag}: needs a camera_info and the /tf_static camera mount")
    if pose_mode == "gt" and not gt_track.stamps:
        raise ValueError(f"{bag}: no /sim/ground_truth/odom: replay with --pose-mode slam")
    start = (gt_track.poses[0] if gt_track.stamps else np.eye(4))[:2, 3]
    map_size = None if scene is None else map_size_for_scene(scene)
    fusion = Fusion(pose_mode, T_base_camera, (float(start[0]), float(start[1])), categories,
                    map_size_m=map_size)  # fmt: skip
    tol = int(tol_s * 1e9)
    # with ground truth in the bag, SLAM runs in the GT map frame (odometry anchored at the
    # first GT pose) so its maps can be scored; without, the map frame is the odometry's
    T_map_odom = np.eye(4)
    if is_slam(pose_mode) and gt_track.stamps and odom.stamps:
        T_od0 = odom.at(gt_track.stamps[0], tol)
        if T_od0 is not None:
            T_map_odom = gt_track.poses[0] @ np.linalg.inv(T_od0)
    skipped = 0
    traj = []
    for img in sorted(depth_frames, key=lambda m: cv.time_to_ns(m.header.stamp)):
        stamp = cv.time_to_ns(img.header.stamp)
        T_gt, T_od = gt_track.at(stamp, tol), odom.at(stamp, tol)
        if (pose_mode == "gt" and T_gt is None) or (is_slam(pose_mode) and T_od is None):
            skipped += 1
            continue
        inst = instance_frames.get(stamp)
        ids = cv.instance_image_to_ids(inst) if inst is not None else None
        T_od = None if T_od is None else T_map_odom @ T_od
        est = fusion.add_frame(cv.depth_image_to_metres(img), ids, intr, T_od, T_gt)
        traj.append(transforms.matrix_to_se2(est.T_map_base))
    out: dict = {"bag": str(bag), "pose_mode": pose_mode, "frames": fusion.frames,
                 "frames_skipped": skipped, "degraded_frames": fusion.degraded_frames}  # fmt: skip
    tr = np.asarray(traj)
    if len(tr) > 1:
        out["distance_m_estimated"] = float(np.sum(np.hypot(np.diff(tr[:, 0]), np.diff(tr[:, 1]))))
    if scene is not None:
        from scanbot_bringup.core.episode import GroundTruth

        g = GroundTruth(scene)
        om = fusion.objects
        sc = metrics.scene_completeness(
            g.samples.points, g.samples.weights_m2, fusion.tsdf.surface_points()
        )
        obj = metrics.object_scores(g.voxels.centers, g.voxels.instance, om.centres(),
                                    om.instance[: om.size], om.quality[: om.size])  # fmt: skip
        out.update(mc=metrics.map_completeness(fusion.qmap.occupancy(), g.free),
                   sc={str(k): v for k, v in sc.items()}, oc=obj.oc, oq=obj.oq)  # fmt: skip
    else:
        out["omitted"] = ["mc", "sc", "oc", "oq"]  # no ground truth in this bag
    out["wall_s"] = time.perf_counter() - t0
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="scanbot replay", description=__doc__.splitlines()[0])
    p.add_argument("bag", help="a rosbag2 directory recorded by ScanBot (or any with the topics)")
    p.add_argument("--pose-mode", default="gt", choices=["gt", "slam", "slam_model"],
                   help="gt: the bag's ground-truth pose; slam: KISS-ICP on its /odom; "
                        "slam_model: frame-to-model tracking on its /odom")  # fmt: skip
    p.add_argument("--out", default="", help="metrics file (default <bag>/../replay_metrics.json)")
    a = p.parse_args(argv)
    bag = Path(a.bag)
    if not (bag / "metadata.yaml").is_file():
        p.error(f"{bag}: not a rosbag2 directory (no metadata.yaml)")
    try:
        res = replay(bag, a.pose_mode)
    except ValueError as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2
    out = Path(a.out) if a.out else bag.parent / "replay_metrics.json"
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    print(f"replay: {res['frames']} frames in {res['wall_s']:.1f} s → {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
