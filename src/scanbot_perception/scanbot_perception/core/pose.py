"""Robot pose in the map frame: KISS-ICP refining wheel odometry, dead reckoning, or external.

KISS-ICP alone diverges on a narrow-FOV depth camera (platform-facts); with the odometry
increment as its motion prior it refines the odometry. Its Python ``register_frame`` has no
initial-guess argument (the guess is ``last_pose @ last_delta``), so :meth:`PoseEstimator.update`
sets ``last_delta`` to the odometry increment and runs ``register_frame``'s steps itself —
voxelize, align against the local map, update the threshold and the map — with the guards in
between: the map is only updated after the result is accepted, so a rejected correction never
pollutes it. ``deskew`` is always off and the preprocessor (the only step that reads
timestamps, and the one that aborts the process on degenerate ones) is never called; frames
with too few points, too small an extent or a single dominant plane are not registered
(odometry kept, pose flagged degraded).

The map frame is the odometry frame at the first frame (map = odom until ICP corrects).
Points are registered in base_link, so KISS-ICP's pose is ``T_map_base`` directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from kiss_icp.config import KISSConfig
from kiss_icp.kiss_icp import KissICP

from scanbot_common.core import transforms
from scanbot_perception.config import PoseConfig
from scanbot_perception.core.cloud import transform_points
from scanbot_perception.core.model_tracking import PlanarFilter, Registration, innovation
from scanbot_perception.core.se3 import blend, planar_merge, yaw_of

__all__ = ["PoseEstimate", "PoseEstimator", "blend", "planar_merge", "structure_check", "yaw_of"]

OK = ""
TOO_FEW_POINTS = "too_few_points"
TOO_SMALL_EXTENT = "too_small_extent"
DEGENERATE = "degenerate_structure"
CORRECTION_TOO_LARGE = "correction_too_large"
FIRST_FRAME = "first_frame"
TRACKING_FAILED = "tracking_failed"
LOW_FITNESS = "low_fitness"


#: The longest increment (s) the yaw-drift state takes b·dt out of: frames are ~0.2 s apart, a
#: camera freeze a few seconds; a longer gap is a clock that jumped, not elapsed time.
MAX_DRIFT_DT_S = 5.0


@dataclass(frozen=True)
class PoseEstimate:
    """``T_map_base`` 4×4; ``degraded``: in modes 'odometry_icp' ICP could not refine
    (``reason`` says why), in mode 'odometry_model' the pose's uncertainty (the planar
    filter's σ) is above ``model_degraded_sigma_m`` / ``_rad``, or the pose is in doubt
    (``in_doubt``) — ``reason`` still says what the frame's registration did."""

    T_map_base: np.ndarray
    degraded: bool
    reason: str
    icp_used: bool
    correction_m: float = 0.0
    correction_rad: float = 0.0
    #: mode 'odometry_model' with ``model_doubt_search_steps``: the odometry and the model
    #: disagree and no registration has settled it yet — the frame is not to be fused
    in_doubt: bool = False


def structure_check(
    points_base: np.ndarray, normals_base: np.ndarray | None, cfg: PoseConfig
) -> tuple[str, np.ndarray | None]:
    """(reason, weak direction): why a cloud cannot constrain ICP (a reason constant) or OK.

    For DEGENERATE the second item is the unit horizontal direction (base frame) along which
    the structure gives no point-to-plane constraint (along a single wall or a corridor).
    """
    n = len(points_base)
    if n < cfg.min_points:
        return TOO_FEW_POINTS, None
    centred = points_base - points_base.mean(axis=0)
    sv = np.linalg.svd(centred.astype(np.float64) / math.sqrt(n), compute_uv=False)
    if sv[1] < cfg.min_extent_m:  # a line or a blob: second principal std too small
        return TOO_SMALL_EXTENT, None
    if normals_base is not None and cfg.min_constraint_ratio > 0:
        nrm = np.asarray(normals_base, dtype=np.float64)
        nrm = nrm[np.isfinite(nrm).all(axis=1)]
        if len(nrm) < cfg.min_points:
            return TOO_FEW_POINTS, None
        # point-to-plane information of the horizontal translation: one wall (or a corridor)
        # leaves a direction with none, along which ICP would slide freely
        H = nrm[:, :2].T @ nrm[:, :2] / len(nrm)
        w, v = np.linalg.eigh(H)
        if w[0] < cfg.min_constraint_ratio:
            return DEGENERATE, np.array([v[0, 0], v[1, 0], 0.0])
    return OK, None


class PoseEstimator:
    """One robot's pose stream. ``T_base_camera``: camera optical frame → base_link."""

    def __init__(self, cfg: PoseConfig, T_base_camera: np.ndarray):
        self.cfg = cfg
        self.T_base_camera = transforms.check_transform(T_base_camera, "T_base_camera")
        kcfg = KISSConfig()
        kcfg.data.deskew = (
            False  # SIGABRT on degenerate timestamps; depth frames are instantaneous
        )
        kcfg.data.max_range = cfg.max_range_m
        kcfg.data.min_range = 0.0
        kcfg.mapping.voxel_size = cfg.voxel_size_m  # unset unless loaded from YAML
        kcfg.mapping.max_points_per_voxel = cfg.max_points_per_voxel
        kcfg.registration.max_num_iterations = cfg.max_num_iterations
        kcfg.registration.convergence_criterion = cfg.convergence_criterion
        kcfg.registration.max_num_threads = cfg.max_num_threads
        if cfg.fixed_threshold_m > 0:
            kcfg.adaptive_threshold.fixed_threshold = cfg.fixed_threshold_m
        self.icp = KissICP(kcfg)
        self.T_map_base: np.ndarray | None = None
        self._T_odom_base_prev: np.ndarray | None = None
        self._stamp_prev_s: float | None = None  # the last frame's stamp (update_model)
        self.frames = 0
        self.degraded_frames = 0
        #: ``model_doubt_search_steps``: frames in the current doubt (0 = none), doubts begun,
        #: doubts ended by an accepted registration, doubts given up after
        #: ``model_doubt_max_frames``
        self.doubt_frames = 0
        self.doubts = 0
        self.relocalisations = 0
        self.doubt_timeouts = 0
        #: the travel (m) and turn (rad) the odometry reported since the last accepted
        #: registration: how far off a slip can have put the pose
        self._since_accept = [0.0, 0.0]
        self._doubt_nu = None  # model_doubt_confirm: the last doubt frame's innovation
        self.filter = PlanarFilter(cfg)  # mode 'odometry_model': the pose's (x, y, yaw) covariance

    @property
    def initialised(self) -> bool:
        return self.T_map_base is not None

    def _accept(self, est: PoseEstimate) -> PoseEstimate:
        self.T_map_base = est.T_map_base
        self.frames += 1
        self.degraded_frames += int(est.degraded)
        return est

    def update_external(self, T_map_base: np.ndarray) -> PoseEstimate:
        """Trust a given pose (ground truth in the sim, or the robot's own localisation)."""
        T = transforms.check_transform(T_map_base, "T_map_base")
        return self._accept(PoseEstimate(T.copy(), False, OK, False))

    def _icp_cloud(self, points_cam: np.ndarray, normals_cam: np.ndarray | None):
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        r = np.linalg.norm(p, axis=1)
        keep = np.isfinite(r) & (r > self.cfg.min_range_m) & (r < self.cfg.max_range_m)
        pts = transform_points(self.T_base_camera, p[keep]).astype(np.float64)
        nrm = None
        if normals_cam is not None:
            nrm = np.asarray(normals_cam, dtype=np.float64).reshape(-1, 3)[keep]
            nrm = nrm @ self.T_base_camera[:3, :3].T
        return pts, nrm

    def update(
        self,
        T_odom_base: np.ndarray,
        points_cam: np.ndarray | None = None,
        normals_cam: np.ndarray | None = None,
    ) -> PoseEstimate:
        """One depth frame: odometry pose at its stamp, its (N, 3) camera-frame points and
        optionally their (N, 3) normals (for the degeneracy check)."""
        if self.cfg.mode == "odometry_model":
            raise ValueError("PoseEstimator.update: mode 'odometry_model' takes update_model()")
        T_odom_base = transforms.check_transform(T_odom_base, "T_odom_base")
        first = self._T_odom_base_prev is None
        if first:
            pred = T_odom_base.copy()
        else:
            delta = transforms.invert(self._T_odom_base_prev) @ T_odom_base
            pred = self.T_map_base @ delta
        self._T_odom_base_prev = T_odom_base.copy()
        if self.cfg.mode == "odometry" or points_cam is None:
            return self._accept(PoseEstimate(pred, False, OK, False))
        if self.cfg.mode == "external":
            raise ValueError("PoseEstimator.update: mode 'external' takes update_external()")

        pts, nrm = self._icp_cloud(points_cam, normals_cam)
        reason, weak = structure_check(pts, nrm, self.cfg) if len(pts) else (TOO_FEW_POINTS, None)
        icp = self.icp
        if reason not in (OK, DEGENERATE):
            # keep odometry; still extend the local map when the points are usable at all
            if reason != TOO_FEW_POINTS:
                _, frame_down = icp.voxelize(pts)
                icp.local_map.update(frame_down, pred)
            icp.last_pose, icp.last_delta = pred, np.eye(4)
            return self._accept(PoseEstimate(pred, True, reason, False))

        source, frame_down = icp.voxelize(pts)
        if first or icp.local_map.empty():
            icp.local_map.update(frame_down, pred)
            icp.last_pose = pred
            return self._accept(PoseEstimate(pred, False, FIRST_FRAME if first else OK, False))

        # register_frame's steps with last_delta := the odometry increment
        icp.last_delta = transforms.invert(icp.last_pose) @ pred
        initial_guess = icp.last_pose @ icp.last_delta
        sigma = icp.adaptive_threshold.get_threshold()
        new_pose = icp.registration.align_points_to_map(
            points=source,
            voxel_map=icp.local_map,
            initial_guess=initial_guess,
            max_correspondance_distance=3 * sigma,
            kernel=sigma,
        )
        new_pose = np.asarray(new_pose, dtype=np.float64)
        if self.cfg.planar:
            new_pose = planar_merge(new_pose, pred)
        if weak is not None:
            # degenerate structure: drop the correction along the unconstrained direction
            axis = pred[:3, :3] @ weak
            shift = new_pose[:3, 3] - pred[:3, 3]
            new_pose[:3, 3] -= (shift @ axis) * axis
        if self.cfg.icp_weight < 1.0:
            new_pose = blend(pred, new_pose, self.cfg.icp_weight)
        corr = transforms.invert(pred) @ new_pose
        corr_m = float(np.linalg.norm(corr[:3, 3]))
        corr_rad = float(math.acos(np.clip((np.trace(corr[:3, :3]) - 1) / 2, -1.0, 1.0)))
        if (
            not np.isfinite(new_pose).all()
            or corr_m > self.cfg.max_correction_m
            or corr_rad > self.cfg.max_correction_rad
        ):
            icp.local_map.update(frame_down, pred)
            icp.last_pose, icp.last_delta = pred, np.eye(4)
            return self._accept(
                PoseEstimate(pred, True, CORRECTION_TOO_LARGE, False, corr_m, corr_rad)
            )
        icp.adaptive_threshold.update_model_deviation(corr)
        icp.local_map.update(frame_down, new_pose)
        icp.last_delta = transforms.invert(icp.last_pose) @ new_pose
        icp.last_pose = new_pose
        return self._accept(
            PoseEstimate(new_pose, weak is not None, reason, True, corr_m, corr_rad)
        )

    def _yaw_search(self, register, pred: np.ndarray, reg):
        """The best fitting registration from ``pred`` turned by ±k ×
        ``model_yaw_search_rad`` about the base (k = 1 … ``model_yaw_search_steps``, nearest
        first), or ``reg`` when none fits at least ``model_min_fitness``."""
        c = self.cfg
        best = reg
        for r in self._turned(register, pred, c.model_yaw_search_steps):
            if r.T_map_camera is not None and r.fitness >= c.model_min_fitness and (
                best.T_map_camera is None or best.fitness < c.model_min_fitness
                or r.fitness > best.fitness
            ):  # fmt: skip
                best = r
        return best

    def _turned(self, register, pred: np.ndarray, steps: int):
        """The registrations from ``pred`` turned about the base by ±k ×
        ``model_yaw_search_rad``, k = 1 … ``steps``, nearest first."""
        for k in range(1, steps + 1):
            for sign in (1.0, -1.0):
                turn = sign * k * self.cfg.model_yaw_search_rad
                yield register(pred @ transforms.se2_to_matrix(0.0, 0.0, turn))

    def _doubt_search(self, register, pred: np.ndarray, reg):
        """In doubt: the registration to take from ``pred`` turned by ±k ×
        ``model_yaw_search_rad`` (k = 0 … ``model_doubt_search_steps``; ``reg`` is k = 0).
        A candidate must fit (≥ ``model_min_fitness``) and stay within what a slip can have
        done: the base moves less than its wheels report, so the pose can be off by at most
        the travel and the turn the odometry reported since the last accepted registration
        (+ ``model_doubt_slack_m`` / ``_rad``). k = 0 is kept unless another beats its fitness
        by ``model_doubt_margin`` (a turned start that converges elsewhere in an ambiguous
        view is not evidence of a slip)."""
        c = self.cfg
        travel, turn = self._since_accept

        def plausible(r) -> bool:
            if r.T_map_camera is None or r.fitness < c.model_min_fitness:
                return False
            nu = innovation(pred, self._base_pose(r, pred))
            return (math.hypot(nu[0], nu[1]) <= travel + c.model_doubt_slack_m
                    and abs(transforms.wrap_angle(nu[2])) <= turn + c.model_doubt_slack_rad)  # fmt: skip

        base = reg if plausible(reg) else None
        best = None
        for r in self._turned(register, pred, c.model_doubt_search_steps):
            if plausible(r) and (best is None or r.fitness > best.fitness):
                best = r
        if best is not None and (
            base is None or best.fitness >= base.fitness + c.model_doubt_margin
        ):
            return best, True
        return (base if base is not None else Registration(None, 0.0, 0.0, "no_plausible_fit"),
                False)  # fmt: skip

    def _base_pose(self, reg, pred: np.ndarray) -> np.ndarray:
        """The base pose a registration measured (planar, z / roll / pitch of ``pred``)."""
        return planar_merge(reg.T_map_camera @ transforms.invert(self.T_base_camera), pred)

    def _doubtful(self, pred: np.ndarray, reason: str) -> PoseEstimate:
        """A frame whose registration did not settle the doubt (or began one): the
        prediction, flagged degraded and not to be fused — until ``model_doubt_max_frames``
        such frames, after which the pose is taken as it is and fused again (a doubt that
        lasts is a robot lost beyond the search: mapping on beats mapping nothing; counted in
        ``doubt_timeouts``)."""
        if self.doubt_frames == 0:
            self.doubts += 1
            self._doubt_nu = None  # (an earlier doubt's registrations are not this one's)
        self.doubt_frames += 1
        if self.doubt_frames > self.cfg.model_doubt_max_frames:
            self.doubt_frames = 0
            self.doubt_timeouts += 1
            self._doubt_nu = None
            return self._accept(PoseEstimate(pred, self.filter.uncertain(), reason, False))
        return self._accept(PoseEstimate(pred, True, reason, False, in_doubt=True))

    def update_model(self, T_odom_base: np.ndarray, register, points_cam: np.ndarray | None = None,
                     normals_cam: np.ndarray | None = None,
                     stamp_s: float | None = None) -> PoseEstimate:  # fmt: skip
        """One depth frame in mode 'odometry_model': the odometry predicts, ``register`` (the
        predicted ``T_map_base`` → a :class:`~.model_tracking.Registration` of the frame
        against the model, in the camera frame) measures, the planar filter fuses. The frame's
        camera-frame points and normals give the degeneracy check (a single wall leaves the
        registration free along it). ``stamp_s`` (the frame's time, s) gives the increment's
        duration for the yaw-drift state (None: no drift taken out of this increment)."""
        T_odom_base = transforms.check_transform(T_odom_base, "T_odom_base")
        if self.cfg.mode != "odometry_model":
            raise ValueError(f"PoseEstimator.update_model: mode is {self.cfg.mode!r}")
        if self._T_odom_base_prev is None:
            self._T_odom_base_prev = T_odom_base.copy()
            self._stamp_prev_s = stamp_s
            self.filter = PlanarFilter(self.cfg)
            self._since_accept = [0.0, 0.0]
            return self._accept(PoseEstimate(T_odom_base.copy(), False, FIRST_FRAME, False))
        inc = transforms.invert(self._T_odom_base_prev) @ T_odom_base
        self._T_odom_base_prev = T_odom_base.copy()
        dt = 0.0
        if stamp_s is not None and self._stamp_prev_s is not None:
            # a clock jumping back gives 0; one jumping ahead is not all elapsed time
            dt = min(max(0.0, float(stamp_s) - self._stamp_prev_s), MAX_DRIFT_DT_S)
        if stamp_s is not None:
            self._stamp_prev_s = float(stamp_s)
        pred = self.T_map_base @ self.filter.correct(inc, dt)
        self._since_accept[0] += float(np.linalg.norm(inc[:2, 3]))
        self._since_accept[1] += abs(yaw_of(inc))
        self.filter.predict(inc, dt, yaw_of(self.T_map_base))
        doubt_on = self.cfg.model_doubt_search_steps > 0
        doubting = doubt_on and self.doubt_frames > 0
        weak = None
        if points_cam is not None:
            pts, nrm = self._icp_cloud(points_cam, normals_cam)
            reason, weak = (
                structure_check(pts, nrm, self.cfg) if len(pts) else (TOO_FEW_POINTS, None)
            )
            if reason not in (OK, DEGENERATE):
                if doubting:
                    return self._doubtful(pred, reason)
                return self._accept(PoseEstimate(pred, self.filter.uncertain(), reason, False))
        reg = register(pred)
        # in doubt every frame is searched: from a slipped prediction the plain registration
        # can converge near it and pass the gate (tried: trusting it when it passed cost SC@5
        # 0.75 → 0.34–0.41 on three of six training houses with slip)
        relocalise = doubting
        if relocalise:
            reg, turned = self._doubt_search(register, pred, reg)
        elif (reg.T_map_camera is None or reg.fitness < self.cfg.model_min_fitness) and (
            self.cfg.model_yaw_search_steps > 0
        ):
            reg = self._yaw_search(register, pred, reg)
        for failed, why in ((reg.T_map_camera is None, TRACKING_FAILED),
                            (reg.fitness < self.cfg.model_min_fitness, LOW_FITNESS)):  # fmt: skip
            if failed:
                if doubting:
                    return self._doubtful(pred, why)
                return self._accept(PoseEstimate(pred, self.filter.uncertain(), why, False))
        meas = self._base_pose(reg, pred)
        if relocalise and not turned and self.cfg.model_doubt_confirm:
            # the prediction's own registration: no evidence of a turn slip. It is taken as
            # it is when the gate passes it; widened for only when the doubt's registrations
            # agree (a slip's error stays, a wrong registration's wanders)
            nu = innovation(pred, meas)
            prev, self._doubt_nu = self._doubt_nu, nu
            relocalise = prev is not None and self.filter.agrees(nu, prev)
        if relocalise:  # the best fit against the model as it was: the odometry is worth little
            self.filter.widen(pred, meas, weak)
        new, _, accepted = self.filter.update(pred, meas, weak)
        if not accepted:
            if doubt_on:
                return self._doubtful(pred, CORRECTION_TOO_LARGE)
            return self._accept(PoseEstimate(pred, self.filter.uncertain(), CORRECTION_TOO_LARGE,
                                             False))  # fmt: skip
        if doubting:
            self.doubt_frames = 0
            self.relocalisations += int(relocalise)
        self._doubt_nu = None
        self._since_accept = [0.0, 0.0]
        corr = transforms.invert(pred) @ new
        return self._accept(PoseEstimate(
            new, self.filter.uncertain(), DEGENERATE if weak is not None else OK, True,
            float(np.linalg.norm(corr[:3, 3])), abs(yaw_of(corr))))  # fmt: skip
