"""Loop closure over keyframes, for the frame-to-model tracker (pose mode ``odometry_model``).

The tracker registers every frame against the model near the robot, so its error is a slow
drift of the part of the map it builds on a first traverse; when the robot comes back to a
place it mapped long ago, the frame can be registered against *that place's* keyframes, and
the disagreement between that registration and the tracked pose is the drift accumulated
between the two visits. :class:`KeyframeGraph` keeps

- **keyframes** every ``loop_keyframe_m`` of travel or ``loop_keyframe_rad`` of turning: the
  tracked base pose and the frame's points and normals in the base frame (voxel-downsampled,
  for registration); the caller keeps the frames' images for re-integration, each anchored to
  a keyframe (:class:`~scanbot_perception.core.pipeline.PerceptionPipeline` keeps every fused
  frame's, so a correction moves each with its keyframe);
- **place recognition by the pose graph's own prediction**: the newest keyframe is compared
  with keyframes within ``loop_search_radius_m`` and ``loop_search_rad`` of it that were taken
  at least ``loop_min_travel_m`` of travel earlier (a revisit, not the recent past);
- **geometric verification**: point-to-plane ICP (Open3D) of the new keyframe's points against
  the old keyframe and its ``loop_submap_keyframes`` neighbours on each side, planar (x, y,
  yaw); accepted when its fitness ≥ ``loop_min_fitness`` and inlier RMSE ≤ ``loop_max_rmse_m``
  on the upright surfaces (normals within 60° of horizontal: the floor fits at any x, y and
  heading, so it cannot verify a loop), and the correction it implies ≤
  ``loop_max_correction_m`` / ``_rad``;
- **a pose graph** (Open3D ``PoseGraph``, ``global_optimization`` with Levenberg–Marquardt and
  its line process, which prunes loop edges that disagree with the rest): one node per
  keyframe, an edge between consecutive keyframes (the tracker's relative pose) and one per
  verified loop, each weighted by the information matrix of its point clouds
  (``get_information_matrix_from_point_clouds``), loop edges × ``loop_edge_weight``.

The graph is optimised when a verified loop implies more than ``loop_min_correction_m`` /
``_rad`` of correction; :meth:`KeyframeGraph.optimise` returns the keyframes' corrected poses
and the caller re-integrates its maps from the stored keyframe images
(:meth:`~scanbot_perception.core.pipeline.PerceptionPipeline.reintegrate`). Pure numpy /
Open3D, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from scanbot_common.core import transforms
from scanbot_perception.core.se3 import yaw_of

_reg = o3d.pipelines.registration


@dataclass
class Keyframe:
    frame: int
    """The pipeline's frame number."""
    T_map_base: np.ndarray
    """The pose the maps were built with (replaced by the corrected one after a closure)."""
    points: np.ndarray
    """(N, 3) float64 base-frame points (voxel-downsampled)."""
    normals: np.ndarray
    travel_m: float
    """The odometer (metres driven) when it was taken."""


@dataclass(frozen=True)
class LoopClosure:
    """A verified loop: the newest keyframe ``new`` registered against keyframe ``old``'s
    submap. ``T_old_new``: the new keyframe's base pose in the old one's base frame;
    ``correction_m`` / ``_rad``: how far that is from what the tracked poses say."""

    new: int
    old: int
    T_old_new: np.ndarray
    fitness: float
    rmse_m: float
    correction_m: float
    correction_rad: float
    information: np.ndarray


def _cloud(points: np.ndarray, normals: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    return pc


def planar(T: np.ndarray) -> np.ndarray:
    """``T`` with z, roll and pitch removed (a wheeled base on a flat floor)."""
    return transforms.se2_to_matrix(float(T[0, 3]), float(T[1, 3]), yaw_of(T))


def _se2_diff(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    D = transforms.invert(A) @ B
    return float(np.hypot(D[0, 3], D[1, 3])), abs(yaw_of(D))


class KeyframeGraph:
    """Keyframes, loop detection and the pose graph of one scan (see the module docstring).
    ``cfg``: a :class:`~scanbot_perception.config.PoseConfig` (its ``loop_*`` fields)."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.keyframes: list[Keyframe] = []
        self.loops: list[LoopClosure] = []
        self.closures = 0
        """Optimisations run (loops that implied a correction worth applying)."""
        self._odo_info: list[np.ndarray] = []  # edge k: keyframe k → k + 1

    # ------------------------------------------------------------------ keyframes

    def due(self, T_map_base: np.ndarray) -> bool:
        """Is a frame at ``T_map_base`` far enough from the last keyframe to be one?"""
        if not self.keyframes:
            return True
        d_m, d_rad = _se2_diff(self.keyframes[-1].T_map_base, T_map_base)
        return d_m >= self.cfg.loop_keyframe_m or d_rad >= self.cfg.loop_keyframe_rad

    def add(self, frame: int, T_map_base: np.ndarray, points_base: np.ndarray,
            normals_base: np.ndarray, travel_m: float) -> Keyframe:  # fmt: skip
        """A new keyframe (call when :meth:`due`): its points are downsampled to
        ``loop_voxel_m`` (normals re-estimated where the input's are missing)."""
        c = self.cfg
        pts = np.asarray(points_base, np.float64).reshape(-1, 3)
        nrm = np.asarray(normals_base, np.float64).reshape(-1, 3)
        ok = np.isfinite(pts).all(axis=1) & np.isfinite(nrm).all(axis=1)
        pc = _cloud(pts[ok], nrm[ok]).voxel_down_sample(c.loop_voxel_m)
        kf = Keyframe(frame, np.asarray(T_map_base, float).copy(), np.asarray(pc.points),
                      np.asarray(pc.normals), float(travel_m))  # fmt: skip
        if self.keyframes:
            prev = self.keyframes[-1]
            T_prev_new = transforms.invert(prev.T_map_base) @ kf.T_map_base
            self._odo_info.append(self._information(kf, prev, T_prev_new))
        self.keyframes.append(kf)
        return kf

    def _information(self, src: Keyframe, dst: Keyframe, T_dst_src: np.ndarray) -> np.ndarray:
        """6 × 6 information of the relative pose ``T_dst_src`` from the two keyframes' points
        (Open3D's, rotation first), with a floor on its diagonal so a pair that shares no
        structure still ties the graph together."""
        if len(src.points) and len(dst.points):
            info = _reg.get_information_matrix_from_point_clouds(
                _cloud(src.points), _cloud(dst.points), self.cfg.loop_icp_distance_m,
                T_dst_src)  # fmt: skip
        else:
            info = np.zeros((6, 6))
        return info + np.eye(6) * 1.0

    # ------------------------------------------------------------------ loops

    def _submap(self, old: int) -> tuple[np.ndarray, np.ndarray]:
        """Keyframe ``old`` and its neighbours' points and normals in ``old``'s base frame —
        only keyframes taken ``loop_min_travel_m`` before the newest (never the newest
        itself: it would verify its own pose)."""
        k = self.cfg.loop_submap_keyframes
        newest = self.keyframes[-1].travel_m
        T_old = self.keyframes[old].T_map_base
        inv_old = transforms.invert(T_old)
        pts, nrm = [], []
        for j in range(max(0, old - k), min(len(self.keyframes) - 1, old + k + 1)):
            kf = self.keyframes[j]
            if newest - kf.travel_m < self.cfg.loop_min_travel_m:
                continue
            T = inv_old @ kf.T_map_base
            pts.append(kf.points @ T[:3, :3].T + T[:3, 3])
            nrm.append(kf.normals @ T[:3, :3].T)
        return np.concatenate(pts), np.concatenate(nrm)

    def candidates(self) -> list[int]:
        """Old keyframes the newest one may close a loop with, nearest first."""
        c = self.cfg
        if len(self.keyframes) < 2:
            return []
        new = self.keyframes[-1]
        out = []
        for i, kf in enumerate(self.keyframes[:-1]):
            if new.travel_m - kf.travel_m < c.loop_min_travel_m:
                break  # keyframes are in travel order: the rest are more recent still
            d_m, d_rad = _se2_diff(kf.T_map_base, new.T_map_base)
            if d_m <= c.loop_search_radius_m and d_rad <= c.loop_search_rad:
                out.append((d_m + 0.5 * d_rad, i))
        return [i for _, i in sorted(out)]

    def detect(self) -> LoopClosure | None:
        """The newest keyframe registered against its best candidate's submap, or None when
        no candidate verifies (tried nearest first, at most ``loop_max_tries``)."""
        c = self.cfg
        new_i = len(self.keyframes) - 1
        new = self.keyframes[-1]
        if len(new.points) < 50:
            return None
        for old_i in self.candidates()[: c.loop_max_tries]:
            old = self.keyframes[old_i]
            tp, tn = self._submap(old_i)
            if len(tp) < 50:
                continue
            T0 = transforms.invert(old.T_map_base) @ new.T_map_base  # the tracked relative pose
            src, dst = _cloud(new.points, new.normals), _cloud(tp, tn)
            res = _reg.registration_icp(
                src, dst, c.loop_icp_distance_m, T0,
                _reg.TransformationEstimationPointToPlane(),
                _reg.ICPConvergenceCriteria(max_iteration=30),
            )  # fmt: skip
            T = planar(np.asarray(res.transformation))
            # verified on the upright surfaces only: the floor fits at any x, y and heading
            up_s, up_d = np.abs(new.normals[:, 2]) < 0.5, np.abs(tn[:, 2]) < 0.5
            if up_s.sum() < 50 or up_d.sum() < 50:
                continue
            ev = _reg.evaluate_registration(_cloud(new.points[up_s]), _cloud(tp[up_d]),
                                            c.loop_icp_distance_m, T)  # fmt: skip
            if ev.fitness < c.loop_min_fitness or ev.inlier_rmse > c.loop_max_rmse_m:
                continue
            corr_m, corr_rad = _se2_diff(T0, T)
            if corr_m > c.loop_max_correction_m or corr_rad > c.loop_max_correction_rad:
                continue
            info = _reg.get_information_matrix_from_point_clouds(
                src, dst, c.loop_icp_distance_m, T) + np.eye(6)  # fmt: skip
            return LoopClosure(new_i, old_i, T, float(ev.fitness), float(ev.inlier_rmse),
                               corr_m, corr_rad, info)  # fmt: skip
        return None

    def worth_closing(self, lc: LoopClosure) -> bool:
        c = self.cfg
        return lc.correction_m >= c.loop_min_correction_m or (
            lc.correction_rad >= c.loop_min_correction_rad
        )

    # ------------------------------------------------------------------ the pose graph

    def optimise(self, lc: LoopClosure | None = None) -> np.ndarray:
        """Add ``lc`` (if given) and optimise: the keyframes' corrected base poses (K, 4, 4),
        planar, keyframe 0 fixed; each keyframe's ``T_map_base`` is updated to its own."""
        c = self.cfg
        if lc is not None:
            self.loops.append(lc)
        graph = _reg.PoseGraph()
        for kf in self.keyframes:
            graph.nodes.append(_reg.PoseGraphNode(kf.T_map_base.copy()))
        for k, info in enumerate(self._odo_info):
            a, b = self.keyframes[k], self.keyframes[k + 1]
            # source k, target k + 1: p_target = T @ p_source
            T = transforms.invert(b.T_map_base) @ a.T_map_base
            graph.edges.append(_reg.PoseGraphEdge(k, k + 1, T, info, uncertain=False))
        for loop in self.loops:
            # source new, target old
            graph.edges.append(_reg.PoseGraphEdge(
                loop.new, loop.old, loop.T_old_new, loop.information * c.loop_edge_weight,
                uncertain=True))  # fmt: skip
        option = _reg.GlobalOptimizationOption(
            max_correspondence_distance=c.loop_icp_distance_m,
            edge_prune_threshold=0.25, preference_loop_closure=c.loop_edge_weight,
            reference_node=0)  # fmt: skip
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            _reg.global_optimization(graph, _reg.GlobalOptimizationLevenbergMarquardt(),
                                     _reg.GlobalOptimizationConvergenceCriteria(), option)  # fmt: skip
        out = np.stack([planar(np.asarray(n.pose)) for n in graph.nodes])
        for kf, T in zip(self.keyframes, out, strict=True):
            z = kf.T_map_base[2, 3]
            kf.T_map_base = T.copy()
            kf.T_map_base[2, 3] = z
        self.closures += 1
        return out


__all__ = ["Keyframe", "KeyframeGraph", "LoopClosure", "planar"]
