"""The navigator's logic without ROS: goals in, velocity commands and per-goal results out.

One goal at a time; a new goal preempts the old one (the old one ends ``aborted``). Each
:meth:`Navigator.step` takes the robot pose, repairs the D* Lite search for the current cell and
costs (cheap when nothing changed), follows the path, watches for being stuck, and finishes the
goal as ``succeeded``, ``unreachable`` (with the reachable cell nearest the goal) or ``aborted``
(with the reason). The ROS node and the in-process simulator evaluation both drive this class.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import asdict, dataclass, field

import numpy as np

from scanbot_common.core.grid import GridMap
from scanbot_common.core.transforms import wrap_angle
from scanbot_navigation.config import NavigatorConfig
from scanbot_navigation.core.controller import Command, PathFollower
from scanbot_navigation.core.costmap import Costmap
from scanbot_navigation.core.dstar_lite import BUDGET, UNREACHABLE, DStarLite
from scanbot_navigation.core.turns import TurnCounter

SUCCEEDED, ABORTED = "succeeded", "aborted"


@dataclass(frozen=True)
class NavResult:
    """What one goal came to. Distances in metres, times in seconds, positions map-frame xy."""

    goal_id: int
    source: str
    status: str  # 'succeeded' | 'unreachable' | 'aborted'
    reason: str
    goal_xy: tuple[float, float]
    final_xy: tuple[float, float] | None
    distance_m: float
    turns_left: int
    turns_right: int
    replans: int
    stuck_events: int
    collisions: int
    duration_s: float
    nearest_reachable_xy: tuple[float, float] | None = None
    #: planned with the narrow-passage margin (no path with the normal one)
    narrow_passage: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class GoalDecision:
    accepted: bool
    reason: str
    goal_id: int
    #: the goal this one preempted, if any (already finished as 'aborted')
    preempted: NavResult | None = None


@dataclass(frozen=True)
class StepOutput:
    """Velocity command, a new path to publish (None if unchanged), finished goals."""

    command: Command
    path_xy: np.ndarray | None = None
    results: list[NavResult] = field(default_factory=list)


@dataclass
class _Goal:
    goal_id: int
    source: str
    x: float
    y: float
    yaw: float | None
    t0: float
    turns: TurnCounter
    distance_m: float = 0.0
    replans: int = 0
    stuck_events: int = 0
    last_pose: tuple[float, float, float] | None = None
    planned: bool = False
    plan_cell: tuple[int, int] | None = None
    collisions: int = 0
    path_cells: np.ndarray | None = None
    history: deque = field(default_factory=deque)
    phase: str = "plan"
    narrow: bool = False  # planned with the narrow-passage margin (RecoveryConfig)
    #: the most the goal's driven distance + planned path may reach (inf: no limit), set at
    #: its first step from where the robot then is (RecoveryConfig.local_path_factor for local
    #: goals, goal_detour_factor for the others)
    path_limit_m: float | None = None
    #: the length of the goal's first planned path (RecoveryConfig.goal_path_factor)
    first_path_m: float | None = None


class Navigator:
    """Costmap + D* Lite + path follower + stuck recovery + turn counting, for one robot."""

    def __init__(self, cfg: NavigatorConfig | None = None):
        self.cfg = cfg or NavigatorConfig()
        self.costmap: Costmap | None = None
        self.planner: DStarLite | None = None
        self.follower = PathFollower(self.cfg.controller)
        self.goal: _Goal | None = None
        self._next_id = 1
        self._costs_changed = False
        self.last_result: NavResult | None = None
        self.last_plan_expansions = 0
        #: the costmap is built with ``recovery.narrow_safety_margin_m`` (one goal's retry)
        self.narrow = False

    def _costmap_config(self):
        c = self.cfg.costmap
        if self.narrow:
            return dataclasses.replace(c, safety_margin_m=self.cfg.recovery.narrow_safety_margin_m)
        return c

    def _rebuild(self, grid: GridMap) -> None:
        self.costmap = Costmap(self._costmap_config(), grid)
        self.planner = DStarLite(self.costmap.pen, self.cfg.planner.max_expansions_per_cell)

    def _set_narrow(self, narrow: bool) -> None:
        """Switch the costmap between the normal and the narrow-passage margin (rebuilt from
        the last grid; cells marked ahead after a collision are dropped with it)."""
        if narrow != self.narrow:
            self.narrow = narrow
            if self.costmap is not None:
                self._rebuild(self.costmap.grid)

    def reconfigure(self, cfg: NavigatorConfig) -> None:
        """New parameters. Costmap or planner changes rebuild both from the last grid."""
        old, self.cfg = self.cfg, cfg
        self.follower.cfg = cfg.controller
        if self.goal is not None:
            self.goal.turns.cfg = cfg.turns
        if self.costmap is not None and (cfg.costmap != old.costmap or cfg.planner != old.planner):
            grid = self.costmap.grid
            self.costmap = None
            self.set_map(grid)

    # ---------------------------------------------------------------- inputs
    def set_map(self, grid: GridMap) -> int:
        """Take a new occupancy grid; returns the number of cells whose cost changed.

        Same geometry: the costmap is updated locally and D* Lite gets only the changed cells.
        New geometry (size, resolution, origin): both are rebuilt and an active goal replans.
        """
        if grid.frame_id != self.cfg.node.map_frame:
            raise ValueError(
                f"OccupancyGrid.header.frame_id: {grid.frame_id!r}, expected "
                f"{self.cfg.node.map_frame!r}"
            )
        if self.costmap is not None and self.costmap.matches(grid):
            rows, cols = self.costmap.update(grid)
            if len(rows) and self.planner is not None:
                self.planner.update_cells(rows, cols, self.costmap.pen[rows, cols])
                self._costs_changed = True
            return len(rows)
        self._rebuild(grid)
        if self.goal is not None:
            self.goal.planned = False
            self.goal.replans += 1
        return grid.data.size

    def set_goal(
        self, x: float, y: float, yaw: float | None, frame_id: str, source: str, t_s: float
    ) -> GoalDecision:
        """Validate and start a goal (map-frame metres, yaw in rad or None for "any")."""
        gid = self._next_id
        self._next_id += 1
        reason = self._check_goal(x, y, yaw, frame_id)
        if reason:
            return GoalDecision(False, reason, gid)
        preempted = None
        if self.goal is not None:
            preempted = self._finish(ABORTED, f"preempted by goal {gid} from {source}", t_s)
        self.goal = _Goal(gid, source, float(x), float(y), None if yaw is None else float(yaw),
                          float(t_s), TurnCounter(self.cfg.turns))  # fmt: skip
        rows, cols = self.costmap.clear_obstacles()
        if len(rows):
            self.planner.update_cells(rows, cols, self.costmap.pen[rows, cols])
        return GoalDecision(True, "accepted", gid, preempted)

    def _check_goal(self, x, y, yaw, frame_id) -> str:
        if not (math.isfinite(x) and math.isfinite(y)) or (
            yaw is not None and not math.isfinite(yaw)
        ):
            return f"goal has NaN or inf: x={x}, y={y}, yaw={yaw}"
        if frame_id != self.cfg.node.map_frame:
            return f"goal frame {frame_id!r} is not the map frame {self.cfg.node.map_frame!r}"
        if self.costmap is None:
            return "no occupancy grid received yet"
        if not self.costmap.in_bounds(self.costmap.world_to_cell(x, y)):
            return f"goal ({x:.2f}, {y:.2f}) is outside the map"
        return ""

    def cancel(self, reason: str, t_s: float) -> NavResult | None:
        """Abort the active goal (e.g. no pose); None when idle."""
        if self.goal is None:
            return None
        return self._finish(ABORTED, reason, t_s)

    # ---------------------------------------------------------------- the control step
    def step(
        self, x: float, y: float, yaw: float, t_s: float, collided: bool = False
    ) -> StepOutput:
        """One control cycle at pose (x, y, yaw) (map frame) and time t_s (s)."""
        stop = Command(0.0, 0.0, "idle")
        g = self.goal
        if g is None:
            return StepOutput(stop)
        if not all(math.isfinite(v) for v in (x, y, yaw)):
            return StepOutput(stop, results=[self._finish(ABORTED, "pose has NaN or inf", t_s)])
        self._account_motion(g, x, y, yaw)
        rcfg = self.cfg.recovery
        if g.path_limit_m is None:
            g.path_limit_m = math.inf
            d0 = math.hypot(g.x - x, g.y - y)
            if g.source == rcfg.local_goal_source:
                if rcfg.local_path_factor > 0:
                    g.path_limit_m = rcfg.local_path_factor * d0 + rcfg.local_path_extra_m
            elif rcfg.goal_detour_factor > 0:
                g.path_limit_m = rcfg.goal_detour_factor * d0 + rcfg.goal_detour_extra_m
        if rcfg.goal_timeout_s > 0 and t_s - g.t0 > rcfg.goal_timeout_s:
            return StepOutput(stop, results=[self._finish(ABORTED, "goal timeout", t_s, (x, y))])
        cm = self.costmap
        robot = cm.world_to_cell(x, y)
        if not cm.in_bounds(robot):
            return StepOutput(
                stop, results=[self._finish(ABORTED, "robot is outside the map", t_s, (x, y))]
            )
        # A collision re-plans from where the robot is; every few collisions, or when stuck
        # (motion commanded, no progress), what is ahead is marked as an obstacle.
        mark = False
        if collided:
            g.collisions += 1
            g.path_cells = None
            mark = g.collisions % rcfg.collisions_before_mark == 0
        if mark or self._stuck(g, x, y, yaw, t_s):
            g.stuck_events += 1
            g.history.clear()
            if g.stuck_events > rcfg.max_stuck_events:
                return StepOutput(stop, results=[self._finish(
                    ABORTED, f"stuck {g.stuck_events} times", t_s, (x, y))])  # fmt: skip
            self._mark_ahead(x, y, yaw)
            g.replans += 1
        start = self._start_cell(robot)
        if start is None:
            return StepOutput(stop, results=[self._finish(
                ABORTED, "robot is inside an obstacle with no free cell nearby", t_s, (x, y))])  # fmt: skip
        new_path = None
        if not g.planned or self._costs_changed:
            # The planned cell is the goal's, or a free one within the goal tolerance when the
            # goal is too close to an obstacle; re-chosen as the map changes.
            cell = self._goal_cell(g)
            if not g.planned or cell != g.plan_cell:
                self.planner.set_goal(cell, start)
                g.planned, g.plan_cell = True, cell
                self._costs_changed = True
        self.planner.set_start(start)
        if self._costs_changed or g.path_cells is None or tuple(g.path_cells[0]) != start:
            res = self.planner.plan()
            self.last_plan_expansions = res.expansions
            if self._costs_changed and g.path_cells is not None and res.expansions > 0:
                g.replans += 1
            self._costs_changed = False
            rcfg = self.cfg.recovery
            if (res.status == UNREACHABLE and not g.narrow and rcfg.narrow_passage_retry
                    and rcfg.narrow_safety_margin_m < self.cfg.costmap.safety_margin_m):  # fmt: skip
                # once per goal: the same goal with the narrow-passage margin (next cycle)
                g.narrow, g.planned, g.path_cells = True, False, None
                g.replans += 1
                self._set_narrow(True)
                return StepOutput(stop)
            if res.status == UNREACHABLE:
                near = None
                if res.nearest is not None:
                    near = tuple(float(v) for v in cm.cell_to_world(np.array([res.nearest]))[0])
                return StepOutput(stop, results=[self._finish(
                    UNREACHABLE, "no path to the goal", t_s, (x, y), near)])  # fmt: skip
            if res.status == BUDGET:
                return StepOutput(stop, results=[self._finish(
                    ABORTED, "planner expansion cap reached", t_s, (x, y))])  # fmt: skip
            steps = np.diff(res.path, axis=0) if len(res.path) > 1 else np.zeros((0, 2))
            path_m = float(np.hypot(steps[:, 0], steps[:, 1]).sum()) * cm.resolution_m
            if g.first_path_m is None:
                g.first_path_m = path_m
            if g.distance_m + path_m > g.path_limit_m:
                kind = "a local goal" if g.source == rcfg.local_goal_source else "its distance"
                return StepOutput(stop, results=[self._finish(UNREACHABLE,
                    f"path too long for {kind}: {g.distance_m:.1f} m driven + "
                    f"{path_m:.1f} m planned > {g.path_limit_m:.1f} m", t_s, (x, y))])  # fmt: skip
            limit = rcfg.goal_path_factor * g.first_path_m + rcfg.goal_path_extra_m
            if rcfg.goal_path_factor > 0 and g.distance_m + path_m > limit:
                return StepOutput(stop, results=[self._finish(ABORTED,
                    f"no progress: {g.distance_m:.1f} m driven + {path_m:.1f} m planned > "
                    f"{limit:.1f} m ({rcfg.goal_path_factor:g} × the first plan's "
                    f"{g.first_path_m:.1f} m + {rcfg.goal_path_extra_m:g} m)", t_s, (x, y))])  # fmt: skip
            # Progress along the same route (the new path is a suffix of the old) is no change:
            # the follower keeps its path and nothing is republished.
            old = g.path_cells
            changed = (
                old is None
                or len(res.path) > len(old)
                or not np.array_equal(old[len(old) - len(res.path) :], res.path)
            )
            g.path_cells = res.path
            if changed:
                path_xy = cm.cell_to_world(res.path)
                if g.plan_cell == cm.world_to_cell(g.x, g.y):
                    path_xy[-1] = (g.x, g.y)  # the goal itself lies in the last (free) cell
                if start != robot:
                    path_xy = np.vstack([[x, y], path_xy])
                self.follower.set_path(path_xy)
                new_path = path_xy
        cmd = self.follower.command(x, y, yaw, g.yaw, (g.x, g.y), aligning=g.phase == "align")
        g.phase = cmd.phase
        g.history.append((t_s, x, y, yaw, cmd.linear_mps != 0.0 or cmd.angular_radps != 0.0))
        if cmd.phase == "arrived":
            return StepOutput(Command(0.0, 0.0, "arrived"), new_path,
                              [self._finish(SUCCEEDED, "arrived", t_s, (x, y))])  # fmt: skip
        return StepOutput(cmd, new_path)

    # ---------------------------------------------------------------- helpers
    def _account_motion(self, g: _Goal, x: float, y: float, yaw: float) -> None:
        if g.last_pose is not None:
            lx, ly, lyaw = g.last_pose
            ds = math.hypot(x - lx, y - ly)
            dyaw = wrap_angle(yaw - lyaw)
            g.distance_m += ds
            if g.phase != "align":  # the final alignment is not a PCP turn (like look-around)
                g.turns.add(ds, dyaw)
        g.last_pose = (x, y, yaw)

    def _stuck(self, g: _Goal, x, y, yaw, t_s) -> bool:
        rc = self.cfg.recovery
        h = g.history
        while h and t_s - h[0][0] > rc.stuck_window_s:
            h.popleft()
        if not h or t_s - h[0][0] < 0.9 * rc.stuck_window_s or not all(e[4] for e in h):
            return False
        t0, x0, y0, yaw0, _ = h[0]
        moved = math.hypot(x - x0, y - y0)
        turned = max(abs(wrap_angle(e[3] - yaw0)) for e in h)
        return moved < rc.stuck_distance_m and turned < rc.stuck_yaw_rad

    def _mark_ahead(self, x: float, y: float, yaw: float) -> None:
        rc = self.cfg.recovery
        cm = self.costmap
        res = cm.resolution_m
        ahead = self.cfg.costmap.robot_radius_m + rc.stuck_patch_ahead_m
        half = rc.stuck_patch_width_m / 2
        pts = []
        for a in np.arange(ahead, ahead + 2 * res + 1e-9, res / 2):
            for b in np.arange(-half, half + 1e-9, res / 2):
                pts.append((x + a * math.cos(yaw) - b * math.sin(yaw),
                            y + a * math.sin(yaw) + b * math.cos(yaw)))  # fmt: skip
        rc_cells = cm.grid.world_to_cell(np.array(pts))
        rows, cols = cm.add_obstacles(rc_cells[:, 0], rc_cells[:, 1])
        if len(rows):
            self.planner.update_cells(rows, cols, cm.pen[rows, cols])
            self._costs_changed = True

    def _goal_cell(self, g: _Goal) -> tuple[int, int]:
        cell = self.costmap.world_to_cell(g.x, g.y)
        if self.costmap.is_obstacle(cell):
            return cell  # an obstacle is never "nearly" a goal: plan it, report unreachable
        near = self._nearest_unblocked(cell, self.cfg.planner.goal_tolerance_m)
        return cell if near is None else near

    def _start_cell(self, robot: tuple[int, int]) -> tuple[int, int] | None:
        """The robot's cell, or the nearest unblocked cell within the escape radius."""
        return self._nearest_unblocked(robot, self.cfg.planner.escape_radius_m)

    def _nearest_unblocked(self, cell, radius_m: float) -> tuple[int, int] | None:
        pen = self.costmap.pen
        if np.isfinite(pen[cell]):
            return cell
        robot = cell
        res = self.costmap.resolution_m
        rad = int(math.floor(radius_m / res))
        r0, c0 = max(0, robot[0] - rad), max(0, robot[1] - rad)
        win = pen[r0 : robot[0] + rad + 1, c0 : robot[1] + rad + 1]
        rr, cc = np.nonzero(np.isfinite(win))
        if len(rr) == 0:
            return None
        d2 = (rr + r0 - robot[0]) ** 2 + (cc + c0 - robot[1]) ** 2
        k = int(np.argmin(d2))
        if d2[k] > rad * rad:
            return None
        return (int(rr[k] + r0), int(cc[k] + c0))

    def _finish(self, status, reason, t_s, final_xy=None, nearest=None) -> NavResult:
        g = self.goal
        self.goal = None
        self._set_narrow(False)
        self.follower.set_path(np.zeros((0, 2)))
        r = NavResult(
            goal_id=g.goal_id, source=g.source, status=status, reason=reason,
            goal_xy=(g.x, g.y), final_xy=final_xy, distance_m=round(g.distance_m, 4),
            turns_left=g.turns.left, turns_right=g.turns.right, replans=g.replans,
            stuck_events=g.stuck_events, collisions=g.collisions,
            duration_s=round(t_s - g.t0, 4),
            nearest_reachable_xy=nearest, narrow_passage=g.narrow,
        )  # fmt: skip
        self.last_result = r
        return r

    def status(self) -> dict:
        """State for /diagnostics."""
        g = self.goal
        out = {
            "state": "idle" if g is None else g.phase,
            "map": "none"
            if self.costmap is None
            else f"{self.costmap.shape[1]}x{self.costmap.shape[0]}",
            "last_plan_expansions": self.last_plan_expansions,
        }
        if g is not None:
            out.update(goal_id=g.goal_id, source=g.source, goal_xy=(g.x, g.y),
                       distance_m=round(g.distance_m, 3), replans=g.replans,
                       turns_left=g.turns.left, turns_right=g.turns.right)  # fmt: skip
        if self.last_result is not None:
            out["last_result"] = self.last_result.to_dict()
        return out
