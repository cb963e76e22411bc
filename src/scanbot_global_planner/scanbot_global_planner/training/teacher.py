"""The privileged teacher: a GT-greedy lookahead over the same candidates the learner sees.

For each candidate goal the fast environment reports, without moving, the GT surface area the
robot would newly see on its way there and the path length (:meth:`FastDecisionEnv.peek_gain`).
The teacher's value of a candidate is the gain rate ``gain / (length + lambda_m)`` — area per
metre, with ``lambda_m`` charging every goal a fixed overhead so a far, rich goal is not always
beaten by a near crumb. Its choice is the best value; its soft target for imitation is a
softmax of the values scaled by the best one (``temperature``), which also tells the learner
how much worse the other candidates are.

With ``lookahead = 2`` a candidate's value is the best gain rate of going there and then on to
one of the other candidates (or stopping there): ``(g_k + g_kj) / (l_k + l_kj + 2·lambda_m)``,
the second gain counting only what the first leg has not seen — a goal that opens a rich
follow-up is no longer beaten by a crumb next to the robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import dijkstra

from scanbot_global_planner.core.candidates import Candidates
from scanbot_global_planner.core.decision_env import (
    FastDecisionEnv,
    lattice_motion,
    path_samples,
)


@dataclass(frozen=True)
class TeacherConfig:
    lambda_m: float = 1.0
    temperature: float = 0.1
    lookahead: int = 1
    """Goals looked ahead: 1 (the gain rate of each candidate) or 2 (and then the best next)."""

    def __post_init__(self):
        if not (self.lambda_m >= 0 and self.temperature > 0):
            raise ValueError("TeacherConfig: lambda_m ≥ 0 and temperature > 0")
        if self.lookahead not in (1, 2):
            raise ValueError(f"TeacherConfig: lookahead 1 or 2, got {self.lookahead}")


def teacher_values(env: FastDecisionEnv, cands: Candidates, cfg: TeacherConfig) -> np.ndarray:
    """(K,) gain rate (m² of GT surface per metre) of each candidate; −inf for padding and for
    goals the robot cannot reach. Ties (no gain anywhere) go to the shortest path."""
    if cfg.lookahead == 2:
        return _two_step_values(env, cands, cfg)
    v = np.full(len(cands.mask), -np.inf)
    for k in np.flatnonzero(cands.mask):
        g = env.peek_gain(cands.xy[k])
        if g is None:
            continue
        gain, length = g
        v[k] = gain / (length + cfg.lambda_m) - 1e-6 * length
    return v


def teacher_target(values: np.ndarray, cfg: TeacherConfig) -> np.ndarray | None:
    """(K,) float32 soft target from :func:`teacher_values`; None when no candidate is
    reachable."""
    ok = np.isfinite(values)
    if not ok.any():
        return None
    best = values[ok].max()
    scale = best if best > 1e-9 else 1.0
    z = np.where(ok, (values - best) / (abs(scale) * cfg.temperature), -np.inf)
    p = np.exp(z - z[ok].max())
    p[~ok] = 0.0
    return (p / p.sum()).astype(np.float32)


def _two_step_values(env: FastDecisionEnv, cands: Candidates, cfg: TeacherConfig) -> np.ndarray:
    t, lam = env.table, cfg.lambda_m
    first = {}  # candidate → (node, heading on arrival, new samples, gain, length)
    for k in np.flatnonzero(cands.mask):
        node = env.snap(cands.xy[k])
        m = None if node is None else env.motion(node)
        if m is None:
            continue
        views, _, length = m
        s = path_samples(t, views)
        s = s[~env.seen[s]]
        first[int(k)] = (node, views[-1][1] if views else env.heading, s,
                         float(t.sample_w[s].sum()), length)  # fmt: skip
    v = np.full(len(cands.mask), -np.inf)
    for k, (node, heading, s, gain, length) in first.items():
        best = gain / (length + lam)
        dist, pred = dijkstra(t.graph, indices=node, return_predecessors=True)
        seen = env.seen.copy()
        seen[s] = True
        for j, (node_j, *_rest) in first.items():
            if j == k:
                continue
            m = lattice_motion(t, node, heading, node_j, dist, pred)
            if m is None:
                continue
            s2 = path_samples(t, m[0])
            gain2 = float(t.sample_w[s2[~seen[s2]]].sum())
            best = max(best, (gain + gain2) / (length + m[2] + 2 * lam))
        v[k] = best - 1e-6 * length
    return v


class TrackedTeacherPolicy:
    """The privileged teacher as a :class:`~..core.interface.GlobalPolicy` for the real
    pipeline (diagnostics: how much of the teacher's margin survives the transfer).

    It keeps a :class:`FastDecisionEnv` of the scene's view table in step with the robot:
    before each decision every pose the robot passed since the last one (``trajectory()``, the
    ground-truth (x, y, yaw) list the runner records per frame) marks the samples of its
    nearest lattice view as seen, and the lattice robot is placed at the current pose; then it
    scores the candidates the learner would see (``prepare``: the learned policy's observation
    preparation) with :func:`teacher_values` and takes the best. Privileged: it reads the GT
    through the view table, so it is a yardstick, never a deployable method.
    """

    name = "teacher"

    def __init__(self, env: FastDecisionEnv, cfg: TeacherConfig, candidates, trajectory, prepare):
        self.env, self.cfg, self.ccfg = env, cfg, candidates
        self.trajectory, self.prepare = trajectory, prepare
        self.reset(0)

    def reset(self, seed: int) -> None:
        self.env.reset()  # the env's own start look-around is replaced by the real poses below
        self.env.seen[:] = False
        self.env.seen_w = 0.0
        self.visited: list[tuple[float, float]] = []
        self._k = 0

    def _view_of(self, x: float, y: float, yaw: float) -> tuple[int, int]:
        H = self.env.table.headings
        h = int(round(yaw / (2 * np.pi / H))) % H
        return self.env.table.nearest_node((x, y)), h

    def sync(self) -> None:
        """Mark what the robot saw since the last call and move the lattice robot to it."""
        poses = self.trajectory()
        for x, y, yaw in poses[self._k :]:
            node, h = self._view_of(x, y, yaw)
            self.env._apply(node, h)
            self.env.node = node
        self._k = len(poses)

    def select(self, obs):
        from scanbot_global_planner.core.candidates import find_candidates
        from scanbot_global_planner.core.interface import RoiGoal

        self.sync()
        obs = self.prepare(obs)
        self.env.node, self.env.heading = self._view_of(*obs.pose_xy_yaw)
        cands = find_candidates(obs, self.ccfg, self.visited)
        if cands.count == 0:
            return None
        v = teacher_values(self.env, cands, self.cfg)
        if not np.isfinite(v).any():
            return None
        k = int(np.argmax(v))
        xy = (float(cands.xy[k, 0]), float(cands.xy[k, 1]))
        self.visited.append(xy)
        return RoiGoal(xy, self.name, float(v[k]), {"index": k, "candidates": cands.count,
                                                    "seen_proxy": self.env.sc})  # fmt: skip
