"""Frame-to-model tracking against the TSDF, fused with wheel odometry by a planar Kalman filter.

KinectFusion-style: each depth frame is registered against the model being built, not against
the previous frame — the TSDF is ray-cast from the predicted camera pose (Open3D's
``VoxelBlockGrid.ray_cast`` on the blocks the frame's frustum touches) and the frame is aligned
to that rendered depth by coarse-to-fine point-to-plane odometry (Open3D's
``t.pipelines.odometry.rgbd_odometry_multi_scale``, depth only). The registration is
*absolute* (map frame), so errors do not accumulate from frame to frame as an odometry does.

A single registration at 128 × 128 with structured-light noise is less precise than one wheel
odometry increment (measured on training drives: ~6 mm per frame against 0.2 mm), so it is not
trusted outright: :class:`PlanarFilter` keeps the pose's (x, y, yaw) covariance, grows it by the
odometry's noise as the robot moves and turns, and blends each registration in by its own
covariance (inflated along the direction a single wall leaves unconstrained, from
:func:`~scanbot_perception.core.pose.structure_check`), after a χ² gate rejects outliers. The
turning drift of the wheels (5 % of every look-around) is what the model corrects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from scanbot_common.core import transforms
from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.config import PoseConfig
from scanbot_perception.core.cloud import depth_normals, depth_to_cloud, transform_points
from scanbot_perception.core.se3 import planar_merge, yaw_of


@dataclass(frozen=True)
class Registration:
    """One frame registered against the model: the camera pose it found (None = failed), the
    share of its (strided) points within ``model_depth_outlier_m`` of the model after the
    alignment (fitness), and the share with a correspondence at the last iteration."""

    T_map_camera: np.ndarray | None
    fitness: float
    model_share: float
    reason: str = ""


class FrameToModelTracker:
    """Registers depth frames against a :class:`~scanbot_perception.core.tsdf.TSDFFusion`.

    The model is the TSDF's surface within reach of the robot (the zero-crossing points of
    Open3D's ``extract_point_cloud`` with TSDF-gradient normals:
    :meth:`~scanbot_perception.core.tsdf.TSDFFusion.surface_of_blocks` — Open3D's own normals
    from that call point the wrong way on this build: a floor's came out horizontal), refreshed
    every ``model_refresh_frames`` integrated frames or after ``model_refresh_m`` of travel —
    incrementally: only the blocks integrated since the last refresh are re-read — with a
    KD-tree (SciPy) of the part near the robot built once per refresh. Each frame's points
    (every ``model_pixel_stride``-th pixel) are aligned to it by robust (Huber) point-to-plane Gauss-Newton in the robot's three planar degrees of
    freedom (x, y, yaw): a wheeled base on a flat floor, as the filter. (Open3D's ``ray_cast``
    of the volume, KinectFusion's renderer, was tried first: it renders only part of the image
    when its buffer is short and can stall on the CPU — isl-org/Open3D#5344, #6821.)
    """

    def __init__(self, cfg: PoseConfig):
        self.cfg = cfg
        self._tree = None
        self._model_pts = np.zeros((0, 3))  # the KD-tree's points (near the robot)
        self._model_nrm = np.zeros((0, 3))
        self._model_at = None  # (tsdf frames, x, y) of the last refresh
        self._all = (
            np.zeros((0, 3), np.float32),
            np.zeros((0, 3), np.float32),
            np.zeros(0, np.int64),
        )  # the whole surface: points, normals, block codes
        self._tsdf_id = None

    def _refresh(self, tsdf, center_xy, heading: float | None = None) -> None:
        """Bring the model up to date: re-read the surface of the blocks integrated since the
        last refresh (and their neighbours, whose crossings and gradients they change), keep
        the part near the robot, rebuild the KD-tree. Due after ``model_refresh_frames``
        integrated frames, ``model_refresh_m`` of travel or (``heading``: the camera's, rad)
        ``model_refresh_rad`` of turning."""
        c = self.cfg
        if self._model_at is not None and self._tsdf_id == tsdf.uid:
            frames, x, y, h = self._model_at
            turned = (0.0 if heading is None or h is None
                      else abs(transforms.wrap_angle(heading - h)))  # fmt: skip
            if (tsdf.frames - frames < c.model_refresh_frames
                    and math.hypot(center_xy[0] - x, center_xy[1] - y) < c.model_refresh_m
                    and turned < c.model_refresh_rad):  # fmt: skip
                return
        self._model_at = (tsdf.frames, float(center_xy[0]), float(center_xy[1]),
                          None if heading is None else float(heading))  # fmt: skip
        touched = tsdf.take_touched_blocks()  # (before a first read: nothing recorded yet)
        if self._tsdf_id != tsdf.uid:  # a new (or restored) TSDF: read all of it
            self._tsdf_id = tsdf.uid
            tsdf.record_touched = True
            pts, nrm, keys = tsdf.surface_of_blocks(None)
            self._all = (pts.astype(np.float32), nrm.astype(np.float32), _encode(keys))
        elif len(touched):
            offsets = np.array([[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0],
                                [0, 0, 1], [0, 0, -1]], np.int64)  # fmt: skip
            dirty = np.unique((touched[:, None, :] + offsets[None]).reshape(-1, 3), axis=0)
            pts, nrm, keys = tsdf.surface_of_blocks(dirty)
            old_p, old_n, old_k = self._all
            stay = ~np.isin(old_k, _encode(dirty))
            # float32: the whole house's surface is kept (~30 B a point)
            self._all = (np.concatenate([old_p[stay], pts.astype(np.float32)]),
                         np.concatenate([old_n[stay], nrm.astype(np.float32)]),
                         np.concatenate([old_k[stay], _encode(keys)]))  # fmt: skip
        pts, nrm, _ = self._all
        radius = c.model_depth_max_m + c.model_refresh_m + 0.5
        keep = (np.hypot(pts[:, 0] - center_xy[0], pts[:, 1] - center_xy[1]) < radius) & (
            np.isfinite(nrm).all(axis=1)
        )
        if keep.sum() < 100:
            self._tree = None
            return
        self._model_pts = pts[keep].astype(np.float64)
        self._model_nrm = nrm[keep].astype(np.float64)
        self._tree = cKDTree(self._model_pts)

    def register(self, tsdf, depth_m: np.ndarray, intr: CameraIntrinsics,
                 T_map_camera_pred: np.ndarray, normal_img: np.ndarray | None = None,
                 ) -> Registration:  # fmt: skip
        """Align ``depth_m`` (metres, NaN invalid) to the model near the predicted camera pose;
        the camera pose found, or None with the reason. ``normal_img``: the frame's
        :func:`~scanbot_perception.core.cloud.depth_normals` when the caller has them."""
        c = self.cfg
        cloud = depth_to_cloud(depth_m, intr, 0.1, c.model_depth_max_m, None, c.model_pixel_stride)
        if len(cloud.points) < 30:
            return Registration(None, 0.0, 0.0, "no_depth")
        # the camera's heading: its optical axis (z) in the map's x-y plane
        heading = math.atan2(T_map_camera_pred[1, 2], T_map_camera_pred[0, 2])
        self._refresh(tsdf, T_map_camera_pred[:2, 3], heading)
        if self._tree is None:
            return Registration(None, 0.0, 0.0, "no_model")
        if normal_img is None:
            normal_img = depth_normals(depth_m, intr)
        normals = normal_img[cloud.pixels[:, 0], cloud.pixels[:, 1]]
        good = np.isfinite(normals).all(axis=1)
        src = transform_points(T_map_camera_pred, cloud.points[good]).astype(np.float64)
        src_n = normals[good].astype(np.float64) @ T_map_camera_pred[:3, :3].T
        if len(src) < 30:
            return Registration(None, 0.0, 0.0, "no_depth")
        T = np.eye(4)  # the correction, applied in the map frame about the camera's position
        centre = T_map_camera_pred[:3, 3]
        fit = 0.0
        n_it = c.model_iterations
        for k in range(n_it):
            # the search radius shrinks from model_correspondence_m to model_depth_outlier_m:
            # wide to pull in a poor prediction, narrow so points of surfaces the model has
            # not seen yet are not matched to neighbouring ones (they bias the pose)
            d_max = c.model_correspondence_m + (
                c.model_depth_outlier_m - c.model_correspondence_m
            ) * min(1.0, k / max(1, n_it // 2))
            p = src @ T[:3, :3].T + T[:3, 3]
            dist, idx = self._tree.query(p, distance_upper_bound=d_max)
            ok = np.isfinite(dist)
            # a match must face the same way (a box's top edge is not its side)
            ok[ok] &= np.einsum("ij,ij->i", self._model_nrm[idx[ok]],
                                src_n[ok] @ T[:3, :3].T) > c.model_normal_agreement  # fmt: skip
            fit = float(ok.mean())
            if ok.sum() < 30:
                return Registration(None, fit, fit, "no_correspondence")
            q, n, pp = self._model_pts[idx[ok]], self._model_nrm[idx[ok]], p[ok]
            r = np.einsum("ij,ij->i", n, pp - q)
            lever = pp[:, :2] - centre[:2]
            J = np.column_stack([n[:, 0], n[:, 1], n[:, 1] * lever[:, 0] - n[:, 0] * lever[:, 1]])
            a = np.abs(r)
            w = np.where(
                a <= c.model_depth_huber_m, 1.0, c.model_depth_huber_m / np.maximum(a, 1e-12)
            )
            H = J.T @ (J * w[:, None])
            g = J.T @ (w * r)
            if np.linalg.cond(H) > 1e8:
                return Registration(None, fit, fit, "singular")
            dx, dy, dth = -np.linalg.solve(H, g)
            step = np.eye(4)
            step[:3, :3] = transforms.se2_to_matrix(0.0, 0.0, dth)[:3, :3]
            step[:3, 3] = centre - step[:3, :3] @ centre + np.array([dx, dy, 0.0])
            T = step @ T
            if math.hypot(dx, dy) < 1e-4 and abs(dth) < 1e-4 and d_max <= c.model_depth_outlier_m:
                break
        if not np.isfinite(T).all():
            return Registration(None, 0.0, fit, "non_finite")
        p = src @ T[:3, :3].T + T[:3, 3]
        dist, _ = self._tree.query(p, distance_upper_bound=c.model_depth_outlier_m)
        inliers = float(np.isfinite(dist).mean())
        return Registration(T @ T_map_camera_pred, inliers, fit)


def _encode(keys: np.ndarray) -> np.ndarray:
    """(K, 3) int block keys → (K,) int64, one number per block (|key| < 2²⁰)."""
    k = np.asarray(keys, np.int64).reshape(-1, 3) + (1 << 20)
    return (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]


def _tilt(T: np.ndarray) -> np.ndarray:
    """The rotation of ``T`` (4 × 4) with its yaw taken out (roll and pitch: ~identity)."""
    return transforms.se2_to_matrix(0.0, 0.0, -yaw_of(T))[:3, :3] @ T[:3, :3]


def se2_of(T: np.ndarray) -> np.ndarray:
    return np.array([T[0, 3], T[1, 3], yaw_of(T)])


def innovation(T_pred: np.ndarray, T_meas: np.ndarray) -> np.ndarray:
    """(dx, dy, dyaw) of ``T_meas`` from ``T_pred`` in the map frame, the yaw wrapped."""
    nu = se2_of(T_meas) - se2_of(T_pred)
    nu[2] = transforms.wrap_angle(nu[2])
    return nu


def with_se2(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``T`` moved to (x, y, yaw) = ``x`` (z, roll and pitch kept)."""
    target = np.eye(4)
    target[:3, :3] = transforms.se2_to_matrix(0.0, 0.0, float(x[2]))[:3, :3]
    target[:2, 3] = x[:2]
    return planar_merge(target, T)


class PlanarFilter:
    """Kalman filter on the robot's (x, y, yaw) in the map frame: odometry predicts, model
    registrations correct. ``P`` is the covariance (m², m·rad, rad², ...) of the states
    (x, y, yaw), then, each when enabled, the odometry's **turn-scale error** ``s``
    (``odom_turn_scale_sigma`` > 0: the wheels report (1 + s) × every turn), its **yaw
    drift** ``b`` (``odom_yaw_rate_sigma`` > 0: the heading creeps by b rad/s) and its
    **distance-scale error** ``k`` (``odom_distance_scale_sigma`` > 0: the wheels report
    (1 + k) × every distance). The filter learns them from the registrations and takes them
    out of each increment (:meth:`correct`), as an IMU filter learns a gyro's scale and bias."""

    def __init__(self, cfg: PoseConfig):
        self.cfg = cfg
        self.i_scale = 3 if cfg.odom_turn_scale_sigma > 0 else None
        """Index of the turn-scale state (None: not estimated)."""
        self.i_rate = (3 + (self.i_scale is not None)) if cfg.odom_yaw_rate_sigma > 0 else None
        """Index of the yaw-drift state (None: not estimated)."""
        n = 3 + (self.i_scale is not None) + (self.i_rate is not None)
        self.i_dist = n if cfg.odom_distance_scale_sigma > 0 else None
        """Index of the distance-scale state (None: not estimated)."""
        n += self.i_dist is not None
        self.P = np.zeros((n, n))
        if self.i_dist is not None:
            self.P[self.i_dist, self.i_dist] = cfg.odom_distance_scale_sigma**2
        if self.i_scale is not None:
            self.P[self.i_scale, self.i_scale] = cfg.odom_turn_scale_sigma**2
        if self.i_rate is not None:
            self.P[self.i_rate, self.i_rate] = cfg.odom_yaw_rate_sigma**2
        self.turn_scale = 0.0
        """The estimated turn-scale error s (0 without its state)."""
        self.yaw_rate = 0.0
        """The estimated yaw drift b in rad/s (0 without its state)."""
        self.distance_scale = 0.0
        """The estimated distance-scale error k (0 without its state)."""
        self.last_rejected: np.ndarray | None = None
        """The innovation (x, y, yaw) of the last registration if the gate rejected it."""

    @property
    def n(self) -> int:
        """States: 3 (x, y, yaw), plus the turn-scale error, the yaw drift and the
        distance-scale error, each when enabled."""
        return self.P.shape[0]

    def correct(self, increment: np.ndarray, dt: float = 0.0) -> np.ndarray:
        """The odometry increment (odom→base motion, 4 × 4, over ``dt`` seconds) with the
        estimated turn-scale error divided out of its yaw, the estimated drift b·dt taken out
        and the distance-scale error divided out of its translation (unchanged without those
        states)."""
        if (self.turn_scale == 0.0 and self.distance_scale == 0.0
                and (self.yaw_rate == 0.0 or dt <= 0.0)):  # fmt: skip
            return increment
        out = increment.copy()
        dth = yaw_of(increment) / (1.0 + self.turn_scale) - self.yaw_rate * max(dt, 0.0)
        out[:3, :3] = transforms.se2_to_matrix(0.0, 0.0, dth)[:3, :3] @ _tilt(increment)
        out[:2, 3] = increment[:2, 3] / (1.0 + self.distance_scale)
        return out

    def predict(self, increment: np.ndarray, dt: float = 0.0, yaw: float = 0.0) -> None:
        """Grow the covariance by one odometry increment (odom→base motion, 4 × 4, as the
        wheels reported it, over ``dt`` seconds, from a pose of heading ``yaw``)."""
        c = self.cfg
        dt = max(float(dt), 0.0)
        ds = float(np.linalg.norm(increment[:2, 3]))
        dth_raw = yaw_of(increment)
        dth = abs(dth_raw)
        q_t = c.odom_sigma_per_m * ds + 1e-4
        q_r = c.odom_yaw_sigma_per_rad * dth + c.odom_yaw_sigma_per_m * ds + 1e-4
        q = [q_t**2, q_t**2, q_r**2]
        F = np.eye(self.n)
        if self.i_scale is not None:  # yaw = yaw + dθ / (1 + s)
            F[2, self.i_scale] = -dth_raw / (1.0 + self.turn_scale) ** 2
            q.append((c.odom_turn_scale_walk * dth + 1e-6) ** 2)
        if self.i_rate is not None:  # yaw = yaw − b·dt
            F[2, self.i_rate] = -dt
            q.append(c.odom_yaw_rate_walk**2 * dt + 1e-12)
        if self.i_dist is not None:  # (x, y) = (x, y) + R(yaw) t / (1 + k)
            t_map = transforms.se2_to_matrix(0.0, 0.0, yaw)[:2, :2] @ increment[:2, 3]
            F[:2, self.i_dist] = -t_map / (1.0 + self.distance_scale) ** 2
            q.append((c.odom_distance_scale_walk * ds + 1e-6) ** 2)
        self.P = F @ self.P @ F.T + np.diag(q)

    def measurement_covariance(self, yaw: float, weak_base: np.ndarray | None) -> np.ndarray:
        """R in the map frame: the registration's σ, with a direction the structure leaves
        unconstrained (base frame, unit) made uninformative."""
        c = self.cfg
        Rb = np.eye(2) * c.model_sigma_xy_m**2
        if weak_base is not None:
            w = np.asarray(weak_base[:2], float)
            Rb = Rb + 100.0 * np.outer(w, w)
        rot = transforms.se2_to_matrix(0.0, 0.0, yaw)[:2, :2]
        R = np.zeros((3, 3))
        R[:2, :2] = rot @ Rb @ rot.T
        R[2, 2] = c.model_sigma_yaw_rad**2
        return R

    def update(self, T_pred: np.ndarray, T_meas: np.ndarray,
               weak_base: np.ndarray | None = None) -> tuple[np.ndarray, float, bool]:  # fmt: skip
        """(pose, Mahalanobis distance², accepted): ``T_pred`` corrected by the registration
        ``T_meas``, or unchanged when the χ² gate rejects it. When the registration before was
        rejected too and the two agree (:meth:`agrees`: the odometry slipped, the model did
        not move), the covariance grows by ``model_reject_inflation`` × the innovation² (along
        the directions the structure constrains), so the next registration that agrees passes
        the gate; one wild registration, or two that disagree, move nothing."""
        xp, nu = se2_of(T_pred), innovation(T_pred, T_meas)
        S = self.P[:3, :3] + self.measurement_covariance(xp[2], weak_base)
        d2 = float(nu @ np.linalg.solve(S, nu))
        if not math.isfinite(d2) or d2 > self.cfg.model_gate_chi2:
            previous, self.last_rejected = self.last_rejected, nu if math.isfinite(d2) else None
            if (math.isfinite(d2) and self.cfg.model_reject_inflation > 0
                    and previous is not None and self.agrees(nu, previous)):  # fmt: skip
                self._inflate(nu, xp[2], weak_base, self.cfg.model_reject_inflation)
            return T_pred, d2, False
        self.last_rejected = None
        K = self.P[:, :3] @ np.linalg.inv(S)  # (n, 3): H = [I₃ 0]
        dx = K @ nu
        x = xp + dx[:3]
        x[2] = transforms.wrap_angle(x[2])
        n = self.n
        if self.i_scale is not None:
            lim = 4.0 * self.cfg.odom_turn_scale_sigma
            self.turn_scale = float(np.clip(self.turn_scale + dx[self.i_scale], -lim, lim))
        if self.i_rate is not None:
            lim = 4.0 * self.cfg.odom_yaw_rate_sigma
            self.yaw_rate = float(np.clip(self.yaw_rate + dx[self.i_rate], -lim, lim))
        if self.i_dist is not None:
            lim = 4.0 * self.cfg.odom_distance_scale_sigma
            self.distance_scale = float(np.clip(self.distance_scale + dx[self.i_dist], -lim,
                                                lim))  # fmt: skip
        H = np.zeros((3, n))
        H[:, :3] = np.eye(3)
        self.P = (np.eye(n) - K @ H) @ self.P
        self.P = 0.5 * (self.P + self.P.T)
        return with_se2(T_pred, x), d2, True

    def _inflate(self, nu: np.ndarray, yaw: float, weak_base: np.ndarray | None,
                 factor: float) -> None:  # fmt: skip
        """P += factor × v vᵀ, v the innovation ``nu`` less its component along the direction
        a single wall leaves free (not evidence)."""
        v = np.asarray(nu, float).copy()
        if weak_base is not None:
            rot = transforms.se2_to_matrix(0.0, 0.0, yaw)[:2, :2]
            axis = rot @ np.asarray(weak_base[:2], float)
            v[:2] -= (v[:2] @ axis) * axis
        self.P[:3, :3] = self.P[:3, :3] + factor * np.outer(v, v)
        self.P = 0.5 * (self.P + self.P.T)

    def widen(self, T_pred: np.ndarray, T_meas: np.ndarray,
              weak_base: np.ndarray | None = None) -> None:  # fmt: skip
        """Widen the covariance by the innovation of ``T_meas`` (× 4: the gate then passes it,
        and the update moves the pose most of the way there): the prediction is in doubt."""
        self._inflate(innovation(T_pred, T_meas), yaw_of(T_pred), weak_base, 4.0)

    def agrees(self, nu: np.ndarray, previous: np.ndarray) -> bool:
        """Two innovations tell the same story: they differ by at most
        ``model_reject_agree_m`` / ``_rad`` or half the newer one (a slip grows the innovation
        frame by frame)."""
        c = self.cfg
        dxy = float(np.linalg.norm(nu[:2] - previous[:2]))
        dyaw = abs(transforms.wrap_angle(float(nu[2] - previous[2])))
        return (dxy <= max(c.model_reject_agree_m, 0.5 * float(np.linalg.norm(nu[:2])))
                and dyaw <= max(c.model_reject_agree_rad, 0.5 * abs(float(nu[2]))))  # fmt: skip

    def sigmas(self) -> tuple[float, float]:
        """(position σ: the larger principal σ of x, y in metres, yaw σ in radians)."""
        ev = np.linalg.eigvalsh(self.P[:2, :2])
        return float(math.sqrt(max(ev[-1], 0.0))), float(math.sqrt(max(self.P[2, 2], 0.0)))

    def uncertain(self) -> bool:
        """The pose's uncertainty is above ``model_degraded_sigma_m`` / ``_rad``."""
        s_xy, s_yaw = self.sigmas()
        return s_xy > self.cfg.model_degraded_sigma_m or s_yaw > self.cfg.model_degraded_sigma_rad
