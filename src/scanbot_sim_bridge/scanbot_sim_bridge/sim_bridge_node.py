"""sim_bridge: the simulated robot on ROS — /clock, depth + camera_info, instances, odometry,
ground truth, /cmd_vel, a reset service and /diagnostics, around :class:`SimWorld`.

The node is the clock source: it steps the world at ``robot.sim_rate_hz`` of sim time, paced by
a steady wall-clock timer at ``real_time_factor``, publishes /clock every step, and stamps every
message with that sim time (what a ``use_sim_time`` node clock reads). Parameter changes are
validated at once and take effect on the next ``/sim/reset``, which rebuilds the world (the
robot back at the start) while sim time goes on from where it was (1 s later): the rest of the
graph refuses stamps that go backwards, so a clock restarting at 0 would stall every node.

Lockstep (``lockstep_topic`` set): after each camera frame the node holds sim time — no
steps, no /clock — until a message stamped at or after the frame arrives on that topic (the
last output of the perception chain), or ``lockstep_timeout_s`` of wall time passes. Every
use_sim_time node then sees the same sensor-to-map latency of zero sim seconds whatever the
machine's load, which is what makes a graph run repeatable and comparable with the in-process
runner; ``real_time_factor`` becomes an upper bound on the pace. Before the first step the
node waits for the chain to be up (a subscriber on the depth topic and a publisher on the
lockstep topic), and until the first acknowledgement it re-sends an unacknowledged frame once
per ``lockstep_timeout_s`` instead of going on without it.
"""

from __future__ import annotations

import importlib
import json
import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from scanbot_common import conversions as conv
from scanbot_common import qos as qos_profiles
from scanbot_common.node_utils import run_node
from scanbot_common.qos import qos_from_name
from scanbot_sim_bridge.config import SimBridgeConfig
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.scene import Scene, generate_scene
from scanbot_sim_bridge.core.world import SimWorld, publish_due, validate_command

#: Twist components a differential drive cannot execute are ignored above this magnitude.
PLANAR_TOL = 1e-6
#: Most sim steps one timer tick may run to catch up with wall time.
MAX_CATCHUP_STEPS = 5
#: A lag of sim behind wall time × real_time_factor beyond this (s) is dropped, not caught up.
MAX_LAG_S = 0.5
#: Lockstep: how long (wall s) to wait for the perception chain to come up before the first step.
LOCKSTEP_STARTUP_S = 120.0
#: sim time between the last stamp before a /sim/reset and the new world's first (1 s)
RESET_GAP_NS = 1_000_000_000


def message_type(name: str):
    """'nav_msgs/msg/OccupancyGrid' → the message class; ValueError naming it if unknown."""
    pkg, kind, cls = name.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)
    except (ImportError, AttributeError) as e:
        raise ValueError(f"lockstep_type: unknown message type {name!r} ({e})") from e


def load_scene(cfg: SimBridgeConfig) -> Scene:
    """The configured scene; a file without ``navigable_area_m2`` gets it measured."""
    if not cfg.scene_file:
        return generate_scene(cfg.split, cfg.seed)
    scene = Scene.load(cfg.scene_file)
    if scene.navigable_area_m2 is None:
        d = scene.to_dict()
        d["navigable_area_m2"] = gt.navigable_area_m2(scene)
        scene = Scene.from_dict(d)
    return scene


class SimBridgeNode(Node):
    def __init__(self, **kwargs):
        super().__init__("sim_bridge", **kwargs)
        for name, value in SimBridgeConfig().to_flat().items():
            self.declare_parameter(name, value)
        self.cfg = self._read_config()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        c = self.cfg
        sensor, latched, command = (
            qos_from_name(c.sensor_qos), qos_from_name(c.latched_qos), qos_from_name(c.command_qos),
        )  # fmt: skip
        self.pub_clock = self.create_publisher(ClockMsg, "/clock", 10)
        self.pub_depth = self.create_publisher(Image, "/camera/depth/image_raw", sensor)
        self.pub_info = self.create_publisher(CameraInfo, "/camera/depth/camera_info", sensor)
        self.pub_inst = self.create_publisher(Image, "/camera/instances/image_raw", sensor)
        self.pub_cats = self.create_publisher(String, "/camera/instances/categories", latched)
        self.pub_scene = self.create_publisher(String, "/sim/scene", latched)
        self.pub_odom = self.create_publisher(Odometry, "/odom", command)
        self.pub_gt = self.create_publisher(Odometry, "/sim/ground_truth/odom", command)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", command)
        self.pub_tf = self.pub_tf_static = None
        if c.publish_tf:
            self.pub_tf = self.create_publisher(TFMessage, "/tf", qos_profiles.TF)
            self.pub_tf_static = self.create_publisher(TFMessage, "/tf_static",
                                                       qos_profiles.TF_STATIC)  # fmt: skip
        if c.cmd_vel_stamped:
            self.create_subscription(TwistStamped, "/cmd_vel", self._on_cmd_vel_stamped, command)
        else:
            self.create_subscription(Twist, "/cmd_vel", self._on_cmd_vel, command)
        self.create_service(Trigger, "/sim/reset", self._on_reset)
        self.rejected = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._lock_acked_ns = -1  # newest stamp seen on the lockstep topic
        self.lockstep_timeouts = 0
        self.lockstep_wait_s = 0.0  # wall time spent holding for the chain
        self._lock_sub = None
        self._lock_key = ("", "")
        #: sim time of this world's t = 0 (ns): a reset starts the new world RESET_GAP_NS after
        #: the last published stamp, so /clock and every stamp stay monotonic across resets
        self.epoch_ns = 0
        self.last_ns = -1
        self.resets = 0
        self._start(c)
        self._make_timer()

    # ------------------------------------------------------------------ configuration
    def _read_config(self, overrides: dict | None = None) -> SimBridgeConfig:
        values = {n: self.get_parameter(n).value for n in SimBridgeConfig().to_flat()}
        values.update(overrides or {})
        return SimBridgeConfig.from_flat(values)

    def _on_set_parameters(self, params) -> SetParametersResult:
        try:
            self._read_config({p.name: p.value for p in params})
        except (ValueError, TypeError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _start(self, cfg: SimBridgeConfig) -> None:
        key = (cfg.lockstep_topic, cfg.lockstep_type)
        if key != self._lock_key:  # (re)subscribe when the lockstep topic changed
            msg_type = message_type(cfg.lockstep_type) if cfg.lockstep_topic else None
            if self._lock_sub is not None:
                self.destroy_subscription(self._lock_sub)
                self._lock_sub = None
            if msg_type is not None:
                self._lock_sub = self.create_subscription(
                    msg_type, cfg.lockstep_topic, self._on_lockstep,
                    qos_from_name(cfg.latched_qos),
                )  # fmt: skip
            self._lock_key = key
        self._lock_acked_ns = -1
        self._lock_frame_ns: int | None = None  # None: not started; -1: free; else held frame
        self._lock_since_ns = self._lock_resent_ns = self._steady.now().nanoseconds
        self._lock_frame_msgs: tuple = ()
        self._odom_msgs: tuple = ()  # the latest odometry and ground-truth messages
        self._clock_jumped = False
        scene = load_scene(cfg)
        self.cfg = cfg
        self.world = SimWorld(scene, cfg.world)
        self.cmd = (0.0, 0.0)
        self.cmd_time_s = -math.inf
        self.collisions_recent = 0
        self.last_diag_steps = 0
        self.wall_start_ns = self._steady.now().nanoseconds  # paces sim time against wall time
        r = cfg.world.robot.sim_rate_hz
        for name, want in (("camera_rate_hz", cfg.camera_rate_hz),
                           ("odom_rate_hz", cfg.odom_rate_hz)):  # fmt: skip
            every = r / want
            if abs(every - round(every)) > 1e-6:
                self.get_logger().info(
                    f"{name} {want}: not a divisor of robot.sim_rate_hz {r}; publishing every "
                    f"{math.floor(every)} or {math.ceil(every)} steps ({want} Hz on average)"
                )
        self.pub_cats.publish(
            String(data=json.dumps({str(k): v for k, v in scene.categories().items()}))
        )
        self.pub_scene.publish(String(data=scene.to_json()))
        if self.pub_tf_static is not None:  # the camera mount, latched for late joiners
            self.pub_tf_static.publish(conv.tf_message(conv.transform_to_tf(
                self.world.T_base_camera, cfg.base_frame, cfg.camera_frame)))  # fmt: skip
        self.get_logger().info(
            f"scene {scene.split}/{scene.seed} (generator {scene.generator_version}): "
            f"{len(scene.rooms)} rooms, {len(scene.objects)} objects, "
            f"{scene.navigable_area_m2 or 0.0:.1f} m² navigable; camera "
            f"{cfg.world.camera.width_px}×{cfg.world.camera.height_px} at {cfg.camera_rate_hz} Hz"
        )

    def _on_lockstep(self, msg) -> None:
        stamp = conv.time_to_ns(msg.header.stamp)
        if stamp <= self.last_ns:  # later than our own clock: from before a jump back
            self._lock_acked_ns = max(self._lock_acked_ns, stamp)

    def _lockstep_holding(self) -> bool:
        """True while sim time must stay put (lockstep: the chain is not up or has not yet
        acknowledged the last frame); resets the pacing when the hold ends."""
        c = self.cfg
        if not c.lockstep_topic:
            return False
        now = self._steady.now().nanoseconds
        if self._lock_frame_ns is None:  # before the first step: wait for the chain
            # the depth topic as remapped (the Fetch's /head_camera/... in fetch_sim)
            up = self.count_subscribers(self.pub_depth.topic_name) > 0 and (
                self.count_publishers(c.lockstep_topic) > 0
            )
            waited = (now - self._lock_since_ns) * 1e-9
            if not up and waited < LOCKSTEP_STARTUP_S:
                return True
            if not up:
                self.get_logger().warning(
                    f"lockstep: no subscriber on the depth topic or no publisher on "
                    f"{c.lockstep_topic} after {LOCKSTEP_STARTUP_S:.0f} s; starting anyway"
                )
            self._lock_frame_ns = -1
        elif self._lock_frame_ns >= 0:
            waited = (now - self._lock_since_ns) * 1e-9
            if self._lock_acked_ns < self._lock_frame_ns:
                if waited < c.lockstep_timeout_s:
                    return True
                if self._lock_acked_ns < 0 and waited < LOCKSTEP_STARTUP_S:
                    # nothing acknowledged yet: the chain is still connecting (a consumer that
                    # matched the depth topic before camera_info or odometry drops the frame).
                    # Send the same frame and its odometry again, once per timeout, rather than
                    # run on without it.
                    if now - self._lock_resent_ns >= c.lockstep_timeout_s * 1e9:
                        self._lock_resent_ns = now
                        for pub, msg in self._lock_frame_msgs:
                            pub.publish(msg)
                    return True
                self.lockstep_timeouts += 1
                self.get_logger().warning(
                    f"lockstep: no message on {c.lockstep_topic} stamped ≥ "
                    f"{self._lock_frame_ns * 1e-9:.3f} s within {c.lockstep_timeout_s} s; "
                    f"going on ({self.lockstep_timeouts} so far)",
                    throttle_duration_sec=5.0,
                )
            self.lockstep_wait_s += waited
            self._lock_frame_ns = -1
        else:
            return False
        # the hold is over: pace from here, without catching up the held wall time
        self.wall_start_ns = now - round(self.world.time_s / c.real_time_factor * 1e9)
        return False

    def _make_timer(self) -> None:
        period = self.cfg.world.robot.dt_s / self.cfg.real_time_factor
        self.timer = self.create_timer(period, self._on_tick, clock=self._steady)

    # ------------------------------------------------------------------ commands
    def _on_cmd_vel(self, msg: Twist) -> None:
        lin, ang = msg.linear, msg.angular
        try:
            cmd = validate_command(
                lin.x,
                ang.z,
                self.cfg.world.robot.max_linear_mps,
                self.cfg.world.robot.max_angular_radps,
            )
            for name, v in (
                ("linear.y", lin.y),
                ("linear.z", lin.z),
                ("angular.x", ang.x),
                ("angular.y", ang.y),
            ):
                if not math.isfinite(v):
                    raise ValueError(f"cmd_vel.{name}: not finite ({v}); command rejected")
        except ValueError as e:
            self.rejected += 1
            self.cmd = (0.0, 0.0)  # a rejected command stops the base rather than keep going
            self.get_logger().error(f"{e}; stopping the base", throttle_duration_sec=1.0)
            return
        if max(abs(lin.y), abs(lin.z), abs(ang.x), abs(ang.y)) > PLANAR_TOL:
            self.get_logger().warning(
                "cmd_vel: non-planar components ignored by the differential drive",
                throttle_duration_sec=5.0,
            )
        if cmd.clamped:
            self.get_logger().warning(
                f"cmd_vel: ({lin.x}, {ang.z}) clamped to the limits ({cmd.v_mps}, {cmd.w_radps})",
                throttle_duration_sec=5.0,
            )
        self.cmd = (cmd.v_mps, cmd.w_radps)
        self.cmd_time_s = self.world.time_s

    def _on_cmd_vel_stamped(self, msg: TwistStamped) -> None:
        frame = msg.header.frame_id
        if frame not in ("", self.cfg.base_frame):
            self.rejected += 1
            self.cmd = (0.0, 0.0)
            self.get_logger().error(
                f"cmd_vel.header.frame_id: {frame!r} is not {self.cfg.base_frame!r}; command "
                "rejected, stopping the base",
                throttle_duration_sec=1.0,
            )
            return
        self._on_cmd_vel(msg.twist)

    # ------------------------------------------------------------------ the loop
    def _on_tick(self) -> None:
        """Advance sim time to wall time × real_time_factor: one step per tick when on time, a
        few more to catch up after a late tick; a lag beyond MAX_LAG_S is dropped."""
        if self._lockstep_holding():
            return
        rtf = self.cfg.real_time_factor
        elapsed_s = (self._steady.now().nanoseconds - self.wall_start_ns) * 1e-9
        target_s = elapsed_s * rtf
        if target_s - self.world.time_s > MAX_LAG_S:
            self.wall_start_ns += round(
                (target_s - self.world.time_s - self.world.dt_s) / rtf * 1e9
            )
            target_s = self.world.time_s + self.world.dt_s
        for _ in range(MAX_CATCHUP_STEPS):
            self._step_once()
            if self.world.time_s >= target_s - 1e-9 or self._lock_frame_ns not in (None, -1):
                break

    def _step_once(self) -> None:
        w = self.world
        v, om = self.cmd
        if w.time_s - self.cmd_time_s > self.cfg.cmd_timeout_s:
            v, om = 0.0, 0.0
        step = w.step(v, om)
        self.collisions_recent += int(step.collided)
        c = self.cfg
        if not self._clock_jumped and c.clock_jump_at_s > 0 and step.time_s >= c.clock_jump_at_s:
            self._clock_jumped = True  # the clock fault (clock_jump_*): once per world
            self.epoch_ns += round(c.clock_jump_s * 1e9)
            self._lock_acked_ns = -1  # acknowledgements before the jump say nothing now
            self.get_logger().warning(f"clock fault: sim time jumps by {c.clock_jump_s:+.1f} s")
        ns = self.epoch_ns + round(step.time_s * 1e9)
        self.last_ns = ns
        self.pub_clock.publish(ClockMsg(clock=conv.ns_to_time(ns)))
        r = c.world.robot.sim_rate_hz
        if publish_due(w.steps, c.odom_rate_hz, r):
            self._odom_msgs = (
                (self.pub_odom, conv.transform_to_odometry(
                    step.T_odom_base, c.odom_frame, c.base_frame, ns, step.v_mps, step.w_radps)),
                (self.pub_gt, conv.transform_to_odometry(
                    step.T_map_base, c.map_frame, c.base_frame, ns, step.v_mps, step.w_radps)),
            )  # fmt: skip
            if self.pub_tf is not None:
                self._odom_msgs += ((self.pub_tf, conv.tf_message(conv.transform_to_tf(
                    step.T_odom_base, c.odom_frame, c.base_frame, ns))),)  # fmt: skip
            for pub, msg in self._odom_msgs:
                pub.publish(msg)
        frame = w.render() if publish_due(w.steps, c.camera_rate_hz, r) else None
        if frame is not None:  # None: not due, or the camera is frozen (NoiseConfig freeze_*)
            # camera_info and instances first: a consumer of the depth image needs both
            msgs = (
                (self.pub_info, conv.intrinsics_to_camera_info(w.intrinsics, c.camera_frame, ns)),
                (
                    self.pub_inst,
                    conv.ids_to_instance_image(frame.instance_ids, c.camera_frame, ns),
                ),
                (
                    self.pub_depth,
                    conv.metres_to_depth_image(
                        frame.depth_m, c.camera_frame, ns, c.depth_encoding
                    ),
                ),  # fmt: skip
            )
            for pub, msg in msgs:
                pub.publish(msg)
            if c.lockstep_topic:  # hold until the chain has digested this frame
                self._lock_frame_ns = ns
                self._lock_since_ns = self._lock_resent_ns = self._steady.now().nanoseconds
                # a re-send (see _lockstep_holding) repeats the odometry the frame needs too
                self._lock_frame_msgs = self._odom_msgs + msgs
        if publish_due(w.steps, c.diagnostics_rate_hz, r):
            self._publish_diagnostics(ns)

    def _publish_diagnostics(self, ns: int) -> None:
        w = self.world
        wall = max(1e-9, (self._steady.now().nanoseconds - self.wall_start_ns) * 1e-9)
        st = DiagnosticStatus(name="sim_bridge", hardware_id="sim")
        if self.collisions_recent:
            st.level = DiagnosticStatus.WARN
            st.message = f"collision: {self.collisions_recent} of the last {w.steps - self.last_diag_steps} steps"
        else:
            st.level = DiagnosticStatus.OK
            st.message = "running"
        s = w.scene
        st.values = [
            KeyValue(key=k, value=str(v))
            for k, v in (
                ("sim_time_s", f"{w.time_s:.3f}"),
                ("steps", w.steps),
                ("collisions_total", w.collisions),
                ("collisions_recent", self.collisions_recent),
                ("rejected_commands", self.rejected),
                ("real_time_factor_achieved", f"{w.time_s / wall:.3f}"),
                ("lockstep", self.cfg.lockstep_topic or "off"),
                ("lockstep_timeouts", self.lockstep_timeouts),
                ("lockstep_wait_s", f"{self.lockstep_wait_s:.1f}"),
                ("scene", self.cfg.scene_file or f"{s.split}/{s.seed}"),
                ("generator_version", s.generator_version),
                ("navigable_area_m2", f"{s.navigable_area_m2 or 0.0:.2f}"),
            )
        ]
        self.pub_diag.publish(DiagnosticArray(header=conv.make_header("", ns), status=[st]))
        self.collisions_recent = 0
        self.last_diag_steps = w.steps

    # ------------------------------------------------------------------ reset
    def _on_reset(self, request, response):
        try:
            cfg = self._read_config()
            self.world.close()
            if self.last_ns >= 0:  # time goes on: nodes refuse stamps that go backwards
                self.epoch_ns = self.last_ns + RESET_GAP_NS
            self._start(cfg)
            self.resets += 1
        except (ValueError, RuntimeError, OSError) as e:
            response.success = False
            response.message = f"reset failed: {e}"
            self.get_logger().error(response.message)
            return response
        self.timer.cancel()
        self.destroy_timer(self.timer)
        self._make_timer()
        s = self.world.scene
        response.success = True
        response.message = (
            f"scene {self.cfg.scene_file or f'{s.split}/{s.seed}'}: {len(s.rooms)} rooms, "
            f"{len(s.objects)} objects, {s.navigable_area_m2 or 0.0:.1f} m²"
        )
        return response

    def destroy_node(self):
        self.world.close()
        return super().destroy_node()


def main(args=None):
    run_node(SimBridgeNode, args)


if __name__ == "__main__":
    main()
