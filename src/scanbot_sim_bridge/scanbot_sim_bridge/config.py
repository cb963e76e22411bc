"""Parameters of the simulated world and of the sim_bridge node (ROS parameter names = fields).

Defaults follow the paper's agent (128×128 depth, 90° HFOV, camera 1.25 m) on a Fetch-like base
(footprint radius 0.3 m, 1.0 m/s, 1.5 rad/s). Noise is off unless configured; the evaluation's
named sensor models (camera range + noise) come from :func:`sensor_preset`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from scanbot_common.core.camera import CameraIntrinsics

#: Rotation base_link → optical frame: optical x = −base y, y = −base z, z = base x.
R_BASE_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _check(cond: bool, msg: str):
    if not cond:
        raise ValueError(msg)


def _pos(name: str, v: float):
    _check(
        isinstance(v, int | float) and math.isfinite(v) and v > 0, f"{name}: must be > 0, got {v}"
    )


def _nonneg(name: str, v: float):
    _check(
        isinstance(v, int | float) and math.isfinite(v) and v >= 0, f"{name}: must be ≥ 0, got {v}"
    )


@dataclass(frozen=True)
class CameraConfig:
    """Head depth camera (pinhole, square pixels, principal point at the centre)."""

    width_px: int = 128
    height_px: int = 128
    #: horizontal field of view; the vertical one follows from the aspect ratio
    hfov_deg: float = 90.0
    #: optical centre above the floor
    height_m: float = 1.25
    #: downward pitch of the optical axis (0 = level; level cameras use the fast column kernel)
    tilt_deg: float = 0.0
    #: forward offset of the optical centre from the base centre
    x_offset_m: float = 0.0
    #: depth outside [min, max] is NaN (REP-118 invalid)
    min_range_m: float = 0.1
    max_range_m: float = 10.0

    def __post_init__(self):
        for n in ("width_px", "height_px"):
            v = getattr(self, n)
            _check(
                isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 4096,
                f"{n}: must be an integer in 1..4096, got {v}",
            )
        _check(0.0 < self.hfov_deg < 170.0, f"hfov_deg: must be in (0, 170), got {self.hfov_deg}")
        _pos("height_m", self.height_m)
        _check(
            -89.0 <= self.tilt_deg <= 89.0, f"tilt_deg: must be in [-89, 89], got {self.tilt_deg}"
        )
        _check(math.isfinite(self.x_offset_m), f"x_offset_m: not finite: {self.x_offset_m}")
        _nonneg("min_range_m", self.min_range_m)
        _check(
            math.isfinite(self.max_range_m) and self.max_range_m > self.min_range_m,
            f"max_range_m: must be finite and > min_range_m, got {self.max_range_m}",
        )

    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics.from_fov(self.width_px, self.height_px, self.hfov_deg)

    def T_base_camera(self) -> np.ndarray:
        """4×4 pose of the optical frame in base_link (pitch ``tilt_deg`` down)."""
        a = math.radians(self.tilt_deg)
        # rotation about base +y by +a tips the x axis down (REP-103)
        Ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
        T = np.eye(4)
        T[:3, :3] = Ry @ R_BASE_OPTICAL
        T[:3, 3] = [self.x_offset_m, 0.0, self.height_m]
        return T


@dataclass(frozen=True)
class RobotConfig:
    """Fetch-like differential-drive base: a disc footprint that collides with every box below
    ``height_m``."""

    radius_m: float = 0.3
    height_m: float = 1.3
    max_linear_mps: float = 1.0
    max_angular_radps: float = 1.5
    #: fixed integration rate of the base
    sim_rate_hz: float = 50.0
    #: longest straight move between collision checks (≪ wall thickness 0.1 m)
    max_substep_m: float = 0.02

    def __post_init__(self):
        for n in ("radius_m", "height_m", "max_linear_mps", "max_angular_radps", "sim_rate_hz"):
            _pos(n, getattr(self, n))
        _check(
            0 < self.max_substep_m <= 0.05,
            f"max_substep_m: must be in (0, 0.05], got {self.max_substep_m}",
        )

    @property
    def dt_s(self) -> float:
        return 1.0 / self.sim_rate_hz


@dataclass(frozen=True)
class NoiseConfig:
    """Seeded sensor and odometry noise; the defaults switch every effect off.

    Depth (applied in :func:`scanbot_sim_bridge.core.world.apply_depth_noise`, in this order):
    missing returns decided on the ideal depth image (random, grazing incidence, depth edges),
    axial Gaussian noise on the surviving pixels, then the camera's range clip. Odometry (in
    :meth:`SimWorld.step`): each base-frame increment is scaled by the systematic biases and
    by per-step random relative errors, plus a constant yaw drift. Named settings:
    :func:`sensor_preset`.
    """

    seed: int = 0
    #: axial depth noise σ(z) = depth_sigma_base_m + depth_sigma_quadratic_per_m·(z − offset)²
    #: (metres, z = ideal depth along the optical axis); offset 0 gives the plain a + b·z² form
    depth_sigma_base_m: float = 0.0
    depth_sigma_quadratic_per_m: float = 0.0
    #: the z₀ of σ(z) = a + b·(z − z₀)² (Nguyen et al. 2012: 0.4 m)
    depth_sigma_offset_m: float = 0.0
    #: share of valid pixels set to NaN at random
    depth_dropout: float = 0.0
    #: grazing-angle missing returns: the probability ramps linearly from 0 at the start angle
    #: to 1 at the full angle of incidence (between viewing ray and surface normal, 0° =
    #: head-on); 90 / 90 = off
    grazing_dropout_start_deg: float = 90.0
    grazing_dropout_full_deg: float = 90.0
    #: depth-edge missing returns: a pixel whose depth differs from a valid 4-neighbour by more
    #: than edge_dropout_m · z / 1 m (z = the nearer of the two; i.e. a share of the depth,
    #: 0.1 = 10 %: 0.1 m at 1 m, 0.3 m at 3 m) is dropped with probability edge_dropout_prob,
    #: on both sides of the jump; 0 = off. Relative, so slanted floors and walls at range are
    #: not mistaken for edges.
    edge_dropout_m: float = 0.0
    edge_dropout_prob: float = 1.0
    #: wheel odometry: σ of the relative error of each distance / rotation increment
    odom_linear_sigma: float = 0.0
    odom_angular_sigma: float = 0.0
    #: constant gyro-free yaw drift of the wheel odometry (rad/s)
    odom_yaw_drift_radps: float = 0.0
    #: systematic relative scale error of the odometry's distance (0.01 = reports 1 % too far)
    odom_linear_bias: float = 0.0
    #: systematic relative scale error of the odometry's rotation (0.02 = 2 %: 7.2° per turn)
    odom_turn_bias: float = 0.0
    #: wheel-slip bursts (a Poisson process, bursts per second of sim time; 0 = off): for
    #: slip_duration_s the base moves only slip_factor of what the wheels turn, while the
    #: odometry reports the full wheel motion (a wet floor, a rug edge)
    slip_rate_hz: float = 0.0
    slip_duration_s: float = 1.0
    slip_factor: float = 0.3
    #: camera freezes (Poisson, per second of sim time; 0 = off): for freeze_duration_s the
    #: camera delivers no frame at all (a stalled driver or USB link)
    freeze_rate_hz: float = 0.0
    freeze_duration_s: float = 5.0

    def __post_init__(self):
        _check(
            isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0,
            f"seed: must be an integer ≥ 0, got {self.seed}",
        )
        for n in (
            "depth_sigma_base_m",
            "depth_sigma_quadratic_per_m",
            "depth_sigma_offset_m",
            "edge_dropout_m",
            "odom_linear_sigma",
            "odom_angular_sigma",
        ):
            _nonneg(n, getattr(self, n))
        _check(
            isinstance(self.depth_dropout, int | float) and 0.0 <= self.depth_dropout < 1.0,
            f"depth_dropout: must be in [0, 1), got {self.depth_dropout}",
        )
        for n in ("grazing_dropout_start_deg", "grazing_dropout_full_deg"):
            v = getattr(self, n)
            _check(
                isinstance(v, int | float) and 0.0 <= v <= 90.0,
                f"{n}: must be an angle in [0, 90] degrees, got {v}",
            )
        _check(
            self.grazing_dropout_start_deg <= self.grazing_dropout_full_deg,
            "grazing_dropout_full_deg: must be ≥ grazing_dropout_start_deg "
            f"({self.grazing_dropout_start_deg}), got {self.grazing_dropout_full_deg}",
        )
        _check(
            isinstance(self.edge_dropout_prob, int | float) and 0.0 <= self.edge_dropout_prob <= 1,
            f"edge_dropout_prob: must be in [0, 1], got {self.edge_dropout_prob}",
        )
        _check(
            isinstance(self.odom_yaw_drift_radps, int | float)
            and math.isfinite(self.odom_yaw_drift_radps),
            f"odom_yaw_drift_radps: not finite: {self.odom_yaw_drift_radps}",
        )
        for n in ("slip_rate_hz", "freeze_rate_hz", "slip_duration_s", "freeze_duration_s"):
            v = getattr(self, n)
            _check(isinstance(v, int | float) and math.isfinite(v) and v >= 0,
                   f"{n}: must be finite and ≥ 0, got {v}")  # fmt: skip
        _check(isinstance(self.slip_factor, int | float) and 0.0 < self.slip_factor <= 1.0,
               f"slip_factor: must be in (0, 1], got {self.slip_factor}")  # fmt: skip
        for n in ("odom_linear_bias", "odom_turn_bias"):
            v = getattr(self, n)
            _check(
                isinstance(v, int | float) and math.isfinite(v) and -1.0 < v < 1.0,
                f"{n}: must be a relative scale error in (-1, 1), got {v}",
            )

    @property
    def axial_noise(self) -> bool:
        return bool(self.depth_sigma_base_m or self.depth_sigma_quadratic_per_m)

    @property
    def grazing_dropout(self) -> bool:
        return self.grazing_dropout_start_deg < 90.0

    @property
    def edge_dropout(self) -> bool:
        return bool(self.edge_dropout_m and self.edge_dropout_prob)

    @property
    def depth_enabled(self) -> bool:
        """Whether any depth effect is on (else frames are the ideal ones, bit for bit)."""
        return (
            self.axial_noise or bool(self.depth_dropout) or self.grazing_dropout
            or self.edge_dropout
        )  # fmt: skip

    @property
    def odom_enabled(self) -> bool:
        return any(
            getattr(self, n)
            for n in (
                "odom_linear_sigma",
                "odom_angular_sigma",
                "odom_yaw_drift_radps",
                "odom_linear_bias",
                "odom_turn_bias",
            )
        )

    @property
    def enabled(self) -> bool:
        return self.depth_enabled or self.odom_enabled


#: Names accepted by :func:`sensor_preset`.
SENSOR_NAMES = ("realistic", "ideal")


def sensor_preset(name: str, seed: int = 0) -> tuple[CameraConfig, NoiseConfig]:
    """The evaluation's named sensor models: (camera, noise) for ``name`` in SENSOR_NAMES.

    ``'ideal'``: today's default camera (0.1–10 m) and no noise at all (bit-identical to
    ``WorldConfig()``).

    ``'realistic'`` (the evaluation's default; ../shared/design/evaluation.md, "Sensor
    realism"): the Fetch's structured-light head camera (PrimeSense/Kinect-class) on wheel
    odometry. Camera: the default 128×128 90° geometry with range 0.35–4 m. Depth:

    - axial noise σ(z) = 0.0012 + 0.0019·(z − 0.4)² m (Nguyen, Izadi, Lovell 2012, "Modeling
      Kinect sensor noise for improved 3D reconstruction and tracking", the model for
      10°–60° incidence): 1.9 mm at 1 m, 14.0 mm at 3 m, 25.8 mm at 4 m. Their extra
      angle-dependent term is left out; what happens near grazing incidence is the next item;
    - grazing-angle missing returns: probability 0 at 70° incidence rising linearly to 1 at
      85° (same paper: noise grows quickly beyond ~70° and returns vanish towards 90°);
    - depth-edge missing returns: pixels next to a depth jump > 10 % of the depth (the
      perception's own edge test) are dropped with probability 0.5. The projector's shadow
      behind a depth edge, for the 7.5 cm projector–camera baseline, subtends
      b·(1/z_near − 1/z_far) rad: 0.4 px of this 64 px focal length (2 m before 2.4 m) to
      3 px (1 m before 3 m); dropping each side of the jump with p = 0.5 loses about one
      pixel per edge;
    - no random dropout.

    Odometry (per 50 Hz step): random relative σ 2 % of distance, 5 % of rotation and a
    0.002 rad/s yaw drift (SLAM_NOISE of scanbot_bringup's episode runner), plus a systematic
    +1 % distance and +2 % rotation scale error (7.2° per full turn): "a few % of distance and
    a few degrees per turn".

    ``seed`` seeds the noise. Unknown names raise ValueError listing SENSOR_NAMES.
    """
    if name == "ideal":
        return CameraConfig(), NoiseConfig(seed=seed)
    if name == "realistic":
        camera = CameraConfig(min_range_m=0.35, max_range_m=4.0)
        noise = NoiseConfig(
            seed=seed,
            depth_sigma_base_m=0.0012,
            depth_sigma_quadratic_per_m=0.0019,
            depth_sigma_offset_m=0.4,
            grazing_dropout_start_deg=70.0,
            grazing_dropout_full_deg=85.0,
            edge_dropout_m=0.1,
            edge_dropout_prob=0.5,
            odom_linear_sigma=0.02,
            odom_angular_sigma=0.05,
            odom_yaw_drift_radps=0.002,
            odom_linear_bias=0.01,
            odom_turn_bias=0.02,
        )
        return camera, noise
    raise ValueError(f"sensor: unknown name {name!r}; expected one of {', '.join(SENSOR_NAMES)}")


@dataclass(frozen=True)
class WorldConfig:
    camera: CameraConfig = field(default_factory=CameraConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    #: 'raycast' (numba, exact boxes) or 'pybullet' (tiny renderer)
    renderer: str = "raycast"

    def __post_init__(self):
        _check(
            self.renderer in ("raycast", "pybullet"),
            f"renderer: 'raycast' or 'pybullet', got {self.renderer!r}",
        )


def with_sensor(world: WorldConfig, name: str, seed: int = 0) -> WorldConfig:
    """``world`` with the named sensor model (:func:`sensor_preset`) applied: its camera's depth
    range and its noise (seeded by ``seed``); the rest of ``world`` is kept."""
    cam, noise = sensor_preset(name, seed=seed)
    camera = replace(world.camera, min_range_m=cam.min_range_m, max_range_m=cam.max_range_m)
    return replace(world, camera=camera, noise=noise)


@dataclass(frozen=True)
class SimBridgeConfig:
    """The sim_bridge node: scene choice, rates, frames, QoS names, plus the world sections
    (flattened into ROS parameters ``camera.width_px``, ``robot.radius_m``, ``noise.seed``)."""

    #: scene: a JSON file (takes precedence) or a generated (split, seed)
    scene_file: str = ""
    split: str = "small"
    seed: int = 0
    #: sim seconds per wall second (1.0 = real time)
    real_time_factor: float = 1.0
    camera_rate_hz: float = 10.0
    odom_rate_hz: float = 50.0
    diagnostics_rate_hz: float = 1.0
    #: stop the base if no command arrives for this long (sim time)
    cmd_timeout_s: float = 0.5
    #: subscribe geometry_msgs/TwistStamped instead of Twist (frame must be base_frame or empty)
    cmd_vel_stamped: bool = False
    map_frame: str = "map"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    camera_frame: str = "camera_depth_optical_frame"
    #: depth image encoding: "16UC1" millimetres (what a structured-light camera such as the
    #: Fetch's Primesense produces; half the bytes of 32FC1 and it compresses in a bag) or
    #: "32FC1" metres (REP-118 both; the perception reads either)
    depth_encoding: str = "16UC1"
    #: REP-105 transforms: /tf odom→base_link with every odometry message, /tf_static
    #: base_link→camera (latched) at start
    publish_tf: bool = True
    sensor_qos: str = "sensor"
    latched_qos: str = "latched"
    command_qos: str = "command"
    #: lockstep: after each camera frame, hold sim time until a message stamped at or after
    #: that frame arrives on this topic (the end of the perception chain, e.g.
    #: /scanbot/occupancy), so a slow or loaded machine slows the simulation instead of letting
    #: the robot drive on stale poses and maps. '' = free-running at real_time_factor.
    lockstep_topic: str = ""
    #: message type of lockstep_topic (any type with a std_msgs/Header ``header``)
    lockstep_type: str = "nav_msgs/msg/OccupancyGrid"
    #: wall seconds to wait for the lockstep acknowledgement of one frame before going on
    #: (logged; a frame the chain dropped must not stall the simulation). 2 s was too short:
    #: a frame behind slam_fusion's map-cloud export waited longer under load, and every
    #: timeout lets the robot drive on a map the frame is not in (docs/sim.md).
    lockstep_timeout_s: float = 5.0
    #: a clock fault for robustness runs: once sim time reaches clock_jump_at_s (> 0), /clock
    #: and every stamp jump by clock_jump_s (< 0: back in time) — once per world (a reset
    #: re-arms it). 0 = never.
    clock_jump_at_s: float = 0.0
    clock_jump_s: float = 0.0
    world: WorldConfig = field(default_factory=WorldConfig)

    def __post_init__(self):
        if not self.scene_file:
            from scanbot_sim_bridge.core.scene import canonical_split

            canonical_split(self.split)
        _check(
            isinstance(self.seed, int) and self.seed >= 0,
            f"seed: must be an integer ≥ 0, got {self.seed}",
        )
        _check(
            isinstance(self.real_time_factor, int | float)
            and 0.01 <= self.real_time_factor <= 100.0,
            f"real_time_factor: must be in [0.01, 100], got {self.real_time_factor}",
        )
        for n in (
            "camera_rate_hz",
            "odom_rate_hz",
            "diagnostics_rate_hz",
            "cmd_timeout_s",
            "lockstep_timeout_s",
        ):
            _pos(n, getattr(self, n))
        _check(
            isinstance(self.clock_jump_at_s, int | float) and 0.0 <= self.clock_jump_at_s < 1e6,
            f"clock_jump_at_s: must be in [0, 1e6) s, got {self.clock_jump_at_s}",
        )
        _check(
            isinstance(self.clock_jump_s, int | float)
            and abs(self.clock_jump_s) < 1e6
            and (self.clock_jump_s >= 0.0 or -self.clock_jump_s < self.clock_jump_at_s),
            f"clock_jump_s: must be in (-clock_jump_at_s, 1e6) s (time cannot go below 0), "
            f"got {self.clock_jump_s}",
        )
        _check(
            isinstance(self.lockstep_type, str) and self.lockstep_type.count("/") == 2,
            f"lockstep_type: must be 'package/msg/Type', got {self.lockstep_type!r}",
        )
        _check(
            max(self.camera_rate_hz, self.odom_rate_hz, self.diagnostics_rate_hz)
            <= self.world.robot.sim_rate_hz,
            "camera_rate_hz, odom_rate_hz, diagnostics_rate_hz: must not exceed "
            f"robot.sim_rate_hz {self.world.robot.sim_rate_hz}",
        )
        _check(self.depth_encoding in ("16UC1", "32FC1"),
               f"depth_encoding: {self.depth_encoding!r} is not 16UC1 or 32FC1")  # fmt: skip
        for n in ("map_frame", "odom_frame", "base_frame", "camera_frame"):
            _check(
                isinstance(getattr(self, n), str) and getattr(self, n).strip() != "",
                f"{n}: must be a non-empty frame id",
            )

    # ------------------------------------------------------------------ flat parameter view
    def to_flat(self) -> dict:
        """{'split': ..., 'camera.width_px': ..., ...}: the node's ROS parameter names."""
        out = {k: v for k, v in asdict(self).items() if k != "world"}
        out["renderer"] = self.world.renderer
        for sec in ("camera", "robot", "noise"):
            for k, v in asdict(getattr(self.world, sec)).items():
                out[f"{sec}.{k}"] = v
        return out

    @classmethod
    def from_flat(cls, values: dict) -> SimBridgeConfig:
        """Inverse of :meth:`to_flat`; unknown keys raise ValueError."""
        top, secs = {}, {"camera": {}, "robot": {}, "noise": {}}
        renderer = WorldConfig().renderer
        names = {f.name for f in fields(cls)} - {"world"}
        for k, v in values.items():
            if k == "renderer":
                renderer = v
            elif "." in k and k.split(".", 1)[0] in secs:
                secs[k.split(".", 1)[0]][k.split(".", 1)[1]] = v
            elif k in names:
                top[k] = v
            else:
                raise ValueError(f"parameter {k!r}: unknown")
        try:
            world = WorldConfig(
                CameraConfig(**secs["camera"]),
                RobotConfig(**secs["robot"]),
                NoiseConfig(**secs["noise"]),
                renderer,
            )
        except TypeError as e:
            raise ValueError(f"parameters: {e}") from None
        return cls(**top, world=world)
