"""The decision-level scanning environment, fast backend: one step = one global goal.

gymnasium-style: ``obs = env.reset()``, ``out = env.step(goal_xy)`` with ``out.obs``,
``out.reward``, ``out.terminated``, ``out.truncated``, ``out.info``. The observation is the
:class:`~.interface.GlobalObservation` every global policy takes (occupancy grid, pose, the
quality map's policy input, failed goals), so a policy runs unchanged here, in the in-process
runner and in the node.

A step (backend of :class:`~.view_table.ViewTable`): the goal snaps to the nearest reachable
lattice node; the robot follows the shortest lattice path (the navigator's geodesic on the
reachable floor), turning in place through the 45° headings where the path bends; every
(node, heading) it passes adds its precomputed view to a real
:class:`~scanbot_perception.core.quality_map.QualityMap` and marks the GT surface samples it
sees. Nothing is rendered, so a step costs milliseconds (the frontier search on the 0.05 m
grid dominates).

Rewards (``reward``): 'coverage' (default) r = −(1 − SC)·Δd / budget, with SC the seen share
of the GT surface area: over an episode the rewards sum to −(1 − AUC of SC against distance),
the area the evaluation reports; when the episode ends before the budget the rest of the budget
is charged at the final SC. 'paper': the reference's 0.1·ΔQ + 0.05·ΔE − 0.01·Δslack (0.5 m
moves) − 0.01·(goal-to-arrival distance) (reference-facts §2.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse.csgraph import dijkstra

from scanbot_global_planner.core.aux_labels import QualityIncrease, lattice_turns
from scanbot_global_planner.core.interface import GlobalObservation, observation_of_map
from scanbot_global_planner.core.view_table import ViewTable
from scanbot_perception.core.quality_map import EXPLORATION, QUALITY0, FrameStats, FrameUpdate

REWARDS = ("coverage", "paper")
_NO_STATS = FrameStats(0, 0, 0, 0)


@dataclass(frozen=True)
class DecisionEnvConfig:
    max_distance_m: float = 150.0
    """Distance budget (the split's evaluation budget: small 150 m)."""
    max_decisions: int = 100
    """Global decisions per episode (the evaluation's ``max_rois``)."""
    reward: str = "coverage"
    look_around: bool = True
    """Start with a 360° turn (all headings at the start node), as the mission does."""
    goal_snap_m: float = 0.75
    """A goal farther than this from every reachable lattice node fails (no motion)."""
    aux_labels: bool = True
    """Each step's ``info`` carries the auxiliary tasks' labels (``turns_left``,
    ``turns_right``, ``quality_increase_ratio``; 1–13 % of a step, docs/benchmarks.md): PPO's
    rollouts need them, validation and DAgger leave them out."""

    def __post_init__(self):
        if self.reward not in REWARDS:
            raise ValueError(f"reward: one of {REWARDS}, got {self.reward!r}")
        if not (self.max_distance_m > 0 and self.max_decisions >= 1 and self.goal_snap_m > 0):
            raise ValueError("need max_distance_m > 0, max_decisions ≥ 1, goal_snap_m > 0")


@dataclass
class DecisionStep:
    obs: GlobalObservation
    reward: float
    terminated: bool
    truncated: bool
    info: dict = field(default_factory=dict)


def heading_bin(d_row: int, d_col: int, headings: int) -> int:
    """The view heading (0 = +x, counter-clockwise) of a lattice move (rows = +y)."""
    return int(round(math.atan2(d_row, d_col) / (2 * math.pi / headings))) % headings


def lattice_motion(
    table: ViewTable, node: int, heading: int, goal_node: int, dist: np.ndarray, pred: np.ndarray
) -> tuple[list[tuple[int, int]], list[float], float] | None:
    """The (node, heading) views of the shortest lattice path from (``node``, ``heading``) to
    ``goal_node`` (``dist``, ``pred``: the lattice's Dijkstra from ``node``), the distance
    travelled before each view, and the path length; None when unreachable. The robot turns in
    place through the intermediate headings where the path bends."""
    if not np.isfinite(dist[goal_node]):
        return None
    path = [goal_node]
    while path[-1] != node:
        path.append(int(pred[path[-1]]))
    path.reverse()
    H = table.headings
    views, before = [], []
    h, d = heading, 0.0
    for a, b in zip(path[:-1], path[1:], strict=True):
        dc, dr = np.rint((table.node_xy[b] - table.node_xy[a]) / table.cfg.lattice_m).astype(int)
        target = heading_bin(int(dr), int(dc), H)
        turn = (target - h) % H
        sgn = 1 if turn <= H // 2 else -1
        while h != target:
            h = (h + sgn) % H
            views.append((a, h))
            before.append(d)
        d += math.hypot(dr, dc) * table.cfg.lattice_m
        views.append((b, h))
        before.append(d)
    return views, before, float(dist[goal_node])


def path_samples(table: ViewTable, views) -> np.ndarray:
    """The GT surface samples (sorted, unique) any of the (node, heading) ``views`` sees."""
    idx = [table.view_samples(v, h) for v, h in views]
    return np.unique(np.concatenate(idx)) if idx else np.zeros(0, np.int64)


class FastDecisionEnv:
    """One scene's decision-level environment over its :class:`ViewTable`."""

    def __init__(self, table: ViewTable, cfg: DecisionEnvConfig | None = None):
        self.table = table
        self.cfg = cfg or DecisionEnvConfig()
        self.total_w = float(table.sample_w.sum())
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self, seed: int | None = None, random_start: bool = False) -> GlobalObservation:
        """An empty map and the scene's start pose, or with ``random_start`` a lattice node and
        heading drawn with ``seed`` (training diversity; evaluation always uses the start)."""
        t = self.table
        start, heading = t.start_node, 0
        if random_start:
            rng = np.random.default_rng(seed)
            start, heading = int(rng.integers(t.num_nodes)), int(rng.integers(t.headings))
        self.qmap = t.new_quality_map()
        self.seen = np.zeros(len(t.sample_w), bool)
        self.seen_w = 0.0
        self.node = start
        self.heading = heading
        self.distance_m = 0.0
        self.rotation_rad = 0.0
        self.decisions = 0
        self.failed_goals: list[tuple[float, float]] = []
        self.previous_goal: tuple[float, float] | None = None
        self.curve: list[tuple[float, float]] = []  # (distance, SC) after every view
        self.done = False
        self._paths = None  # (node, distances, predecessors) of the lattice from that node
        self._apply(self.node, self.heading)
        if self.cfg.look_around:
            for k in range(1, t.headings + 1):
                self._apply(self.node, (heading + k) % t.headings)
            self.rotation_rad += 2 * math.pi
        self.curve.append((0.0, self.sc))
        return self.observe()

    @property
    def sc(self) -> float:
        """Seen share of the GT surface area (the SC proxy)."""
        return self.seen_w / self.total_w if self.total_w > 0 else 0.0

    def pose(self) -> tuple[float, float, float]:
        x, y = self.table.node_xy[self.node]
        return float(x), float(y), 2 * math.pi * self.heading / self.table.headings

    def observe(self) -> GlobalObservation:
        q = self.qmap
        x, y, yaw = self.pose()
        return observation_of_map(q, (x, y, yaw), tuple(self.failed_goals))

    def explored_cells(self) -> int:
        return int((self.qmap.layers[EXPLORATION] > 0).sum())

    # ------------------------------------------------------------------ motion

    def _apply(self, node: int, heading: int, spr: QualityIncrease | None = None) -> None:
        t = self.table
        flat, value = t.view(node, heading)
        if spr is not None:
            spr.before_frame(flat, value)
        cell = t.view_cell(node, heading)
        n = self.qmap.n
        inside = 0 <= cell[0] < n and 0 <= cell[1] < n
        x, y = t.node_xy[node]
        yaw = 2 * math.pi * heading / t.headings
        self.qmap.apply(FrameUpdate(cell if inside else None, cell, flat.astype(np.int64),
                                    value.astype(np.float32), _NO_STATS,
                                    (float(x), float(y), yaw)))  # fmt: skip
        s = t.view_samples(node, heading)
        new = s[~self.seen[s]]
        if len(new):
            self.seen[new] = True
            self.seen_w += float(t.sample_w[new].sum())
        self.heading = heading

    def motion(self, goal_node: int) -> tuple[list[tuple[int, int]], list[float], float] | None:
        """The (node, heading) views of the path to ``goal_node`` in order, the distance
        travelled before each, and the path length; None when unreachable."""
        if self._paths is None or self._paths[0] != self.node:  # once per state, not per peek
            d, p = dijkstra(self.table.graph, indices=self.node, return_predecessors=True)
            self._paths = (self.node, d, p)
        _, dist, pred = self._paths
        return lattice_motion(self.table, self.node, self.heading, goal_node, dist, pred)

    def snap(self, goal_xy) -> int | None:
        k = self.table.nearest_node(goal_xy)
        gap = math.dist(self.table.node_xy[k], goal_xy[:2])
        return k if gap <= self.cfg.goal_snap_m else None

    def peek_gain(self, goal_xy) -> tuple[float, float] | None:
        """(new GT surface area seen, path length) of going to ``goal_xy``, without going:
        the privileged teacher's lookahead. None when the goal fails."""
        node = self.snap(goal_xy)
        if node is None:
            return None
        m = self.motion(node)
        if m is None:
            return None
        views, _, length = m
        s = path_samples(self.table, views)
        s = s[~self.seen[s]]
        return float(self.table.sample_w[s].sum()), length

    # ------------------------------------------------------------------ step

    def step(self, goal_xy) -> DecisionStep:
        if self.done:
            raise RuntimeError("step() after the episode ended: call reset()")
        cfg = self.cfg
        budget = cfg.max_distance_m
        self.decisions += 1
        goal_xy = (float(goal_xy[0]), float(goal_xy[1]))
        self.previous_goal = goal_xy
        sc0, d0 = self.sc, self.distance_m
        quality = range(QUALITY0, QUALITY0 + self.qmap.cfg.num_direction_bins)
        if cfg.reward == "paper":  # whole-map sums: only this reward needs them
            q0 = float(self.qmap.layers[quality.start : quality.stop].sum())
            e0 = self.explored_cells()
        node = self.snap(goal_xy)
        m = None if node is None else self.motion(node)
        reward = 0.0
        truncated = False
        reached = m is not None
        spr = QualityIncrease(self.qmap.layers, quality) if cfg.aux_labels else None
        turns = (0, 0)
        if m is None:
            self.failed_goals.append(goal_xy)
        else:
            views, before, _ = m
            h0 = heading0 = self.heading
            done = 0
            for (v, h), d in zip(views, before, strict=True):
                if d0 + d > budget:
                    truncated = True
                    break
                seg = d0 + d - self.distance_m
                if cfg.reward == "coverage":
                    reward -= (1.0 - self.sc) * seg / budget
                self.distance_m = d0 + d
                turn = (h - h0) % self.table.headings
                self.rotation_rad += min(turn, self.table.headings - turn) * (
                    2 * math.pi / self.table.headings
                )
                h0 = h
                self._apply(v, h, spr)
                self.node = v
                self.curve.append((self.distance_m, self.sc))
                done += 1
            if cfg.aux_labels:
                turns = lattice_turns(views[:done], before[:done], heading0, self.table.headings)
            if truncated:  # the budget ends on the way: charge the rest at the current SC
                if cfg.reward == "coverage":
                    reward -= (1.0 - self.sc) * (budget - self.distance_m) / budget
                self.distance_m = budget
        if self.decisions >= cfg.max_decisions:
            truncated = True
        if cfg.reward == "paper":
            cell2 = self.qmap.cfg.cell_size_m**2
            dq = float(self.qmap.layers[quality.start : quality.stop].sum()) - q0
            de = (self.explored_cells() - e0) * cell2
            moves = (self.distance_m - d0) / 0.5
            gap = math.dist(self.table.node_xy[self.node], goal_xy)
            reward = 0.1 * dq * cell2 + 0.05 * de - 0.01 * moves - 0.01 * gap
        self.done = truncated
        info = {
            "reached": reached,
            "sc": self.sc,
            "sc_gain": self.sc - sc0,
            "distance_m": self.distance_m,
            "step_m": self.distance_m - d0,
        }
        if spr is not None:  # the auxiliary tasks' labels (core/aux_labels.py)
            info.update(turns_left=turns[0], turns_right=turns[1],
                        quality_increase_ratio=spr.ratio())  # fmt: skip
        return DecisionStep(self.observe(), reward, False, truncated, info)

    def finish(self) -> float:
        """End the episode early (the policy has no goal left); returns the terminal reward
        ('coverage': the rest of the budget charged at the final SC)."""
        self.done = True
        if self.cfg.reward != "coverage":
            return 0.0
        rest = max(0.0, self.cfg.max_distance_m - self.distance_m)
        return -(1.0 - self.sc) * rest / self.cfg.max_distance_m

    def auc(self) -> float:
        """Area under SC against distance up to the budget (the SC proxy; step-held)."""
        budget = self.cfg.max_distance_m
        area, last_d, last_sc = 0.0, 0.0, 0.0
        for d, sc in self.curve:
            area += last_sc * (min(d, budget) - last_d)
            last_d, last_sc = min(d, budget), sc
        area += last_sc * (budget - last_d)
        return area / budget

    def distance_to(self, sc: float) -> float | None:
        """Distance travelled when the SC proxy first reached ``sc``; None if it never did
        within the budget."""
        for d, v in self.curve:
            if d > self.cfg.max_distance_m:
                break
            if v >= sc:
                return float(d)
        return None
