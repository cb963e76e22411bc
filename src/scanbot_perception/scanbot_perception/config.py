"""Parameters of the perception cores and nodes: frozen dataclasses, units in the field names.

ROS parameters and YAML keys are the field names one-for-one (see ``config/*.yaml``). Every
``__post_init__`` raises ValueError naming the field and the allowed range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace


def _positive(obj, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{type(obj).__name__}.{n}: must be a positive number, got {v!r}")


def _non_negative(obj, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ValueError(f"{type(obj).__name__}.{n}: must be ≥ 0, got {v!r}")


def _share(obj) -> None:
    v = obj.checkpoint_max_share
    if not (isinstance(v, (int, float)) and 0 <= v <= 1):
        raise ValueError(f"{type(obj).__name__}.checkpoint_max_share: in [0, 1], got {v!r}")


POSE_MODES = ("odometry_icp", "odometry_model", "odometry", "external")


@dataclass(frozen=True)
class CloudConfig:
    """Depth image → the published frame cloud (the quality map's and local planner's input).

    Defaults are the reference map's limits on depth along the optical axis (0.1–3.0 m)."""

    #: Keep pixels whose depth along the optical axis is above this (metres).
    min_depth_m: float = 0.1
    #: ... and below this (metres). Pixels beyond are dropped, not clamped.
    max_depth_m: float = 3.0
    #: Keep every n-th pixel in u and v before back-projection (1 = all).
    pixel_stride: int = 1

    def __post_init__(self):
        _non_negative(self, "min_depth_m")
        _positive(self, "max_depth_m", "pixel_stride")
        if self.max_depth_m <= self.min_depth_m:
            raise ValueError("CloudConfig.max_depth_m: must be larger than min_depth_m")


@dataclass(frozen=True)
class PoseConfig:
    """Pose estimation: KISS-ICP refining wheel odometry, or an external pose."""

    #: "odometry_icp" (KISS-ICP with the odometry increment as prior), "odometry_model"
    #: (frame-to-model tracking against the TSDF, Kalman-fused with odometry), "odometry" (dead
    #: reckoning only), or "external" (trust the given pose: ground truth or robot localisation).
    mode: str = "odometry_icp"
    #: KISS-ICP map voxel (metres); its source cloud uses 1.5× this, its map 0.5×.
    voxel_size_m: float = 0.08
    #: KISS-ICP keeps map points within this distance of the robot (metres).
    max_range_m: float = 6.0
    #: Points closer to the camera than this are ignored by ICP (metres).
    min_range_m: float = 0.2
    #: Max correspondence distance = 3 × this (metres). 0 = KISS-ICP's adaptive threshold,
    #: which starts at 2 m and is far too loose indoors.
    fixed_threshold_m: float = 0.1
    max_points_per_voxel: int = 10
    #: Gauss-Newton iterations per frame, and the step norm that ends them early. From a good
    #: odometry prior a few iterations suffice; noisy depth rarely meets a tight criterion,
    #: and each iteration costs ~3–10 ms at 128×128 on this machine.
    max_num_iterations: int = 10
    convergence_criterion: float = 1e-3
    #: Guards (below any of these the frame is not registered: odometry kept, pose degraded).
    min_points: int = 200
    #: Minimum spread (std, metres) of the cloud along its second principal axis.
    min_extent_m: float = 0.3
    #: Minimum of the horizontal point-to-plane information, as a share of the points: a
    #: single wall constrains translation only along its normal (ICP would slide along it).
    min_constraint_ratio: float = 0.15
    #: Reject an ICP correction (relative to the odometry prediction) larger than these.
    max_correction_m: float = 0.25
    max_correction_rad: float = 0.15
    #: Share of the ICP correction applied (1 = all; lower trades drift for less jitter).
    icp_weight: float = 1.0
    #: Project the ICP result onto the ground plane: keep x, y, yaw from ICP and z, roll,
    #: pitch from odometry (a wheeled robot on a flat floor).
    planar: bool = True
    #: Threads for KISS-ICP (0 = all cores).
    max_num_threads: int = 1
    # ---- "odometry_model": frame-to-model tracking against the TSDF, fused with odometry by a
    # planar (x, y, yaw) Kalman filter (core/model_tracking.py; docs/perception.md). Defaults
    # chosen on training-seed drives (bench/bench_slam_tracking.py).
    #: Frame depth is used, and the model kept, up to this range (metres).
    model_depth_max_m: float = 4.0
    #: Gauss-Newton iterations of the point-to-plane alignment (x, y, yaw).
    model_iterations: int = 8
    #: The alignment uses every this-th pixel in u and v (128 × 128 → ~1 800 points at 3).
    model_pixel_stride: int = 3
    #: Nearest model point searched this far from each frame point (metres).
    model_correspondence_m: float = 0.15
    #: The model (TSDF surface near the robot) is re-extracted after this many integrated
    #: frames, this much travel (metres) or this much turning of the camera (rad). Without
    #: the turn, a look-around on the spot registered its frames for 12 frames (~120°)
    #: against a model that held none of what they newly saw: they failed, and the frames
    #: fused at the odometry's heading built its turn error into the model (2026-12-21).
    model_refresh_frames: int = 12
    model_refresh_m: float = 1.0
    model_refresh_rad: float = 0.35
    #: A registration with fewer of its points this close to the model (its fitness) is not
    #: used: odometry kept, frame flagged degraded.
    model_min_fitness: float = 0.3
    #: Fitness counts points within this of the model; the alignment's Huber delta (metres).
    model_depth_outlier_m: float = 0.07
    model_depth_huber_m: float = 0.02
    #: A frame point and its model match must have normals at least this aligned (cosine).
    model_normal_agreement: float = 0.8
    #: Standard deviation of one registration in x, y (base frame, metres) and yaw (rad).
    model_sigma_xy_m: float = 0.02
    model_sigma_yaw_rad: float = 0.01
    #: Wheel-odometry noise the filter assumes: translation σ per metre driven, yaw σ per
    #: radian turned and per metre driven (the realistic sensor's 2 %/5 % random plus 1 %/2 %
    #: systematic errors, rounded up; the yaw one raised from 0.07 to 0.15 on 2026-12-21: the
    #: systematic part is correlated from frame to frame, which a white-noise filter counts
    #: too small — chosen with the turn-scale state on validation houses, docs/perception.md).
    odom_sigma_per_m: float = 0.03
    odom_yaw_sigma_per_rad: float = 0.15
    odom_yaw_sigma_per_m: float = 0.01
    #: > 0: the filter also estimates the odometry's turn-scale error s (the wheels report
    #: (1 + s) × every turn) from the registrations, prior σ this, and divides it out of every
    #: increment; it may wander by odom_turn_scale_walk per radian turned. 0 = off.
    odom_turn_scale_sigma: float = 0.03
    odom_turn_scale_walk: float = 0.001
    #: > 0: the filter also estimates the odometry's constant yaw drift b (rad/s: a gyro-free
    #: base's heading creeps by b every second, driving or not — the realistic sensor's
    #: odom_yaw_drift_radps) from the registrations, prior σ this, and takes b·dt out of every
    #: increment (dt from the frames' stamps); b may wander by odom_yaw_rate_walk rad/s per
    #: √s. Without it the filter lags a constant drift by a fraction of a degree every frame and
    #: the model is built at the lagging heading (medium validation houses drifted +4–8° while
    #: driving straight). 0 = off. On (σ 0.005) since 2026-12-21: medium validation 90001 /
    #: 90003, 120 m, yaw RMS 2.19 → 1.46° / 2.41 → 1.42°, SC@5 0.479 → 0.495 / 0.389 → 0.466
    #: (docs/perception.md, "The odometry's yaw drift").
    odom_yaw_rate_sigma: float = 0.005
    odom_yaw_rate_walk: float = 1e-5
    #: > 0: the filter also estimates the odometry's distance-scale error k (the wheels report
    #: (1 + k) × every distance: a worn tyre, the realistic sensor's odom_linear_bias 1 %) from
    #: the registrations, prior σ this, and divides it out of every increment's translation;
    #: it may wander by odom_distance_scale_walk per metre driven. 0 = off. On (σ 0.02) since
    #: 2026-12-21: medium validation 90001 / 90003, 120 m, position RMSE 0.252 → 0.129 m /
    #: 0.273 → 0.049 m, SC@5 0.495 → 0.556 / 0.466 → 0.643 (on top of the yaw-drift state;
    #: docs/perception.md, "The wheels' distance scale").
    odom_distance_scale_sigma: float = 0.02
    odom_distance_scale_walk: float = 0.001
    #: A registration whose Mahalanobis distance² from the prediction exceeds this is an
    #: outlier (χ², 3 degrees of freedom: 11.34 = 99 %).
    model_gate_chi2: float = 11.34
    #: A registration the gate rejects although it fitted the model (fitness ≥
    #: model_min_fitness), right after one that was rejected too and agrees with it (within
    #: model_reject_agree_m / _rad or half its own innovation), adds this × its innovation² to
    #: the covariance: the odometry has slipped, so the next registration that agrees is
    #: accepted and corrects the pose (a wheel-slip burst otherwise leaves every later
    #: registration outside a gate that never grows). 0 = off (rejections change nothing).
    model_reject_inflation: float = 1.0
    model_reject_agree_m: float = 0.05
    model_reject_agree_rad: float = 0.05
    #: A frame whose registration the gate rejected is kept out of the TSDF, the object map
    #: and the quality map (its pose is known to disagree with the model; fused, it would
    #: corrupt the model the next registrations align to). False = fuse every frame.
    model_skip_gated_frames: bool = False
    #: When the registration from the odometry's prediction fails or fits below
    #: model_min_fitness, it is retried from the prediction turned by ±k × this (k = 1 …
    #: model_yaw_search_steps) and the best fitting one is the measurement: a wheel that slips
    #: during a turn leaves a heading error of tenths of a radian, beyond the registration's
    #: basin (model_correspondence_m at 2–4 m range). 0 steps = off, the default: with 4
    #: steps, on 8 training houses with wheel slip, SC@5 −0.038 against the filter alone (1/8
    #: houses better; docs/results/slam_slip) — a wrong heading that fits is found as often.
    model_yaw_search_rad: float = 0.15
    model_yaw_search_steps: int = 0
    #: > 0: a registration the gate rejects puts the pose **in doubt** (the odometry and the
    #: model disagree: a wheel slip, most often): until a registration is accepted again the
    #: frames are kept out of the TSDF, the object map and the quality map (fused at a pose
    #: known to be doubtful they bend the model every later registration aligns to — what
    #: made slips permanent), the pose is flagged degraded, and every frame is registered from
    #: the prediction turned by ±k × model_yaw_search_rad (k = 0 … this) — the best fitting
    #: one (≥ model_min_fitness) is the measurement, the covariance widened by its innovation
    #: (a relocalisation against the model as it was before the doubt). After
    #: model_doubt_max_frames frames in doubt the pose is taken as it is and fusing resumes.
    #: 0 = off (gated frames are fused, as model_skip_gated_frames false). On (6) since
    #: 2026-12-21: six training houses with wheel slip SC@5 0.390 → 0.694 (6/6 better),
    #: position RMSE 0.98 → 0.06 m; without slip 0.747 → 0.729 (docs/reliability.md, "The
    #: doubt state").
    model_doubt_search_steps: int = 6
    model_doubt_max_frames: int = 12
    #: A relocalisation in doubt must stay within the travel / turn the odometry reported since
    #: the last accepted registration plus these (a slip only over-reports motion: the base
    #: cannot be further off than the wheels claimed to move) — without the bound, one doubt
    #: on a training house without slip "relocalised" 0.8 m away (SC@5 0.80 → 0.53).
    model_doubt_slack_m: float = 0.1
    model_doubt_slack_rad: float = 0.1
    #: ... and a turned start's registration replaces the prediction's own only when it fits
    #: better by this share of points.
    model_doubt_margin: float = 0.05
    #: In doubt, when no turned start wins, the prediction's own registration is accepted only
    #: through the normal gate, unless two doubt frames' registrations agree (then widened for,
    #: as a translation slip): a single wrong registration is not taken as a relocalisation.
    #: On since 2026-12-21 (without slip SC@5 −0.018 against −0.026 unconfirmed, with slip
    #: +0.303 against +0.311, six training houses).
    model_doubt_confirm: bool = True
    #: A pose is flagged degraded when the filter's standard deviation exceeds either of these
    #: (position: the larger principal σ of x, y; heading: σ of yaw) — the health signal of
    #: /diagnostics and the episode's degraded_frames, whatever the frame's registration did.
    model_degraded_sigma_m: float = 0.05
    model_degraded_sigma_rad: float = 0.05
    # ---- loop closure over keyframes, mode "odometry_model" (core/loop_closure.py;
    # docs/perception.md "Loop closure"). Off by default until it is measured to help.
    loop_closure: bool = False
    #: A keyframe every this much travel (metres) or turning (rad) of the tracked pose.
    loop_keyframe_m: float = 0.3
    loop_keyframe_rad: float = 0.26
    #: Keyframe points are downsampled to this voxel (metres) for registration.
    loop_voxel_m: float = 0.05
    #: Old keyframes within this distance (metres) and heading difference (rad) of the newest,
    #: taken at least loop_min_travel_m of travel before it, are loop candidates.
    loop_search_radius_m: float = 1.0
    loop_search_rad: float = 0.6
    loop_min_travel_m: float = 8.0
    #: The candidate's submap: it and this many keyframes on each side.
    loop_submap_keyframes: int = 3
    #: Candidates tried per new keyframe (nearest first).
    loop_max_tries: int = 2
    #: Point-to-plane ICP correspondence distance (metres); the verification's bounds.
    loop_icp_distance_m: float = 0.08
    loop_min_fitness: float = 0.5
    loop_max_rmse_m: float = 0.03
    loop_max_correction_m: float = 0.5
    loop_max_correction_rad: float = 0.2
    #: A verified loop implying less correction than this is not worth re-integrating.
    loop_min_correction_m: float = 0.03
    loop_min_correction_rad: float = 0.01
    #: Loop edges' information × this against the keyframe-to-keyframe edges.
    loop_edge_weight: float = 1.0
    #: Keep every fused frame's depth and ids (float16 / uint16: ~64 KB at 128 × 128), anchored
    #: to its keyframe, so a closure re-integrates the maps from all of them; False = from the
    #: keyframes alone (less memory, the frames between keyframes lost to the rebuilt maps).
    loop_keep_frames: bool = True

    def __post_init__(self):
        if self.mode not in POSE_MODES:
            raise ValueError(f"PoseConfig.mode: one of {POSE_MODES}, got {self.mode!r}")
        _positive(self, "model_depth_max_m", "model_iterations", "model_depth_outlier_m")
        _positive(self, "model_pixel_stride", "model_correspondence_m", "model_refresh_frames")
        _positive(self, "model_refresh_m", "model_refresh_rad")
        _non_negative(
            self,
            "odom_turn_scale_sigma",
            "odom_turn_scale_walk",
            "odom_yaw_rate_sigma",
            "odom_yaw_rate_walk",
            "odom_distance_scale_sigma",
            "odom_distance_scale_walk",
        )
        _positive(
            self,
            "loop_keyframe_m",
            "loop_keyframe_rad",
            "loop_voxel_m",
            "loop_search_radius_m",
            "loop_search_rad",
            "loop_icp_distance_m",
            "loop_max_rmse_m",
            "loop_max_correction_m",
            "loop_max_correction_rad",
            "loop_edge_weight",
            "loop_max_tries",
        )
        _non_negative(
            self,
            "loop_min_travel_m",
            "loop_submap_keyframes",
            "loop_min_correction_m",
            "loop_min_correction_rad",
        )
        if not 0.0 <= self.loop_min_fitness <= 1.0:
            raise ValueError(f"PoseConfig.loop_min_fitness: must be in [0, 1], got "
                             f"{self.loop_min_fitness}")  # fmt: skip
        _positive(self, "model_yaw_search_rad")
        if self.model_yaw_search_steps < 0:
            raise ValueError(f"PoseConfig.model_yaw_search_steps: must be ≥ 0, got "
                             f"{self.model_yaw_search_steps}")  # fmt: skip
        _non_negative(self, "model_doubt_slack_m", "model_doubt_slack_rad", "model_doubt_margin")
        for name in ("model_doubt_search_steps", "model_doubt_max_frames"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"PoseConfig.{name}: must be an integer ≥ 0, got {v!r}")
        _positive(self, "model_depth_huber_m", "model_sigma_xy_m", "model_sigma_yaw_rad")
        _positive(self, "model_gate_chi2", "model_degraded_sigma_m", "model_degraded_sigma_rad")
        _non_negative(
            self, "model_reject_inflation", "model_reject_agree_m", "model_reject_agree_rad"
        )
        _non_negative(self, "odom_sigma_per_m", "odom_yaw_sigma_per_rad", "odom_yaw_sigma_per_m")
        if not -1.0 <= self.model_normal_agreement <= 1.0:
            raise ValueError(
                "PoseConfig.model_normal_agreement: a cosine in [-1, 1], got "
                f"{self.model_normal_agreement}"
            )
        if not 0.0 <= self.model_min_fitness <= 1.0:
            raise ValueError(
                f"PoseConfig.model_min_fitness: must be in [0, 1], got {self.model_min_fitness}"
            )
        _positive(self, "voxel_size_m", "max_range_m", "max_correction_m", "max_correction_rad")
        _positive(self, "max_points_per_voxel", "max_num_iterations", "min_points")
        _non_negative(self, "min_range_m", "fixed_threshold_m", "min_extent_m")
        _positive(self, "convergence_criterion")
        _non_negative(self, "min_constraint_ratio", "max_num_threads")
        if not 0.0 < self.icp_weight <= 1.0:
            raise ValueError(f"PoseConfig.icp_weight: must be in (0, 1], got {self.icp_weight}")
        if self.max_range_m <= self.min_range_m:
            raise ValueError("PoseConfig.max_range_m: must be larger than min_range_m")


@dataclass(frozen=True)
class TSDFConfig:
    """Open3D tensor VoxelBlockGrid TSDF on the CPU."""

    #: Voxel edge (metres), 0.02–0.05 in practice.
    voxel_size_m: float = 0.05
    #: Voxels per block edge.
    block_resolution: int = 8
    #: Preallocated hash-map capacity in blocks (memory ≈ block_count × block_resolution³ × 8 B);
    #: a full map rehashes (a latency and memory spike), so size it for the largest house.
    block_count: int = 20000
    #: Truncation distance = this × voxel_size_m.
    trunc_voxel_multiplier: float = 4.0
    #: Depth beyond this is not integrated (metres).
    max_depth_m: float = 4.0
    #: Surface extraction keeps voxels whose integration weight exceeds this (frames seen).
    weight_threshold: float = 0.5

    def __post_init__(self):
        _positive(self, "voxel_size_m", "block_resolution", "block_count")
        _positive(self, "trunc_voxel_multiplier", "max_depth_m")
        _non_negative(self, "weight_threshold")
        if not 0.005 <= self.voxel_size_m <= 0.2:
            raise ValueError(
                f"TSDFConfig.voxel_size_m: expected 0.005–0.2 m, got {self.voxel_size_m}"
            )


@dataclass(frozen=True)
class ObjectMapConfig:
    """Instance-labelled surface voxels with the best observation of each (evaluation.md OQ)."""

    voxel_size_m: float = 0.02
    #: Observations count only within the valid sensing range (metres, Euclidean).
    min_range_m: float = 0.1
    max_range_m: float = 3.0
    #: q(v) = exp(−ψ²/(η²ψ_t)) · exp(−(d − d_best)²/(η² d_max)) (evaluation.md).
    best_distance_m: float = 1.5
    max_distance_m: float = 3.0
    eta: float = 1.0
    psi_t_rad: float = math.pi / 4

    def __post_init__(self):
        _positive(self, "voxel_size_m", "max_range_m", "best_distance_m", "max_distance_m")
        _positive(self, "eta", "psi_t_rad")
        _non_negative(self, "min_range_m")
        if self.max_range_m <= self.min_range_m:
            raise ValueError("ObjectMapConfig.max_range_m: must be larger than min_range_m")


#: The reference's semantic categories (reference-facts §1.2) minus stairs (single floor),
#: plus toilet; "others" is appended as the last semantic channel.
DEFAULT_CATEGORIES = (
    "chair",
    "table",
    "cabinet",
    "sofa",
    "bed",
    "sink",
    "bathtub",
    "counter",
    "toilet",
)
#: Categories that are building structure, not objects: no semantic or quality channel.
DEFAULT_STRUCTURAL = ("wall", "floor", "ceiling", "door", "window")

#: The policy observation's side in cells (global view and egocentric crop), fixed for a
#: learned policy whatever the map size.
OBSERVATION_CELLS = 80
#: The default (smallest) map side and the step of larger ones (metres): at 5 cm cells and
#: crop_pool 3 a map is a whole number of 12 m crops (240 cells), so that
#: global_pool = map_cells / OBSERVATION_CELLS is a whole multiple of crop_pool.
MIN_MAP_SIZE_M = 36.0
MAP_SIZE_STEP_M = 12.0


def map_size_for_extent(max_abs_offset_m: float, margin_m: float = 1.0) -> float:
    """Smallest map side (metres; a multiple of 12 m, at least 36 m) whose half covers
    ``max_abs_offset_m + margin_m``: the farthest point of the house from the start along x or
    y (the map is centred on the start), plus a margin."""
    for name, v in (("max_abs_offset_m", max_abs_offset_m), ("margin_m", margin_m)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise ValueError(f"map_size_for_extent: {name} must be finite and ≥ 0, got {v!r}")
    steps = math.ceil(round(2.0 * (max_abs_offset_m + margin_m) / MAP_SIZE_STEP_M, 9))
    return max(MIN_MAP_SIZE_M, steps * MAP_SIZE_STEP_M)


@dataclass(frozen=True)
class QualityMapConfig:
    """The 2D quality map (reference-facts §1) and the policy observation built from it."""

    #: Square map side (metres), centred on the start position, axis-aligned with the map frame.
    map_size_m: float = 36.0
    cell_size_m: float = 0.05
    #: Depth along the optical axis kept for the map (reference NEAR/FAR, metres). Applied
    #: where depth is known (the frame-cloud producer, :func:`project_depth`).
    min_depth_m: float = 0.1
    max_depth_m: float = 3.0
    #: Height band above the floor for the quality and semantic channels (metres), and the
    #: bottom of the obstacle band. The reference's CUDA path uses the camera height as the top.
    min_height_m: float = 0.2
    max_height_m: float = 1.25
    #: Top of the obstacle band (obstacle channel, occupancy grid): the robot's height (the
    #: simulated base collides with every box whose bottom is below RobotConfig.height_m =
    #: 1.3 m) plus a margin, so an overhang between the camera and the top of the robot (a
    #: lamp shade at 1.28 m) is an obstacle. The level camera at 1.25 m sees up to 1.25 + r at
    #: horizontal distance r, so 1.35 m is in view from 0.1 m on.
    obstacle_max_height_m: float = 1.35
    #: q = (d_max − |d − d_best|)/d_max with d_max = max(max_depth − d_best, d_best).
    best_distance_m: float = 1.5
    num_direction_bins: int = 8
    #: 0 = continuous q (paper eq. 1); 5 = the reference code's quantisation ceil(5q)/5.
    quality_levels: int = 0
    categories: tuple[str, ...] = DEFAULT_CATEGORIES
    structural_categories: tuple[str, ...] = DEFAULT_STRUCTURAL
    #: The trajectory channel decays linearly to 0 over this many primitive steps (reference:
    #: TRAJECTORY_LENGTH = 200 of its steps, each a 0.5 m move or a 20° turn).
    trajectory_length_steps: float = 200.0
    #: One primitive step of the trajectory clock: this much travel of the scanner ...
    trajectory_step_m: float = 0.5
    #: ... or this much turn (needs the scanner's yaw in :meth:`QualityMap.update`). With
    #: ``trajectory_step_m`` = 0 every update is one step instead (the clock of camera frames).
    trajectory_step_rad: float = math.radians(20.0)
    #: Obstacle normalisation min(1, (count/threshold)²) (reference OBSTACLE_THRESHOLD).
    obstacle_count_threshold: float = 10.0
    #: Occupancy grid: a cell with at least this many band points (in any frame) is occupied.
    occupied_min_count: int = 2
    #: Occupancy clearing (not the obstacle channel, which stays max-accumulated for the
    #: policies): a frame *clears* a cell when it sees the floor there (a return below
    #: ``clear_floor_max_height_m``) and no point of the obstacle band; a frame *hits* it with
    #: ≥ ``occupied_min_count`` band points. An obstacle cell is freed once it was cleared in
    #: ≥ ``clear_min_frames`` frames and in more than ``clear_ratio`` × as many frames as it was
    #: hit: a wall thickened by a few misaligned or noisy frames opens again when later frames
    #: see the floor in front of it, while a table (its top seen whenever the floor under it is)
    #: stays. ``clear_min_frames`` = 0 turns clearing off (every cell ever hit stays occupied).
    clear_floor_max_height_m: float = 0.1
    clear_min_frames: int = 3
    clear_ratio: float = 2.0
    #: Policy observation: egocentric crop of the map max-pooled by ``crop_pool`` and the whole
    #: map max-pooled by ``global_pool``; both must give ``map_cells / global_pool`` cells.
    crop_pool: int = 3
    global_pool: int = 9

    def __post_init__(self):
        _positive(self, "map_size_m", "cell_size_m", "max_depth_m", "best_distance_m")
        _positive(self, "num_direction_bins", "trajectory_length_steps", "trajectory_step_rad")
        _non_negative(self, "trajectory_step_m")
        _positive(self, "obstacle_count_threshold", "occupied_min_count")
        _positive(self, "crop_pool", "global_pool")
        _non_negative(self, "clear_min_frames", "clear_ratio")
        if not (math.isfinite(self.clear_floor_max_height_m)
                and self.clear_floor_max_height_m <= self.min_height_m):  # fmt: skip
            raise ValueError(
                "QualityMapConfig.clear_floor_max_height_m: must be finite and at most "
                f"min_height_m (the obstacle band), got {self.clear_floor_max_height_m!r}"
            )
        _non_negative(self, "min_depth_m", "min_height_m", "quality_levels")
        if self.max_height_m <= self.min_height_m:
            raise ValueError("QualityMapConfig.max_height_m: must be larger than min_height_m")
        if not (
            isinstance(self.obstacle_max_height_m, int | float)
            and math.isfinite(self.obstacle_max_height_m)
            and self.obstacle_max_height_m > self.min_height_m
        ):
            raise ValueError(
                "QualityMapConfig.obstacle_max_height_m: must be finite and larger than "
                f"min_height_m, got {self.obstacle_max_height_m!r}"
            )
        if self.max_depth_m <= self.min_depth_m:
            raise ValueError("QualityMapConfig.max_depth_m: must be larger than min_depth_m")
        cells = self.map_cells
        if abs(cells * self.cell_size_m - self.map_size_m) > 1e-6:
            raise ValueError(
                "QualityMapConfig.map_size_m: must be a whole number of cells "
                f"({self.map_size_m} / {self.cell_size_m})"
            )
        if cells % self.global_pool:
            raise ValueError(
                f"QualityMapConfig.global_pool: {self.global_pool} does not divide {cells} cells"
            )
        if cells % self.crop_pool:
            raise ValueError(
                f"QualityMapConfig.crop_pool: {self.crop_pool} does not divide {cells} cells"
            )
        if len(set(self.categories)) != len(self.categories) or "others" in self.categories:
            raise ValueError("QualityMapConfig.categories: duplicates, or 'others' listed")

    @property
    def map_cells(self) -> int:
        return int(round(self.map_size_m / self.cell_size_m))

    @property
    def max_quality_distance_m(self) -> float:
        """d_max of the quality score (reference: max(far − best, best) = 1.5 m)."""
        return max(self.max_depth_m - self.best_distance_m, self.best_distance_m)

    @property
    def observation_cells(self) -> int:
        return self.map_cells // self.global_pool

    def sized(self, map_size_m: float) -> QualityMapConfig:
        """This config with side ``map_size_m`` and the matching ``global_pool`` (map_cells /
        :data:`OBSERVATION_CELLS`), so the observation stays 80 × 80 (``crop_pool`` × 80 cells
        per crop). ``QualityMapConfig().sized(map_size_for_extent(offset))``. ValueError unless
        the map is a whole number of crops (12 m multiples at the default cell and crop_pool).
        """
        step = OBSERVATION_CELLS * self.crop_pool
        ok = isinstance(map_size_m, int | float) and math.isfinite(map_size_m)
        cells = round(map_size_m / self.cell_size_m) if ok else 0
        if cells <= 0 or abs(cells * self.cell_size_m - map_size_m) > 1e-6 or cells % step:
            raise ValueError(
                f"QualityMapConfig.sized: map_size_m must be a positive multiple of "
                f"{step * self.cell_size_m:g} m (crop_pool {self.crop_pool} × "
                f"{OBSERVATION_CELLS} cells of {self.cell_size_m} m), got {map_size_m!r}"
            )
        return replace(self, map_size_m=float(map_size_m), global_pool=cells // OBSERVATION_CELLS)


@dataclass(frozen=True)
class SlamFusionConfig:
    """The slam_fusion node: topics, frames and rates around the cores above."""

    depth_topic: str = "/camera/depth/image_raw"
    camera_info_topic: str = "/camera/depth/camera_info"
    instances_topic: str = "/camera/instances/image_raw"
    categories_topic: str = "/camera/instances/categories"
    odom_topic: str = "/odom"
    #: Used in mode "external": nav_msgs/Odometry in the map frame (GT or robot localisation).
    external_pose_topic: str = "/sim/ground_truth/odom"
    pose_topic: str = "/scanbot/pose"
    frame_cloud_topic: str = "/scanbot/frame_cloud"
    map_cloud_topic: str = "/scanbot/map_cloud"
    #: The instance object map (voxel centres x, y, z, ``instance``, best ``quality``), latched,
    #: published with the map cloud: the local policy's input.
    object_map_topic: str = "/scanbot/object_map"
    save_service: str = "/scanbot/save"
    map_frame: str = "map"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    #: REP-105: publish map→odom on /tf with every estimated pose (the estimate composed with
    #: the inverse of the odometry of the same stamp, from ``odom_topic`` in every pose mode)
    publish_tf: bool = True
    #: Camera pose in base_link: translation (metres) and roll/pitch/yaw (radians) of the
    #: REP-103 optical frame (x right, y down, z forward). Default: 1.25 m up, looking along +x.
    camera_xyz_m: tuple[float, float, float] = (0.0, 0.0, 1.25)
    camera_rpy_rad: tuple[float, float, float] = (-math.pi / 2, 0.0, -math.pi / 2)
    #: Map-frame pose (x m, y m, yaw rad) of the odometry frame's origin, applied to incoming
    #: odometry in the odometry modes: where a robot with a known start pose (a prior map; in
    #: simulation the scene's start) began, so the estimate and the ground truth share a frame.
    #: (0, 0, 0): the map frame is the odometry frame at the first frame.
    odom_origin_xyyaw: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: Odometry older than this relative to a depth frame is not used to place it (seconds).
    max_odom_age_s: float = 0.2
    #: An instance image is paired with the depth frame of the same stamp within this (seconds).
    instance_sync_tol_s: float = 0.02
    #: Use every n-th pixel (rows and columns, from n // 2) of the depth and instance images,
    #: the camera_info scaled to match: 1 = all; 5 turns the Fetch head camera's 640 × 480
    #: into 128 × 96, the resolution the pipeline was built and timed at.
    depth_decimation: int = 1
    #: /scanbot/map_cloud (the TSDF surface) this often when changed, and when the mission
    #: saves. Extracting it took 2.0 s after a 40 m scan of the default small house (one
    #: measurement, 3 cm voxels, a loaded machine), during which the node fuses no frame and the simulator's lockstep
    #: waits; at 5 s a scan makes ~60 of them (docs/perception.md).
    map_cloud_period_s: float = 15.0
    #: /scanbot/object_map (the object voxels, what the local policy reads; ~50 ms) this often
    #: when changed, and when the mission saves.
    object_map_period_s: float = 5.0
    diagnostics_period_s: float = 1.0
    #: Voxel size for the published frame cloud (metres; 0 = no down-sampling).
    frame_cloud_voxel_m: float = 0.0
    output_dir: str = "runs/perception"
    #: Write the TSDF, object map, pose and trajectory to ``<output_dir>/checkpoint/`` this
    #: often (wall seconds, only when a frame was fused since; 0 = never).
    checkpoint_period_s: float = 10.0
    #: At most this share of the wall time goes to checkpoints: one that took t s is followed
    #: by the next no sooner than t / share s later (0 = every period regardless of cost).
    checkpoint_max_share: float = 0.05
    #: Start from that checkpoint (the launcher sets it when it respawns the node; a fresh
    #: start never picks up an old run's map).
    restore_checkpoint: bool = False

    def __post_init__(self):
        periods = ("map_cloud_period_s", "object_map_period_s", "diagnostics_period_s")
        _positive(self, "max_odom_age_s", *periods)
        if not (math.isfinite(self.checkpoint_period_s) and self.checkpoint_period_s >= 0):
            raise ValueError(f"checkpoint_period_s: must be finite and ≥ 0, got "
                             f"{self.checkpoint_period_s}")  # fmt: skip
        _share(self)
        _non_negative(self, "instance_sync_tol_s", "frame_cloud_voxel_m")
        if not (isinstance(self.depth_decimation, int) and self.depth_decimation >= 1):
            raise ValueError(f"depth_decimation: an integer ≥ 1, got {self.depth_decimation!r}")
        if len(self.camera_xyz_m) != 3 or len(self.camera_rpy_rad) != 3:
            raise ValueError("SlamFusionConfig.camera_xyz_m/camera_rpy_rad: 3 numbers each")
        o = self.odom_origin_xyyaw
        if len(o) != 3 or not all(isinstance(v, int | float) and math.isfinite(v) for v in o):
            raise ValueError(f"SlamFusionConfig.odom_origin_xyyaw: 3 finite numbers, got {o}")


@dataclass(frozen=True)
class QualityMapNodeConfig:
    frame_cloud_topic: str = "/scanbot/frame_cloud"
    pose_topic: str = "/scanbot/pose"
    categories_topic: str = "/camera/instances/categories"
    quality_map_topic: str = "/scanbot/quality_map"
    occupancy_topic: str = "/scanbot/occupancy"
    #: The quality map (C×H×W, ~11 MB on the default 36 m map) is published, stamped with the
    #: newest fused cloud, once that stamp is this far past its last publication's.
    publish_period_s: float = 0.5
    #: The same for the occupancy grid (0.5 MB); 0 = after every fused cloud, which is what the
    #: navigator wants and what the simulator's lockstep waits for.
    occupancy_period_s: float = 0.0
    diagnostics_period_s: float = 1.0
    #: A frame cloud is placed with the latest pose no older than this (seconds).
    max_pose_age_s: float = 0.2
    #: Write the map to ``<output_dir>/checkpoint/quality_map.npz`` this often (wall seconds,
    #: atomically, only when it changed; 0 = never).
    checkpoint_period_s: float = 10.0
    #: At most this share of the wall time goes to checkpoints (as slam_fusion's).
    checkpoint_max_share: float = 0.05
    #: Start from that checkpoint (the launcher sets it when it respawns the node, so a
    #: restarted node keeps its map; a fresh start never picks up an old run's map).
    restore_checkpoint: bool = False

    def __post_init__(self):
        _positive(self, "diagnostics_period_s", "max_pose_age_s")
        for name in ("publish_period_s", "occupancy_period_s", "checkpoint_period_s"):
            p = getattr(self, name)
            if not (isinstance(p, int | float) and math.isfinite(p) and p >= 0):
                raise ValueError(f"{name}: must be finite and ≥ 0, got {p}")
        _share(self)
