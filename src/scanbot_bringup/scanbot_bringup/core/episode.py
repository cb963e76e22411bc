"""The in-process episode runner: simulator, perception, planners and navigator in one process.

Every component is the same core the ROS nodes wrap; here they are stepped synchronously,
without DDS, deterministically for a seed. Used by the ``evaluate`` command, by tests and by
training. Time is simulated time.

One episode::

    result = run_episode(EpisodeConfig(split="small", seed=3, global_policy="frontier"))
    result.final["sc"][0.05], result.final["mc"], result.termination

Loop: the mission (:mod:`.mission`) says what to do; navigation goals are driven by the
navigator core at ``control_rate_hz``; depth frames are rendered at ``camera_rate_hz`` and fused
(pose → TSDF, object map, quality map); the occupancy grid from the quality map is handed to
the navigator after every frame. Metrics are sampled every ``metrics_every_m`` of travel and at
the end.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from scanbot_bringup.core import metrics
from scanbot_bringup.core.fusion import Fusion, is_slam, map_size_for_scene
from scanbot_bringup.core.mission import CommandKind, Mission, MissionConfig
from scanbot_bringup.core.sc_index import SurfaceCoverage
from scanbot_common.core.transforms import matrix_to_se2, wrap_angle
from scanbot_global_planner.core.frontier import FrontierConfig, FrontierPolicy
from scanbot_global_planner.core.interface import GlobalObservation, observation_of_map
from scanbot_global_planner.core.oracle import OracleTourPolicy
from scanbot_global_planner.core.random_roi import RandomRoiPolicy
from scanbot_local_planner.core.greedy_nbv import GreedyNbvPolicy
from scanbot_local_planner.core.interface import LocalObservation
from scanbot_navigation.config import NavigatorConfig
from scanbot_navigation.core.navigator import SUCCEEDED, Navigator
from scanbot_sim_bridge.config import SENSOR_NAMES, NoiseConfig, WorldConfig, with_sensor
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.generator import GENERATOR_VERSION
from scanbot_sim_bridge.core.scene import Scene, generate_scene
from scanbot_sim_bridge.core.world import SimWorld

GLOBAL_POLICIES = ("frontier", "random", "oracle", "learned")
LOCAL_POLICIES = ("greedy", "learned", "none")
POSE_MODES = ("gt", "slam", "slam_model", "slam_loop")
#: Sensor models of an episode: the named presets of the simulator, or 'custom' (``world`` as
#: given).
SENSORS = (*SENSOR_NAMES, "custom")

#: Wheel-odometry noise in SLAM-pose mode (the perception issue's noisy-odometry runs).
SLAM_NOISE = NoiseConfig(seed=0, odom_linear_sigma=0.02, odom_angular_sigma=0.05,
                         odom_yaw_drift_radps=0.002)  # fmt: skip


@dataclass(frozen=True)
class EpisodeConfig:
    split: str = "small"
    seed: int = 0
    """Scene seed (with ``split``); also seeds the policies and the noise."""
    scene_file: str = ""
    """Load this scene file instead of generating one."""
    pose_mode: str = "gt"
    """'gt': perception trusts the ground-truth pose; 'slam': KISS-ICP on noisy odometry;
    'slam_model': frame-to-model tracking against the TSDF, Kalman-fused with the odometry."""
    sensor: str = "realistic"
    """'realistic' (structured-light depth noise, missing returns, 0.35–4 m, wheel-odometry
    drift: ``scanbot_sim_bridge.config.sensor_preset``), 'ideal' (exact depth; in 'slam' pose
    mode the odometry still has ``SLAM_NOISE``), or 'custom' (``world`` as given)."""
    global_policy: str = "frontier"
    local_policy: str = "greedy"
    camera_rate_hz: float = 4.0
    control_rate_hz: float = 10.0
    look_around_radps: float = 0.75
    max_distance_m: float = 150.0
    max_time_s: float = 1800.0
    max_rois: int = 100
    max_nbvs_per_roi: int = 4
    metrics_every_m: float = 1.0
    """Metrics (SC, MC, OC, OQ) are sampled every this many metres of travel (and at the end):
    the curves, time-to-threshold and areas under the curves come from these samples."""
    time_budget_s: float = 0.0
    """Time axis of the area under the curve (s); 0 = 1.5 × max_distance_m / 0.25 m/s."""
    look_around_at_roi: bool | None = None
    """360° turn on arriving at each ROI; None = only for the oracle tour (its viewpoints are
    panoramas)."""
    tsdf_voxel_m: float = 0.03
    tsdf_block_count: int = 30000
    world: WorldConfig = field(default_factory=WorldConfig)
    navigator: NavigatorConfig = field(default_factory=NavigatorConfig)
    frontier: FrontierConfig = field(default_factory=FrontierConfig)
    model_path: str = ""
    """The learned global policy's model directory ('' = the shipped models/global_policy:
    ``scanbot_global_planner.core.learned.find_model_dir``)."""
    local_model_path: str = ""
    """The learned local policy's model directory ('' = the shipped models/local_policy)."""

    def __post_init__(self):
        if self.global_policy not in GLOBAL_POLICIES:
            raise ValueError(
                f"global_policy: one of {GLOBAL_POLICIES}, got {self.global_policy!r}"
            )
        if self.local_policy not in LOCAL_POLICIES:
            raise ValueError(f"local_policy: one of {LOCAL_POLICIES}, got {self.local_policy!r}")
        if self.pose_mode not in POSE_MODES:
            raise ValueError(f"pose_mode: one of {POSE_MODES}, got {self.pose_mode!r}")
        if self.sensor not in SENSORS:
            raise ValueError(f"sensor: one of {SENSORS}, got {self.sensor!r}")
        if not (self.metrics_every_m > 0 and math.isfinite(self.metrics_every_m)):
            raise ValueError(f"metrics_every_m: must be > 0, got {self.metrics_every_m}")
        if not (self.time_budget_s >= 0 and math.isfinite(self.time_budget_s)):
            raise ValueError(f"time_budget_s: must be ≥ 0, got {self.time_budget_s}")
        if not (self.camera_rate_hz > 0 and self.control_rate_hz >= self.camera_rate_hz):
            raise ValueError("need camera_rate_hz > 0 and control_rate_hz ≥ camera_rate_hz")

    @property
    def method(self) -> str:
        return self.global_policy + (
            "" if self.local_policy == "none" else "+" + self.local_policy
        )


@dataclass
class EpisodeResult:
    config: dict
    scene: dict
    termination: str
    detail: str
    final: dict
    curve: list[dict]
    auc: dict
    """Normalised areas under SC@5 cm, MC, OC, OQ against distance and time (keys
    ``sc_distance`` … ``oq_time``), each the metric's mean over [0, budget]."""
    auc_budget: dict
    trajectory_gt: np.ndarray  # (N, 3) x, y, yaw
    trajectory_est: np.ndarray
    stats: dict
    wall_s: float
    sim_s: float

    def to_json(self) -> dict:
        d = asdict(self)
        d["trajectory_gt"] = np.round(self.trajectory_gt, 4).tolist()
        d["trajectory_est"] = np.round(self.trajectory_est, 4).tolist()
        return d


def sensor_world(cfg: EpisodeConfig) -> WorldConfig:
    """The world of an episode with its sensor model applied (noise seeded by the scene seed)."""
    wcfg = cfg.world
    if cfg.sensor == "custom":
        if is_slam(cfg.pose_mode) and not wcfg.noise.enabled:
            wcfg = replace(wcfg, noise=replace(SLAM_NOISE, seed=cfg.seed))
        return wcfg
    wcfg = with_sensor(wcfg, cfg.sensor, cfg.seed)
    if cfg.sensor == "ideal" and is_slam(cfg.pose_mode):
        wcfg = replace(wcfg, noise=replace(SLAM_NOISE, seed=cfg.seed))
    return wcfg


class GroundTruth:
    """GT of one scene for the metrics, computed once from the scene geometry."""

    def __init__(
        self,
        scene: Scene,
        sample_density_per_m2: float = 100.0,
        observability: gt.ObservabilityModel | None = None,
    ):
        self.free = gt.free_space_grid(scene)
        self.samples = gt.surface_samples(scene, sample_density_per_m2, seed=0)
        self.voxels = gt.object_voxels(scene)
        #: SC straight from the TSDF voxels (equal to extraction + k-d tree, 3–4× faster)
        self.coverage = SurfaceCoverage(self.samples.points, max(metrics.SC_EPSILONS_M))
        self.observability = observability or gt.ObservabilityModel()
        #: GT object voxels some reachable camera pose can see: the OC/OQ denominator
        self.observable = gt.observable_object_voxels(scene, self.voxels, self.observability)
        #: OC/OQ against these voxels, the GT side prepared once
        self.objects = metrics.ObjectScorer(self.voxels.centers, self.voxels.instance,
                                            self.voxels.voxel_size_m, self.observable)  # fmt: skip

    @property
    def observable_share(self) -> float:
        return float(self.observable.mean()) if len(self.observable) else 0.0


class Episode:
    """One episode, stepped by :meth:`run`. Attributes expose every core for tests."""

    def __init__(self, cfg: EpisodeConfig, scene: Scene | None = None):
        self.cfg = cfg
        if scene is None:
            scene = (
                Scene.load(cfg.scene_file)
                if cfg.scene_file
                else generate_scene(cfg.split, cfg.seed)
            )
        self.scene = scene
        wcfg = sensor_world(cfg)
        self.world = SimWorld(scene, wcfg)
        self.intr = self.world.intrinsics
        self.T_base_camera = self.world.T_base_camera
        start = scene.start
        self.fusion = Fusion(cfg.pose_mode, self.T_base_camera, (start.x_m, start.y_m),
                             scene.categories(), cfg.tsdf_voxel_m, cfg.tsdf_block_count,
                             map_size_m=map_size_for_scene(scene))  # fmt: skip
        self.tsdf, self.objects, self.qmap = (
            self.fusion.tsdf,
            self.fusion.objects,
            self.fusion.qmap,
        )
        self.nav = Navigator(cfg.navigator)
        self.mission = Mission(MissionConfig(
            max_rois=cfg.max_rois, max_nbvs_per_roi=cfg.max_nbvs_per_roi,
            max_distance_m=cfg.max_distance_m, max_time_s=cfg.max_time_s,
        ))  # fmt: skip
        if cfg.global_policy == "oracle":
            self.global_policy = OracleTourPolicy(scene)
        elif cfg.global_policy == "frontier":
            self.global_policy = FrontierPolicy(cfg.frontier)
        elif cfg.global_policy == "learned":
            from scanbot_global_planner.core.learned import LearnedPolicy, find_model_dir

            self.global_policy = LearnedPolicy.from_dir(find_model_dir(cfg.model_path))
        else:
            self.global_policy = RandomRoiPolicy(seed=cfg.seed)
        self.look_around_at_roi = (
            cfg.global_policy == "oracle"
            if cfg.look_around_at_roi is None
            else cfg.look_around_at_roi
        )
        self.global_policy.reset(cfg.seed)
        if cfg.local_policy == "learned":
            from scanbot_local_planner.core.learned_nbv import LearnedNbvPolicy
            from scanbot_local_planner.core.learned_nbv import find_model_dir as local_model_dir

            self.local_policy = LearnedNbvPolicy.from_dir(local_model_dir(cfg.local_model_path))
        else:
            self.local_policy = GreedyNbvPolicy() if cfg.local_policy == "greedy" else None
        if self.local_policy is not None:
            self.local_policy.reset(cfg.seed)
        cam = wcfg.camera
        om_cfg = self.objects.cfg
        self.gt = GroundTruth(scene, observability=gt.ObservabilityModel(
            camera_height_m=cam.height_m, vfov_deg=math.degrees(self.intr.vfov_rad),
            min_range_m=max(om_cfg.min_range_m, cam.min_range_m),
            max_range_m=min(om_cfg.max_range_m, cam.max_range_m),
            robot_radius_m=wcfg.robot.radius_m,
        ))  # fmt: skip
        self.global_ms: list[float] = []
        self.local_ms: list[float] = []
        self.frozen_frames = 0
        # state
        self.t_s = 0.0
        self.distance_m = 0.0
        self.rotation_rad = 0.0
        self.T_map_base_est = self.world.T_map_base
        self._T_map_odom = self.world.T_map_base @ np.linalg.inv(self.world.T_odom_base)
        self.roi_xy: tuple[float, float] | None = None
        self.curve: list[dict] = []
        self.traj_gt: list[tuple[float, float, float]] = []
        self.traj_est: list[tuple[float, float, float]] = []
        self.nav_results: list[dict] = []
        self._next_metrics_m = 0.0
        self._frame_period = 1.0 / cfg.camera_rate_hz
        self._next_frame_t = 0.0
        self._substeps = max(1, round(wcfg.robot.sim_rate_hz / cfg.control_rate_hz))

    # ------------------------------------------------------------------ sensing

    def sense(self) -> None:
        """Render a frame at the current pose and fuse it into every map."""
        frame = self.world.render()
        if frame is None:  # a frozen camera: nothing to fuse, the maps stay as they are
            self.frozen_frames += 1
            return
        # odometry expressed in the map frame from the known start pose, so the SLAM estimate
        # and the ground truth share one frame (the metrics compare them there)
        T_odom = self._T_map_odom @ self.world.T_odom_base
        est = self.fusion.add_frame(frame.depth_m, frame.instance_ids, self.intr,
                                    T_odom, self.world.T_map_base, self.world.time_s)  # fmt: skip
        self.T_map_base_est = est.T_map_base
        self.nav.set_map(self.qmap.occupancy())

    def est_pose(self) -> tuple[float, float, float]:
        return matrix_to_se2(self.T_map_base_est)

    # ------------------------------------------------------------------ motion

    def _drive(self, v: float, w: float) -> bool:
        """Apply (v, ω) for one control period; renders frames when due. Returns collided."""
        collided = False
        for _ in range(self._substeps):
            before = matrix_to_se2(self.world.T_map_base)
            step = self.world.step(v, w)
            after = matrix_to_se2(step.T_map_base)
            self.distance_m += math.hypot(after[0] - before[0], after[1] - before[1])
            self.rotation_rad += abs(wrap_angle(after[2] - before[2]))
            collided |= step.collided
        self.t_s = self.world.time_s
        if self.t_s + 1e-9 >= self._next_frame_t:
            self._next_frame_t += self._frame_period
            self.sense()
            self._record()
        return collided

    def _record(self) -> None:
        self.traj_gt.append(matrix_to_se2(self.world.T_map_base))
        self.traj_est.append(self.est_pose())
        if self.distance_m >= self._next_metrics_m:
            self._next_metrics_m = self.distance_m + self.cfg.metrics_every_m
            self.curve.append(self.measure())

    def look_around(self) -> None:
        turned = 0.0
        dt = 1.0 / self.cfg.control_rate_hz
        while turned < 2 * math.pi - 1e-6:
            self._drive(0.0, self.cfg.look_around_radps)
            turned += self.cfg.look_around_radps * dt

    def navigate(self, goal: tuple[float, float, float], source: str) -> tuple[bool, str]:
        """Drive to a goal with the navigator core; returns (succeeded, reason)."""
        yaw = None if math.isnan(goal[2]) else float(goal[2])
        decision = self.nav.set_goal(goal[0], goal[1], yaw, "map", source, self.t_s)
        if not decision.accepted:
            return False, decision.reason
        collided = False
        while True:
            x, y, th = self.est_pose()
            out = self.nav.step(x, y, th, self.t_s, collided)
            if out.results:
                res = out.results[-1]
                self.nav_results.append(res.to_dict())
                return res.status == SUCCEEDED, f"{res.status}: {res.reason}"
            collided = self._drive(out.command.linear_mps, out.command.angular_radps)
            if self.mission.on_progress(self.distance_m, self.t_s) is not None:
                self.nav.cancel("mission budget spent", self.t_s)
                return False, "budget"

    # ------------------------------------------------------------------ metrics

    def measure(self) -> dict:
        sc = self.gt.coverage.completeness(
            self.tsdf, self.gt.samples.weights_m2, metrics.SC_EPSILONS_M
        )
        om = self.objects
        obj = self.gt.objects.score(om.centres(), om.instance[: om.size], om.quality[: om.size])
        return {
            "distance_m": self.distance_m,
            "rotation_rad": self.rotation_rad,
            "time_s": metrics.travel_time_s(self.distance_m, self.rotation_rad),
            "sim_time_s": self.t_s,
            "mc": metrics.map_completeness(self.qmap.occupancy(), self.gt.free),
            "sc": {str(k): v for k, v in sc.items()},
            "oc": obj.oc,
            "oq": obj.oq,
            "rois": self.mission.stats.rois,
            "nbvs": self.mission.stats.nbvs,
        }

    # ------------------------------------------------------------------ the loop

    def run(self) -> EpisodeResult:
        wall0 = time.perf_counter()
        self.sense()
        self._record()
        cmd = self.mission.start()
        while cmd.kind is not CommandKind.FINISH:
            if cmd.kind is CommandKind.LOOK_AROUND:
                self.look_around()
                cmd = self.mission.on_look_around_done()
            elif cmd.kind is CommandKind.REQUEST_ROI:
                cmd = self.mission.on_roi(self._select_roi())
            elif cmd.kind is CommandKind.REQUEST_NBV:
                cmd = self.mission.on_nbv(self._select_nbv())
            elif cmd.kind is CommandKind.NAVIGATE:
                if cmd.goal_kind == "roi":
                    self.roi_xy = (cmd.goal[0], cmd.goal[1])
                ok, reason = self.navigate(cmd.goal, cmd.goal_kind)
                if self.mission.finished:
                    break
                if ok and cmd.goal_kind == "roi" and self.look_around_at_roi:
                    self.look_around()
                cmd = self.mission.on_navigation_result(ok, cmd.goal[:2], reason)
        final = self.measure()
        self.curve.append(final)
        sc = [c["sc"]["0.05"] for c in self.curve]
        mc = [c["mc"] for c in self.curve]
        d = [c["distance_m"] for c in self.curve]
        t = [c["time_s"] for c in self.curve]
        ttt = metrics.time_to_threshold(d, t, sc, mc)
        budget_d = self.cfg.max_distance_m
        budget_t = self.cfg.time_budget_s or 1.5 * budget_d / metrics.LINEAR_SPEED_MPS
        series = {"sc": sc, "mc": mc, "oc": [c["oc"] for c in self.curve],
                  "oq": [c["oq"] for c in self.curve]}  # fmt: skip
        auc = {
            f"{k}_distance": metrics.area_under_curve(d, v, budget_d) for k, v in series.items()
        }
        auc.update(
            {f"{k}_time": metrics.area_under_curve(t, v, budget_t) for k, v in series.items()}
        )
        s = self.mission.stats
        stats = {
            "rois": s.rois, "nbvs": s.nbvs, "failed_goals": s.failed_goals,
            "replans": sum(r.get("replans", 0) for r in self.nav_results),
            "frames": self.fusion.frames, "degraded_frames": self.fusion.degraded_frames,
            "loop_closures": self.fusion.loop_closures,
            "collisions": self.world.collisions, "frozen_frames": self.frozen_frames,
            "slip_bursts": self.world.slips,
            "distance_to_threshold_m": ttt[0], "time_to_threshold_s": ttt[1],
            "observable_share": self.gt.observable_share,
            "observable_voxels": int(self.gt.observable.sum()),
            "gt_object_voxels": len(self.gt.observable),
            "global_decision_ms": [round(x, 3) for x in self.global_ms],
            "local_decision_ms": [round(x, 3) for x in self.local_ms],
        }  # fmt: skip
        if isinstance(self.global_policy, OracleTourPolicy):
            stats["oracle_tour_length_m"] = self.global_policy.tour_length_m
            stats["oracle_viewpoints"] = len(self.global_policy.tour_xy)
            stats["oracle_coverable_share"] = self.global_policy.coverable_share
        cfgd = asdict(self.cfg)
        cfgd["method"] = self.cfg.method
        cfgd["world"] = asdict(self.world.config)  # with the sensor model applied
        return EpisodeResult(
            config=cfgd,
            scene={
                "split": self.cfg.split,
                "seed": self.cfg.seed,
                "generator": GENERATOR_VERSION,
                "navigable_area_m2": gt.navigable_area_m2(self.scene),
            },  # fmt: skip
            termination=self.mission.termination.value,
            detail=self.mission.detail,
            final=final,
            curve=self.curve,
            auc=auc,
            auc_budget={"distance_m": budget_d, "time_s": budget_t},
            trajectory_gt=np.asarray(self.traj_gt),
            trajectory_est=np.asarray(self.traj_est),
            stats=stats,
            wall_s=time.perf_counter() - wall0,
            sim_s=self.t_s,
        )

    def _select_roi(self):
        pose = self.est_pose()
        failed = tuple(self.mission.stats.failed_goal_xy)
        if self.cfg.global_policy == "learned":  # the map's own observation (no uint8 detour)
            obs = observation_of_map(self.qmap, pose, failed)
        else:
            obs = GlobalObservation(self.qmap.occupancy(), pose, None, self.qmap.names, failed)
        t0 = time.perf_counter()
        goal = self.global_policy.select(obs)
        self.global_ms.append((time.perf_counter() - t0) * 1000.0)
        return None if goal is None else goal.xy_m

    def _select_nbv(self):
        if self.local_policy is None or self.roi_xy is None:
            return None
        obs = LocalObservation(self.objects, self.qmap.occupancy(), self.est_pose(), self.roi_xy)
        t0 = time.perf_counter()
        view = self.local_policy.select(obs).view
        self.local_ms.append((time.perf_counter() - t0) * 1000.0)
        return view


def run_episode(cfg: EpisodeConfig, scene: Scene | None = None) -> EpisodeResult:
    ep = Episode(cfg, scene)
    try:
        return ep.run()
    finally:
        ep.world.close()
