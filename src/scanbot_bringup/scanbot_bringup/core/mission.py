"""The scanning mission as an explicit state machine (paper §3, architecture §1).

The machine decides *what to do next*; it never computes a plan itself. Whoever drives it — the
in-process runner or the ROS nodes — performs the returned :class:`Command` and reports back with
the matching ``on_*`` call. That keeps one mission logic for the evaluation and the ROS graph.

States and transitions::

    IDLE --start--> LOOK_AROUND --done--> SELECT_ROI
    SELECT_ROI --roi--> TRAVEL_TO_ROI --arrived/failed--> SELECT_NBV
    SELECT_ROI --none--> FINISHED(no_reachable_goal)
    SELECT_NBV --nbv--> TRAVEL_TO_NBV --arrived/failed--> SELECT_NBV
    SELECT_NBV --stop (or NBV budget per ROI spent)--> SELECT_ROI
    any --budget spent / coverage reached / abort--> FINISHED(reason)

A ROI the navigator cannot reach is remembered (so the global policy can blacklist it) and the
mission goes back to SELECT_ROI; after ``max_consecutive_failures`` failed goals in a row it
ends with ``no_reachable_goal``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field


class State(enum.Enum):
    IDLE = "idle"
    LOOK_AROUND = "look_around"
    SELECT_ROI = "select_roi"
    TRAVEL_TO_ROI = "travel_to_roi"
    SELECT_NBV = "select_nbv"
    TRAVEL_TO_NBV = "travel_to_nbv"
    FINISHED = "finished"


class Termination(enum.Enum):
    COVERAGE_REACHED = "coverage_reached"
    BUDGET_SPENT = "budget_spent"
    NO_REACHABLE_GOAL = "no_reachable_goal"
    ABORTED = "aborted"


class CommandKind(enum.Enum):
    LOOK_AROUND = "look_around"
    REQUEST_ROI = "request_roi"
    NAVIGATE = "navigate"
    REQUEST_NBV = "request_nbv"
    FINISH = "finish"


@dataclass(frozen=True)
class Command:
    """What the driver must do next. ``goal``: (x, y, yaw or NaN) in the map frame."""

    kind: CommandKind
    goal: tuple[float, float, float] | None = None
    goal_kind: str = ""  # "roi" | "nbv"
    reason: Termination | None = None


@dataclass(frozen=True)
class MissionConfig:
    max_rois: int = 100
    """Global steps before the budget is spent (the reference evaluates 100)."""
    max_nbvs_per_roi: int = 8
    """Local steps in one ROI before the mission returns to the global policy."""
    max_distance_m: float = math.inf
    """Distance budget; inf = none."""
    max_time_s: float = math.inf
    """Mission time budget (simulated or wall, whatever the driver reports); inf = none."""
    coverage_target: float = math.inf
    """Stop when the driver reports coverage ≥ this (e.g. an online explored fraction)."""
    max_consecutive_failures: int = 5
    """Unreachable/aborted goals in a row before giving up."""
    look_around: bool = True
    """Start with a 360° turn in place (the reference's 18 × 20° look-around)."""

    def __post_init__(self):
        if self.max_rois < 1 or self.max_nbvs_per_roi < 0 or self.max_consecutive_failures < 1:
            raise ValueError("max_rois ≥ 1, max_nbvs_per_roi ≥ 0, max_consecutive_failures ≥ 1")
        for name in ("max_distance_m", "max_time_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")


@dataclass
class MissionStats:
    rois: int = 0
    nbvs: int = 0
    failed_goals: int = 0
    distance_m: float = 0.0
    time_s: float = 0.0
    coverage: float = 0.0
    failed_goal_xy: list = field(default_factory=list)


class Mission:
    """Drive with :meth:`start`, then feed back each command's outcome."""

    def __init__(self, cfg: MissionConfig | None = None):
        self.cfg = cfg or MissionConfig()
        self.state = State.IDLE
        self.termination: Termination | None = None
        self.detail = ""
        self.stats = MissionStats()
        self._nbvs_in_roi = 0
        self._consecutive_failures = 0

    # -------------------------------------------------------------- driver calls

    def start(self) -> Command:
        self._expect(State.IDLE)
        if self.cfg.look_around:
            self.state = State.LOOK_AROUND
            return Command(CommandKind.LOOK_AROUND)
        return self._to_select_roi()

    def on_look_around_done(self) -> Command:
        self._expect(State.LOOK_AROUND)
        return self._check_budget() or self._to_select_roi()

    def on_roi(self, goal_xy: tuple[float, float] | None) -> Command:
        """The global policy's answer; None = nothing left to explore or scan."""
        self._expect(State.SELECT_ROI)
        if goal_xy is None:
            return self._finish(Termination.NO_REACHABLE_GOAL, "global policy has no goal left")
        if self.stats.rois >= self.cfg.max_rois:
            return self._finish(Termination.BUDGET_SPENT, f"{self.cfg.max_rois} ROIs")
        self.stats.rois += 1
        self._nbvs_in_roi = 0
        self.state = State.TRAVEL_TO_ROI
        return Command(CommandKind.NAVIGATE, (goal_xy[0], goal_xy[1], math.nan), "roi")

    def on_nbv(self, goal: tuple[float, float, float] | None) -> Command:
        """The local policy's answer; None = STOP (this ROI is done)."""
        self._expect(State.SELECT_NBV)
        if goal is None or self._nbvs_in_roi >= self.cfg.max_nbvs_per_roi:
            return self._to_select_roi()
        self.stats.nbvs += 1
        self._nbvs_in_roi += 1
        self.state = State.TRAVEL_TO_NBV
        return Command(CommandKind.NAVIGATE, tuple(goal), "nbv")

    def on_navigation_result(self, succeeded: bool, goal_xy=None, reason: str = "") -> Command:
        """The navigator finished the current goal (arrived, or unreachable/aborted)."""
        if self.state not in (State.TRAVEL_TO_ROI, State.TRAVEL_TO_NBV):
            raise RuntimeError(f"navigation result in state {self.state.value}")
        was_roi = self.state is State.TRAVEL_TO_ROI
        if succeeded:
            self._consecutive_failures = 0
        else:
            self.stats.failed_goals += 1
            self._consecutive_failures += 1
            if goal_xy is not None:
                self.stats.failed_goal_xy.append((float(goal_xy[0]), float(goal_xy[1])))
            if self._consecutive_failures >= self.cfg.max_consecutive_failures:
                return self._finish(
                    Termination.NO_REACHABLE_GOAL,
                    f"{self._consecutive_failures} goals in a row failed ({reason})",
                )
        budget = self._check_budget()
        if budget:
            return budget
        if was_roi and not succeeded:
            return self._to_select_roi()  # never scan around a ROI we did not reach
        if self._nbvs_in_roi >= self.cfg.max_nbvs_per_roi:
            # this ROI's NBV budget is spent: do not ask the local policy for a view we would
            # not take (its answer may have side effects: a node publishes the goal at once, a
            # policy remembers the view as taken)
            return self._to_select_roi()
        self.state = State.SELECT_NBV
        return Command(CommandKind.REQUEST_NBV)

    def on_progress(
        self, distance_m: float, time_s: float, coverage: float = 0.0
    ) -> Command | None:
        """Report odometry/time/coverage at any time; returns FINISH when a budget is spent."""
        self.stats.distance_m, self.stats.time_s, self.stats.coverage = (
            distance_m,
            time_s,
            coverage,
        )
        if self.state in (State.IDLE, State.FINISHED):
            return None
        return self._check_budget()

    def abort(self, why: str) -> Command:
        return self._finish(Termination.ABORTED, why)

    # -------------------------------------------------------------- internals

    @property
    def finished(self) -> bool:
        return self.state is State.FINISHED

    def _check_budget(self) -> Command | None:
        s, c = self.stats, self.cfg
        if s.coverage >= c.coverage_target:
            return self._finish(Termination.COVERAGE_REACHED, f"coverage {s.coverage:.3f}")
        if s.distance_m >= c.max_distance_m:
            return self._finish(Termination.BUDGET_SPENT, f"distance {s.distance_m:.1f} m")
        if s.time_s >= c.max_time_s:
            return self._finish(Termination.BUDGET_SPENT, f"time {s.time_s:.0f} s")
        return None

    def _to_select_roi(self) -> Command:
        if self.stats.rois >= self.cfg.max_rois:
            return self._finish(Termination.BUDGET_SPENT, f"{self.cfg.max_rois} ROIs")
        self.state = State.SELECT_ROI
        return Command(CommandKind.REQUEST_ROI)

    def _finish(self, reason: Termination, detail: str) -> Command:
        self.state = State.FINISHED
        self.termination, self.detail = reason, detail
        return Command(CommandKind.FINISH, reason=reason)

    def _expect(self, state: State) -> None:
        if self.state is not state:
            raise RuntimeError(f"mission is in state {self.state.value}, expected {state.value}")


#: Values of a navigation result's ``status`` (the navigator's NavResult).
NAV_STATUSES = ("succeeded", "unreachable", "aborted")


def parse_navigation_result(text: str) -> dict:
    """A navigator result (``/scanbot/navigation_result`` JSON) checked for what the mission
    reads: an object with ``source`` and ``status`` strings (status one of
    :data:`NAV_STATUSES`), an optional ``reason`` string and an optional ``goal_xy`` of two
    finite numbers. ValueError names the first problem."""
    import json

    try:
        d = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ValueError(f"navigation result: not JSON ({exc})") from None
    if not isinstance(d, dict):
        raise ValueError(f"navigation result: a JSON object expected, got {type(d).__name__}")
    for key in ("source", "status"):
        if not isinstance(d.get(key), str):
            raise ValueError(f"navigation result: {key!r} must be a string")
    if d["status"] not in NAV_STATUSES:
        raise ValueError(f"navigation result: status {d['status']!r} not in {NAV_STATUSES}")
    if "reason" in d and not isinstance(d["reason"], str):
        raise ValueError("navigation result: 'reason' must be a string")
    g = d.get("goal_xy")
    if g is not None:
        ok = (
            isinstance(g, list)
            and len(g) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in g)
            and all(math.isfinite(v) for v in g)
        )
        if not ok:
            raise ValueError("navigation result: 'goal_xy' must be two finite numbers")
    return d
