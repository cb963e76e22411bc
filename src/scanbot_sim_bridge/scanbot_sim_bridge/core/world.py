"""The simulated world without ROS: step the base with (v, ω), read odometry, render frames.

Usage (training, in-process runs, tests)::

    world = SimWorld(generate_scene("small", 0), WorldConfig())
    step = world.step(0.5, 0.2)          # one fixed sim step (robot.sim_rate_hz), limits applied
    step.T_map_base, step.T_odom_base    # ground truth and wheel odometry (noisy if configured)
    frame = world.render()               # Frame: depth (H, W) float32 m NaN invalid, ids int32
    RayCaster(scene).render(camera_poses(xy_yaw, camera), camera.intrinsics())  # batched views

Frames: ``map`` = scene frame; ``odom`` coincides with the start pose of the base at reset, so
``T_odom_base`` is the identity after :meth:`SimWorld.reset`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from scanbot_common.core.transforms import se2_to_matrix, wrap_angle
from scanbot_sim_bridge.config import CameraConfig, WorldConfig
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.raycast import RayCaster
from scanbot_sim_bridge.core.robot import DiffDriveBase, penetration_m
from scanbot_sim_bridge.core.scene import Scene


def publish_due(step: int, rate_hz: float, sim_rate_hz: float) -> bool:
    """Whether a stream at ``rate_hz`` publishes at sim step ``step`` (1, 2, …) of a world
    stepped at ``sim_rate_hz``: at the first step at or after each multiple of 1/rate, so the
    mean rate is exact even when the rate does not divide the sim rate (4 Hz at 50 Hz: every
    13, 12, 13, 12 … steps, not every 12 = 4.17 Hz)."""
    if step < 1:
        raise ValueError(f"step: must be ≥ 1, got {step}")
    if not (0 < rate_hz <= sim_rate_hz and math.isfinite(sim_rate_hz)):
        raise ValueError(f"rate_hz: need 0 < rate_hz ≤ sim_rate_hz, got {rate_hz}, {sim_rate_hz}")
    ratio = rate_hz / sim_rate_hz
    return math.floor(step * ratio + 1e-9) > math.floor((step - 1) * ratio + 1e-9)


def camera_poses(base_poses: np.ndarray, camera: CameraConfig) -> np.ndarray:
    """(N, 3) base poses (x, y, yaw) in map → (N, 4, 4) ``T_map_camera`` for the ray caster."""
    p = np.asarray(base_poses, dtype=np.float64).reshape(-1, 3)
    if not np.isfinite(p).all():
        raise ValueError("base_poses: contains NaN or inf")
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    T = np.zeros((len(p), 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, 0, 3], T[:, 1, 3] = p[:, 0], p[:, 1]
    return T @ camera.T_base_camera()


@dataclass(frozen=True)
class Command:
    """A validated, limited velocity command."""

    v_mps: float
    w_radps: float
    clamped: bool


def validate_command(v_mps, w_radps, max_linear_mps: float, max_angular_radps: float) -> Command:
    """Reject NaN/inf/non-numbers with ValueError; clamp to the limits (``clamped`` says so)."""
    for name, val in (("linear.x", v_mps), ("angular.z", w_radps)):
        if isinstance(val, bool) or not isinstance(val, int | float | np.floating | np.integer):
            raise ValueError(f"cmd_vel.{name}: expected a number, got {val!r}")
        if not math.isfinite(float(val)):
            raise ValueError(f"cmd_vel.{name}: not finite ({val}); command rejected")
    v = min(max(float(v_mps), -max_linear_mps), max_linear_mps)
    w = min(max(float(w_radps), -max_angular_radps), max_angular_radps)
    return Command(v, w, v != float(v_mps) or w != float(w_radps))


@dataclass(frozen=True)
class StepResult:
    time_s: float
    #: (4, 4) ground-truth pose of base_link in map
    T_map_base: np.ndarray
    #: (4, 4) wheel-odometry pose of base_link in odom
    T_odom_base: np.ndarray
    #: velocities achieved this step (after limits and collisions), m/s and rad/s
    v_mps: float
    w_radps: float
    collided: bool
    clamped: bool


@dataclass(frozen=True)
class Frame:
    time_s: float
    #: (H, W) float32 metres along the optical axis, NaN invalid
    depth_m: np.ndarray
    #: (H, W) int32 instance ids, 0 = none
    instance_ids: np.ndarray
    #: (4, 4) ground-truth optical-frame pose in map
    T_map_camera: np.ndarray


class SimWorld:
    """Scene + base + camera + noise, stepped at the fixed rate ``robot.sim_rate_hz``."""

    def __init__(self, scene: Scene, config: WorldConfig | None = None):
        self.config = config or WorldConfig()
        self.intrinsics = self.config.camera.intrinsics()
        self.T_base_camera = self.config.camera.T_base_camera()
        self._pybullet = None
        self.reset(scene)

    # ------------------------------------------------------------------ state
    def reset(self, scene: Scene | None = None, seed: int | None = None) -> None:
        """Back to the scene's start pose, time 0, odometry = identity; reseeds the noise."""
        if scene is not None:
            self.scene = scene
            rc = self.config.robot
            self.base = DiffDriveBase(
                gt.collision_rects(scene, rc.height_m), rc.radius_m, rc.max_substep_m
            )
            self.caster = RayCaster(scene)
            if self._pybullet is not None:
                self._pybullet.close()
                self._pybullet = None
        s = self.scene.start
        self.x, self.y, self.yaw = float(s.x_m), float(s.y_m), float(s.yaw_rad)
        self.ox, self.oy, self.oyaw = 0.0, 0.0, 0.0
        self.time_s = 0.0
        self.steps = 0
        self.collisions = 0
        self.rng = np.random.default_rng(self.config.noise.seed if seed is None else seed)
        # degraded-sensing events (NoiseConfig slip_* / freeze_*): the end of the current one
        self.slip_until_s = -1.0
        self.frozen_until_s = -1.0
        self.slips = 0
        self.freezes = 0
        self._last_render_s = 0.0

    def set_pose(
        self, x_m: float, y_m: float, yaw_rad: float, reset_odometry: bool = True
    ) -> None:
        """Teleport the base (e.g. a training episode's start). ValueError if the footprint
        would overlap an obstacle or the values are not finite; odometry restarts at identity."""
        if not all(math.isfinite(v) for v in (x_m, y_m, yaw_rad)):
            raise ValueError(f"set_pose: not finite: ({x_m}, {y_m}, {yaw_rad})")
        r = self.config.robot.radius_m
        if penetration_m(self.base.rects, x_m, y_m, r) > 0.0:
            raise ValueError(
                f"set_pose: a {r} m footprint at ({x_m:.3f}, {y_m:.3f}) hits an obstacle"
            )
        self.x, self.y, self.yaw = float(x_m), float(y_m), wrap_angle(float(yaw_rad))
        if reset_odometry:
            self.ox, self.oy, self.oyaw = 0.0, 0.0, 0.0

    @property
    def dt_s(self) -> float:
        return self.config.robot.dt_s

    @property
    def T_map_base(self) -> np.ndarray:
        return se2_to_matrix(self.x, self.y, self.yaw)

    @property
    def T_odom_base(self) -> np.ndarray:
        return se2_to_matrix(self.ox, self.oy, self.oyaw)

    @property
    def T_map_camera(self) -> np.ndarray:
        return self.T_map_base @ self.T_base_camera

    def penetration_m(self) -> float:
        """Current overlap depth of the footprint with any obstacle (0 = clear)."""
        return penetration_m(self.base.rects, self.x, self.y, self.config.robot.radius_m)

    # ------------------------------------------------------------------ stepping
    def step(self, v_mps: float, w_radps: float) -> StepResult:
        """One fixed step. ValueError (and no motion) for a NaN/inf command."""
        rc = self.config.robot
        cmd = validate_command(v_mps, w_radps, rc.max_linear_mps, rc.max_angular_radps)
        dt = rc.dt_s
        nz = self.config.noise
        slip = 1.0
        if nz.slip_rate_hz > 0:  # no draw when off: the other noise streams stay as they were
            if self.time_s >= self.slip_until_s and self.rng.random() < nz.slip_rate_hz * dt:
                self.slip_until_s = self.time_s + nz.slip_duration_s
                self.slips += 1
            if self.time_s < self.slip_until_s:
                slip = nz.slip_factor
        m = self.base.move(self.x, self.y, self.yaw, cmd.v_mps * slip, cmd.w_radps * slip, dt)
        # wheel odometry: the travelled increment in the base frame, with seeded noise
        dx_b = math.cos(self.yaw) * (m.x_m - self.x) + math.sin(self.yaw) * (m.y_m - self.y)
        dy_b = -math.sin(self.yaw) * (m.x_m - self.x) + math.cos(self.yaw) * (m.y_m - self.y)
        dth = m.turn_rad
        if slip < 1.0:  # the wheels turned for the full command: so says the odometry
            dx_b, dy_b, dth = dx_b / slip, dy_b / slip, dth / slip
        # systematic scale errors (wheel radius / track width), then random per-step errors
        if nz.odom_linear_bias:
            dx_b, dy_b = dx_b * (1.0 + nz.odom_linear_bias), dy_b * (1.0 + nz.odom_linear_bias)
        if nz.odom_turn_bias:
            dth = dth * (1.0 + nz.odom_turn_bias)
        if nz.odom_linear_sigma > 0:
            k = 1.0 + nz.odom_linear_sigma * self.rng.standard_normal()
            dx_b, dy_b = dx_b * k, dy_b * k
        if nz.odom_angular_sigma > 0:
            dth = dth * (1.0 + nz.odom_angular_sigma * self.rng.standard_normal())
        dth += nz.odom_yaw_drift_radps * dt
        c, s = math.cos(self.oyaw), math.sin(self.oyaw)
        self.ox += c * dx_b - s * dy_b
        self.oy += s * dx_b + c * dy_b
        self.oyaw = wrap_angle(self.oyaw + dth)
        self.x, self.y, self.yaw = m.x_m, m.y_m, m.yaw_rad
        self.time_s = (self.steps + 1) * dt
        self.steps += 1
        self.collisions += int(m.collided)
        v_act = math.copysign(m.distance_m, cmd.v_mps) / dt if cmd.v_mps else 0.0
        return StepResult(
            self.time_s, self.T_map_base, self.T_odom_base, v_act, m.turn_rad / dt, m.collided,
            cmd.clamped,
        )  # fmt: skip

    # ------------------------------------------------------------------ sensing
    def camera_frozen(self) -> bool:
        """Whether the camera delivers nothing now (a freeze of NoiseConfig freeze_*): decided
        at each call, for the sim time since the previous call."""
        nz = self.config.noise
        if nz.freeze_rate_hz <= 0:
            return False
        elapsed = self.time_s - self._last_render_s
        self._last_render_s = self.time_s
        if self.time_s >= self.frozen_until_s and self.rng.random() < nz.freeze_rate_hz * elapsed:
            self.frozen_until_s = self.time_s + nz.freeze_duration_s
            self.freezes += 1
        return self.time_s < self.frozen_until_s

    def render(self) -> Frame | None:
        """Depth and instance frame from the current pose, noise applied when configured; None
        while the camera is frozen (:meth:`camera_frozen`)."""
        if self.camera_frozen():
            return None
        cam = self.config.camera
        T = self.T_map_camera
        if self.config.renderer == "pybullet":
            depth, ids = self.pybullet().render(
                T, self.intrinsics, cam.min_range_m, cam.max_range_m
            )
        else:
            d, i = self.caster.render(T, self.intrinsics, cam.min_range_m, cam.max_range_m)
            depth, ids = d[0], i[0]
        depth, ids = apply_depth_noise(
            depth, ids, self.config.noise, self.rng, cam.max_range_m,
            min_range_m=cam.min_range_m, intrinsics=self.intrinsics,
        )  # fmt: skip
        return Frame(self.time_s, depth, ids, T)

    def pybullet(self):
        """The pybullet twin of this world (built on first use)."""
        if self._pybullet is None:
            from scanbot_sim_bridge.core.pybullet_world import PyBulletWorld

            self._pybullet = PyBulletWorld(self.scene, self.config.robot)
        self._pybullet.set_robot_pose(self.x, self.y, self.yaw)
        return self._pybullet

    def close(self) -> None:
        if self._pybullet is not None:
            self._pybullet.close()
            self._pybullet = None


def _smaller_steps(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, the one-sided differences along u and v (per pixel step) of smaller
    magnitude, so a pixel on a depth edge takes the slope of its own surface; NaN where
    neither neighbour along that axis is valid."""
    h, wd = w.shape
    pad = np.full((h + 2, wd + 2), np.nan, dtype=w.dtype)
    pad[1:-1, 1:-1] = w
    out = []
    with np.errstate(invalid="ignore"):
        for fwd, bwd in (
            (pad[1:-1, 2:] - w, w - pad[1:-1, :-2]),
            (pad[2:, 1:-1] - w, w - pad[:-2, 1:-1]),
        ):
            out.append(np.where((np.abs(bwd) < np.abs(fwd)) | np.isnan(fwd), bwd, fwd))
    return out[0], out[1]


@functools.lru_cache(maxsize=8)
def _pixel_rays(intrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(1, W) rx, (H, 1) ry of the rays (rx, ry, 1) and (H, W) 1/‖ray‖, float32."""
    rx = ((np.arange(intrinsics.width) - intrinsics.cx) / intrinsics.fx)[None, :]
    ry = ((np.arange(intrinsics.height) - intrinsics.cy) / intrinsics.fy)[:, None]
    inv_r = 1.0 / np.sqrt(rx * rx + ry * ry + 1.0)
    out = rx.astype(np.float32), ry.astype(np.float32), inv_r.astype(np.float32)
    for a in out:
        a.flags.writeable = False  # shared by every call (cached)
    return out


def _incidence_cos(depth: np.ndarray, intrinsics) -> np.ndarray:
    z = np.asarray(depth, dtype=np.float32)
    rx, ry, inv_r = _pixel_rays(intrinsics)
    if z.shape != inv_r.shape:
        raise ValueError(f"depth: shape {z.shape} does not match intrinsics {inv_r.shape}")
    with np.errstate(invalid="ignore", divide="ignore"):
        su, sv = _smaller_steps(1.0 / z)
        a = (-np.float32(intrinsics.fx) * z) * su
        b = (-np.float32(intrinsics.fy) * z) * sv
        c = a * rx + b * ry + np.float32(1.0)
        return inv_r / np.sqrt(a * a + b * b + c * c)


def incidence_angle_deg(depth: np.ndarray, intrinsics) -> np.ndarray:
    """(H, W) angle between each pixel's viewing ray and the surface normal (0° = head-on,
    90° = grazing), from the depth image by finite differences in the camera frame; NaN where
    the pixel or both neighbours along an image axis are invalid.

    With P = z·r, r = ((u − cx)/fx, (v − cy)/fy, 1), the normal ∂P/∂u × ∂P/∂v is
    ∝ (−a, −b, a·rx + b·ry + 1) with a = fx·z_u/z, b = fy·z_v/z, so
    cos α = 1 / (‖r‖ · ‖(a, b, a·rx + b·ry + 1)‖): no 3D arrays needed. The slopes come from
    1/z, which is affine in (u, v) on a plane, so one-sided differences are exact on planes
    (z_u/z = −z·∂(1/z)/∂u); of the two sides the one with the smaller step is taken, so a
    pixel on a depth edge or a crease gets the normal of its own surface.
    """
    cos = _incidence_cos(depth, intrinsics)
    return np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))


def depth_edges(depth: np.ndarray, rel_jump: float) -> np.ndarray:
    """(H, W) bool: pixels whose depth differs from a valid 4-neighbour by more than
    ``rel_jump`` × the nearer of the two depths (both sides of every jump are marked)."""
    z = np.asarray(depth, dtype=np.float32)
    edge = np.zeros(z.shape, dtype=bool)
    k = np.float32(rel_jump)
    with np.errstate(invalid="ignore"):
        jump = np.abs(z[:, 1:] - z[:, :-1]) > k * np.fmin(z[:, 1:], z[:, :-1])
        edge[:, 1:] |= jump
        edge[:, :-1] |= jump
        jump = np.abs(z[1:] - z[:-1]) > k * np.fmin(z[1:], z[:-1])
        edge[1:] |= jump
        edge[:-1] |= jump
    return edge


def apply_depth_noise(
    depth,
    ids,
    noise,
    rng: np.random.Generator,
    max_range_m: float,
    *,
    min_range_m: float = 0.0,
    intrinsics=None,
):
    """The depth sensor model of :class:`NoiseConfig` on an ideal frame; returns new arrays
    (the inputs when every depth effect is off, so such frames stay bit-identical).

    1. Missing returns, decided on the ideal depth: random (``depth_dropout``), grazing
       incidence (``grazing_dropout_*``, needs ``intrinsics``), depth edges (``edge_dropout_*``);
       independent causes, drawn with one uniform per pixel.
    2. Axial Gaussian noise σ(z) = a + b·(z − z₀)² on the surviving pixels.
    3. Range clip: results ≤ 0, below ``min_range_m`` or above ``max_range_m`` are invalid.

    Invalid pixels are NaN with instance id 0 (REP-118). Seeded by ``rng``: one normal per
    valid pixel, then one uniform per pixel (the draw order of the original noise model, so
    configurations without the newer effects reproduce the same frames for a seed).
    """
    if not noise.depth_enabled:
        return depth, ids
    depth = depth.copy()
    ids = ids.copy()
    valid = np.isfinite(depth)
    d = depth[valid].astype(np.float64)
    e = d - noise.depth_sigma_offset_m if noise.depth_sigma_offset_m else d
    sigma = noise.depth_sigma_base_m + noise.depth_sigma_quadratic_per_m * e * e
    gauss = rng.standard_normal(d.shape)
    u = rng.random(depth.shape)
    if noise.grazing_dropout or noise.edge_dropout:
        keep = np.full(depth.shape, 1.0 - noise.depth_dropout, dtype=np.float32)
        if noise.grazing_dropout:
            if intrinsics is None:
                raise ValueError("apply_depth_noise: grazing dropout needs the camera intrinsics")
            lo = math.radians(noise.grazing_dropout_start_deg)
            hi = math.radians(noise.grazing_dropout_full_deg)
            cos = _incidence_cos(depth, intrinsics)
            with np.errstate(invalid="ignore"):
                ang = np.arccos(np.minimum(cos, np.float32(1.0)))  # NaN normal → no dropout
                if hi <= lo:
                    keep[ang >= hi] = 0.0
                else:  # keep ·= 1 − clip((α − lo) / (hi − lo), 0, 1)
                    t = (ang - np.float32(lo)) * np.float32(-1.0 / (hi - lo)) + np.float32(1.0)
                    keep *= np.nan_to_num(np.maximum(np.minimum(t, 1.0), 0.0), nan=1.0)
        if noise.edge_dropout:
            keep[depth_edges(depth, noise.edge_dropout_m)] *= 1.0 - noise.edge_dropout_prob
        drop = valid & (u >= keep)
    else:
        drop = valid & (u < noise.depth_dropout)
    if noise.axial_noise:
        depth[valid] = (d + sigma * gauss).astype(np.float32)
    drop |= valid & ((depth <= 0) | (depth < min_range_m) | (depth > max_range_m))
    depth[drop] = np.nan
    ids[drop] = 0
    return depth, ids
