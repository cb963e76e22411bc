"""Parameters of the costmap, planner, controller, turn counter and navigator node.

Frozen dataclasses with units in the names. The navigator node declares one ROS parameter per
field, named ``<section>.<field>`` (e.g. ``costmap.robot_radius_m``); ``config/navigator.yaml``
uses the same names. ``__post_init__`` raises ValueError with the field at fault.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace


def _check(cond: bool, name: str, msg: str, value) -> None:
    if not cond:
        raise ValueError(f"{name}: {msg}, got {value!r}")


def _finite_pos(name: str, value: float, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    _check(ok, name, "must be finite and " + ("≥ 0" if allow_zero else "> 0"), value)


@dataclass(frozen=True)
class CostmapConfig:
    """How occupancy becomes a per-cell traversal penalty (0 = free, inf = blocked)."""

    #: Robot radius (the simulated Fetch-like base: 0.3 m). Cells whose centre lies within
    #: radius + margin of an occupied cell (taken as a square, i.e. plus half a cell) are
    #: blocked (hard inflation).
    robot_radius_m: float = 0.3
    #: Extra hard clearance for rasterization (an obstacle may reach half a cell past its
    #: cells), the robot being off its cell's centre, and tracking error.
    safety_margin_m: float = 0.05
    #: Width of the soft band beyond the robot radius where the penalty decays to 0.
    inflation_band_m: float = 0.3
    #: Penalty just outside the hard-inflated zone; decays linearly to 0 across the band.
    #: A penalty p multiplies the cost of entering a cell by (1 + p) (see docs/navigation.md).
    inflation_cost: float = 4.0
    #: Penalty of an unknown (−1) cell: exploration needs unknown space to be traversable.
    unknown_cost: float = 1.0
    #: Penalty of a known cell whose footprint (robot radius + margin, as for obstacles)
    #: reaches an unknown cell: the robot there would sweep space it has never seen, and the
    #: level camera cannot see near it (the floor within 1.25 m, a 0.45 m table within
    #: 0.8 m), e.g. the floor behind a wall's end as the robot turns round it. Paths keep the
    #: footprint in observed space where that is cheap; at most ``unknown_cost``, so crossing
    #: unknown space costs what it did and a cell next to it never costs more than entering it.
    unknown_footprint_cost: float = 1.0
    #: Occupancy (percent) at or above which a known cell counts as an obstacle.
    occupied_threshold: int = 50
    #: Treat unknown cells as blocked instead (for a "known space only" mode).
    unknown_is_blocked: bool = False
    #: Treat the space just outside the grid as an obstacle, so the robot keeps its radius +
    #: margin inside the map: the map builder drops points beyond its edge, so a wall there is
    #: never marked (a house reaching past the quality map's 18 m half side).
    map_edge_is_obstacle: bool = True

    def __post_init__(self):
        _finite_pos("robot_radius_m", self.robot_radius_m, allow_zero=True)
        _finite_pos("safety_margin_m", self.safety_margin_m, allow_zero=True)
        _finite_pos("inflation_band_m", self.inflation_band_m, allow_zero=True)
        _finite_pos("inflation_cost", self.inflation_cost, allow_zero=True)
        _finite_pos("unknown_cost", self.unknown_cost, allow_zero=True)
        _finite_pos("unknown_footprint_cost", self.unknown_footprint_cost, allow_zero=True)
        _check(self.unknown_footprint_cost <= self.unknown_cost, "unknown_footprint_cost",
               "must be ≤ unknown_cost", self.unknown_footprint_cost)  # fmt: skip
        _check(1 <= self.occupied_threshold <= 100, "occupied_threshold", "must be 1..100",
               self.occupied_threshold)  # fmt: skip


@dataclass(frozen=True)
class PlannerConfig:
    """D* Lite search limits."""

    #: Safety cap on vertex expansions per replan, as a multiple of the number of cells. D* Lite
    #: terminates on its own (each vertex is expanded a bounded number of times); the cap only
    #: guards against a bug ever turning into a hang.
    max_expansions_per_cell: float = 8.0
    #: When the robot's cell is blocked (noise, inflation grew), plan from the nearest
    #: unblocked cell within this radius instead.
    escape_radius_m: float = 0.5
    #: A goal in the hard-inflated zone (free, but too close to an obstacle for the robot's
    #: centre) is planned to the nearest unblocked cell within this distance instead; it must
    #: be below the arrival radius so reaching it still counts. Goals in obstacles are not moved.
    goal_tolerance_m: float = 0.2

    def __post_init__(self):
        _finite_pos("max_expansions_per_cell", self.max_expansions_per_cell)
        _finite_pos("escape_radius_m", self.escape_radius_m, allow_zero=True)
        _finite_pos("goal_tolerance_m", self.goal_tolerance_m, allow_zero=True)


@dataclass(frozen=True)
class ControllerConfig:
    """Turn in place, then drive while steering (reference thresholds: 30°, 0.3 m)."""

    #: Rotate in place while the heading error to the look-ahead point exceeds this.
    heading_tolerance_rad: float = math.radians(30.0)
    #: The goal is reached when the robot is within this distance of it.
    arrival_radius_m: float = 0.3
    #: Once arrived (turning to the goal's yaw), the robot stays arrived until its pose is
    #: this much farther than ``arrival_radius_m`` from the goal: the estimated position moves
    #: a few cm as the robot turns in place (SLAM, an off-centre base frame), and without the
    #: margin a goal near the radius flips between approach and alignment for minutes.
    arrival_hysteresis_m: float = 0.15
    #: The controller steers to the point this far along the path past the robot's
    #: projection onto it.
    lookahead_m: float = 0.4
    #: Speed limits (the paper's robot drives 0.25 m/s).
    max_linear_mps: float = 0.25
    max_angular_radps: float = 1.0
    #: Proportional gain on the heading error (rad/s per rad).
    k_heading: float = 2.0
    #: Turn to the goal's yaw after arriving (NBV goals are views).
    align_goal_yaw: bool = True
    #: Final yaw tolerance when aligning.
    goal_yaw_tolerance_rad: float = math.radians(10.0)

    def __post_init__(self):
        _check(0 < self.heading_tolerance_rad < math.pi, "heading_tolerance_rad",
               "must be in (0, π)", self.heading_tolerance_rad)  # fmt: skip
        _finite_pos("arrival_radius_m", self.arrival_radius_m)
        _finite_pos("arrival_hysteresis_m", self.arrival_hysteresis_m, allow_zero=True)
        _finite_pos("lookahead_m", self.lookahead_m)
        _finite_pos("max_linear_mps", self.max_linear_mps)
        _finite_pos("max_angular_radps", self.max_angular_radps)
        _finite_pos("k_heading", self.k_heading)
        _check(0 < self.goal_yaw_tolerance_rad < math.pi, "goal_yaw_tolerance_rad",
               "must be in (0, π)", self.goal_yaw_tolerance_rad)  # fmt: skip


@dataclass(frozen=True)
class TurnCountConfig:
    """Turn events for the PCP auxiliary task, counted as the reference does (§4.5).

    Continuous motion is cut into the reference's primitives: a forward move per
    ``forward_step_m`` travelled, a turn per ``turn_step_rad`` of signed heading change. An event
    is the ``counted_steps``-th consecutive turn in one direction, after at least one forward.
    """

    forward_step_m: float = 0.5
    turn_step_rad: float = math.radians(20.0)
    counted_steps: int = 2

    def __post_init__(self):
        _finite_pos("forward_step_m", self.forward_step_m)
        _check(0 < self.turn_step_rad < math.pi, "turn_step_rad", "must be in (0, π)",
               self.turn_step_rad)  # fmt: skip
        _check(self.counted_steps >= 1, "counted_steps", "must be ≥ 1", self.counted_steps)


@dataclass(frozen=True)
class RecoveryConfig:
    """Stuck/collision detection and what a goal may cost before it is aborted."""

    #: The robot is stuck when, over this window with motion commanded, it moved less than
    #: ``stuck_distance_m`` and turned less than ``stuck_yaw_rad``.
    stuck_window_s: float = 3.0
    stuck_distance_m: float = 0.05
    stuck_yaw_rad: float = math.radians(15.0)
    #: On stuck/collision, cells this far ahead of the robot (a patch ``stuck_patch_width_m``
    #: wide) are marked as obstacles for the rest of the goal, and the path is replanned.
    stuck_patch_ahead_m: float = 0.3
    stuck_patch_width_m: float = 0.35
    #: Every this many collision events (reported by the base or simulator), the cells ahead
    #: are marked as above and the path replanned; every collision re-plans the path.
    collisions_before_mark: int = 3
    #: Abort the goal after this many stuck events (incl. marks after collisions).
    max_stuck_events: int = 5
    #: Abort the goal after this long (0 = no limit).
    goal_timeout_s: float = 300.0
    #: Stop the base (and hold the goal) when no pose arrives for this long while it is active.
    pose_timeout_s: float = 1.0
    #: Abort the goal when the pose stays missing this long (a perception hiccup on a loaded
    #: machine is waited out; a dead pose source is not).
    pose_lost_abort_s: float = 10.0
    #: A goal that arrives before the first occupancy grid is held this long (wall time) for
    #: the grid, then rejected (0 = reject at once): at startup the mission's first goal can
    #: overtake the first grid, which every node receives at a slightly different moment.
    map_wait_s: float = 5.0
    #: Narrow-passage retry: when no path exists with the costmap's ``safety_margin_m``, plan
    #: the same goal once more with this smaller margin (hard inflation = robot radius +
    #: this) before reporting it unreachable; the normal margin comes back with the next goal.
    #: A passage of furniture 0.75 m wide leaves a 5 cm channel at 0.05 m, and a map a few
    #: cm off (depth noise, pose error) closes it. ``narrow_passage_retry: false`` turns it off.
    narrow_passage_retry: bool = True
    narrow_safety_margin_m: float = 0.0
    #: Local goals (from ``local_goal_source``: the local policy's next-best views) are ended as
    #: unreachable when the distance already driven for the goal plus the planned path exceeds
    #: ``local_path_factor`` × the straight-line distance from where the goal started +
    #: ``local_path_extra_m`` (``local_path_factor`` 0 = no limit). A view chosen 2 m away is
    #: not worth a 30 m detour round an unmapped wall, nor an oscillation between two routes as
    #: the map changes under them (both seen in graph scans, docs/navigation.md).
    local_goal_source: str = "nbv"
    local_path_factor: float = 3.0
    local_path_extra_m: float = 2.0
    #: Every goal is aborted ("no progress") when the distance driven for it plus the planned
    #: path exceeds ``goal_path_factor`` × its first planned path + ``goal_path_extra_m``
    #: (factor 0 = no limit): the route flipping between two ways round as the map changes
    #: under them, for tens of metres (a graph scan's ROI goal 2.4 m away, 2026-12-21). The
    #: first plan crosses unknown space as free, so discovered walls lengthen a legitimate
    #: path: the margin is wide.
    goal_path_factor: float = 3.0
    goal_path_extra_m: float = 10.0
    #: Every other goal (the global policy's ROIs) is ended as unreachable when the distance
    #: driven for it plus the planned path exceeds ``goal_detour_factor`` × the straight-line
    #: distance from where the goal started + ``goal_detour_extra_m`` (factor 0, the default =
    #: no limit): the local limit's looser twin, **off by default** because it did not pay.
    #: Built for graph scans of the default house (2026-12-21) that spent their budget on a
    #: frontier 2.5 m away behind furniture at the outer wall, first planned 27.8 m round the
    #: house (SC@5 0.844 against 0.877–0.886; the no-progress guard never fired, the first plan
    #: being the long one). Measured with 4 × + 15 m: in-process on 10 small validation houses
    #: 3 of 20 episodes changed (±0.011 SC@5; 3 × + 10 m: 6, one by −0.117), and three graph
    #: scans gave 0.882, 0.838, 0.860 — it refused that goal, but also a room reachable only the
    #: long way round (docs/results/detour_limit/).
    goal_detour_factor: float = 0.0
    goal_detour_extra_m: float = 15.0

    def __post_init__(self):
        _finite_pos("goal_detour_factor", self.goal_detour_factor, allow_zero=True)
        _finite_pos("goal_detour_extra_m", self.goal_detour_extra_m, allow_zero=True)
        _check(self.goal_detour_factor == 0 or self.goal_detour_factor >= 1, "goal_detour_factor",
               "must be 0 (no limit) or ≥ 1", self.goal_detour_factor)  # fmt: skip
        _finite_pos("goal_path_factor", self.goal_path_factor, allow_zero=True)
        _finite_pos("goal_path_extra_m", self.goal_path_extra_m, allow_zero=True)
        _check(self.goal_path_factor == 0 or self.goal_path_factor >= 1, "goal_path_factor",
               "must be 0 (no limit) or ≥ 1", self.goal_path_factor)  # fmt: skip
        _finite_pos("local_path_factor", self.local_path_factor, allow_zero=True)
        _finite_pos("local_path_extra_m", self.local_path_extra_m, allow_zero=True)
        _check(self.local_path_factor == 0 or self.local_path_factor >= 1, "local_path_factor",
               "must be 0 (no limit) or ≥ 1", self.local_path_factor)  # fmt: skip
        _finite_pos("narrow_safety_margin_m", self.narrow_safety_margin_m, allow_zero=True)
        _finite_pos("stuck_window_s", self.stuck_window_s)
        _finite_pos("stuck_distance_m", self.stuck_distance_m)
        _finite_pos("stuck_yaw_rad", self.stuck_yaw_rad)
        _finite_pos("stuck_patch_ahead_m", self.stuck_patch_ahead_m, allow_zero=True)
        _finite_pos("stuck_patch_width_m", self.stuck_patch_width_m)
        _check(self.collisions_before_mark >= 1, "collisions_before_mark", "must be ≥ 1",
               self.collisions_before_mark)  # fmt: skip
        _check(self.max_stuck_events >= 0, "max_stuck_events", "must be ≥ 0",
               self.max_stuck_events)  # fmt: skip
        _finite_pos("goal_timeout_s", self.goal_timeout_s, allow_zero=True)
        _finite_pos("pose_timeout_s", self.pose_timeout_s)
        _finite_pos("pose_lost_abort_s", self.pose_lost_abort_s)
        _finite_pos("map_wait_s", self.map_wait_s, allow_zero=True)
        _check(self.pose_lost_abort_s >= self.pose_timeout_s, "pose_lost_abort_s",
               "must be ≥ pose_timeout_s", self.pose_lost_abort_s)  # fmt: skip


@dataclass(frozen=True)
class NodeConfig:
    """Topics, frames, rates and QoS of the navigator node (QoS by scanbot_common.qos name)."""

    map_frame: str = "map"
    control_rate_hz: float = 10.0
    diagnostics_rate_hz: float = 1.0
    occupancy_topic: str = "/scanbot/occupancy"
    #: where the control loop's pose comes from: "pose_topic" (the SLAM pose on pose_topic, at
    #: its own rate) or "odometry_tf" (as Nav2: every odometry message on odom_topic composed
    #: with the latest map→odom from /tf, fresh at the odometry rate between SLAM updates).
    #: pose_topic is the default because it scanned better in the simulator (docs/navigation.md,
    #: "Pose source"); the robot graph uses odometry_tf.
    pose_source: str = "pose_topic"
    odom_topic: str = "/odom"
    odom_frame: str = "odom"
    #: with odometry_tf: a map→odom older than this (node clock) no longer places the robot
    map_odom_timeout_s: float = 2.0
    pose_topic: str = "/scanbot/pose"
    roi_goal_topic: str = "/scanbot/roi_goal"
    nbv_goal_topic: str = "/scanbot/nbv_goal"
    cmd_vel_topic: str = "/cmd_vel"
    path_topic: str = "/scanbot/path"
    result_topic: str = "/scanbot/navigation_result"
    occupancy_qos: str = "latched"
    pose_qos: str = "command"
    goal_qos: str = "command"
    cmd_vel_qos: str = "command"
    path_qos: str = "command"
    result_qos: str = "command"

    def __post_init__(self):
        _check(bool(self.map_frame), "map_frame", "must not be empty", self.map_frame)
        _finite_pos("control_rate_hz", self.control_rate_hz)
        _finite_pos("diagnostics_rate_hz", self.diagnostics_rate_hz)
        _finite_pos("map_odom_timeout_s", self.map_odom_timeout_s)
        _check(self.pose_source in ("odometry_tf", "pose_topic"), "pose_source",
               "must be odometry_tf or pose_topic", self.pose_source)  # fmt: skip
        _check(bool(self.odom_frame) and self.odom_frame != self.map_frame, "odom_frame",
               "must be a non-empty frame other than map_frame", self.odom_frame)  # fmt: skip
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.endswith("_topic"):
                _check(isinstance(v, str) and v.startswith("/"), f.name,
                       "must be an absolute topic name", v)  # fmt: skip
            if f.name.endswith("_qos"):
                _check(v in ("sensor", "latched", "command"), f.name,
                       "must be sensor, latched or command", v)  # fmt: skip


@dataclass(frozen=True)
class NavigatorConfig:
    """Everything the navigator needs; sections map to ROS parameter prefixes."""

    costmap: CostmapConfig = field(default_factory=CostmapConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    turns: TurnCountConfig = field(default_factory=TurnCountConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    node: NodeConfig = field(default_factory=NodeConfig)

    def __post_init__(self):
        _check(self.planner.goal_tolerance_m < self.controller.arrival_radius_m,
               "planner.goal_tolerance_m", "must be below controller.arrival_radius_m",
               self.planner.goal_tolerance_m)  # fmt: skip

    def flat(self) -> dict[str, object]:
        """{"section.field": value} for every field (the ROS parameter names)."""
        out = {}
        for sec in fields(self):
            sub = getattr(self, sec.name)
            for f in fields(sub):
                out[f"{sec.name}.{f.name}"] = getattr(sub, f.name)
        return out

    def with_flat(self, values: dict[str, object]) -> NavigatorConfig:
        """A copy with ``{"section.field": value}`` overrides; ValueError on unknown names."""
        sections: dict[str, dict[str, object]] = {}
        known = self.flat()
        for key, value in values.items():
            if key not in known:
                raise ValueError(f"{key}: unknown navigator parameter")
            sec, name = key.split(".", 1)
            default = known[key]
            if isinstance(default, bool):
                _check(isinstance(value, bool), key, "must be a bool", value)
            elif isinstance(default, int):
                _check(isinstance(value, int) and not isinstance(value, bool), key,
                       "must be an integer", value)  # fmt: skip
            elif isinstance(default, float):
                _check(isinstance(value, int | float) and not isinstance(value, bool), key,
                       "must be a number", value)  # fmt: skip
                value = float(value)
            elif isinstance(default, str):
                _check(isinstance(value, str), key, "must be a string", value)
            sections.setdefault(sec, {})[name] = value
        return replace(
            self, **{sec: replace(getattr(self, sec), **kv) for sec, kv in sections.items()}
        )
