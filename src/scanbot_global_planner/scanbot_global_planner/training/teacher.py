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

With ``target_sc`` > 0, while the seen share is below it, gains are capped at what the target
still needs and a leg that reaches it is charged only the distance to where it does: the value
is then the rate *to the threshold* — the issue's "GT-greedy lookahead minimising distance to
the coverage threshold" — and the goal that crosses soonest wins (with 'zbuffer' view tables the
proxy reads like the evaluation's SC@5, so 0.7 is its SC ≥ 0.7). Above the target, the plain
rates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import dijkstra

from scanbot_global_planner.core.candidates import Candidates
from scanbot_global_planner.core.decision_env import FastDecisionEnv, lattice_motion


@dataclass(frozen=True)
class TeacherConfig:
    lambda_m: float = 1.0
    temperature: float = 0.1
    lookahead: int = 1
    """Goals looked ahead: 1 (the gain rate of each candidate) or 2 (and then the best next)."""
    target_sc: float = 0.0
    """Seen share below which the rates are rates to this threshold (0 = off)."""

    def __post_init__(self):
        if not (self.lambda_m >= 0 and self.temperature > 0):
            raise ValueError("TeacherConfig: lambda_m ≥ 0 and temperature > 0")
        if not 0.0 <= self.target_sc <= 1.0:
            raise ValueError(f"TeacherConfig: target_sc in [0, 1], got {self.target_sc}")
        if self.lookahead not in (1, 2):
            raise ValueError(f"TeacherConfig: lookahead 1 or 2, got {self.lookahead}")


def teacher_values(env: FastDecisionEnv, cands: Candidates, cfg: TeacherConfig) -> np.ndarray:
    """(K,) gain rate (m² of GT surface per metre) of each candidate; −inf for padding and for
    goals the robot cannot reach. Ties (no gain anywhere) go to the shortest path."""
    if cfg.lookahead == 2:
        return _two_step_values(env, cands, cfg)
    need = _need(env, cfg)  # None: the plain rate (leg_to_target uncapped)
    v = np.full(len(cands.mask), -np.inf)
    for k in np.flatnonzero(cands.mask):
        node = env.snap(cands.xy[k])
        m = None if node is None else env.motion(node)
        if m is None:
            continue
        gain, d, _ = leg_to_target(env.table, m[0], m[1], m[2], env.seen, need)
        v[k] = gain / (d + cfg.lambda_m) - 1e-6 * m[2]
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


def _need(env: FastDecisionEnv, cfg: TeacherConfig) -> float | None:
    """GT surface area (m²) still missing to ``target_sc``; None when the target is off or met."""
    if cfg.target_sc <= 0 or env.sc >= cfg.target_sc:
        return None
    return cfg.target_sc * env.total_w - env.seen_w


def leg_to_target(table, views, before, length, seen, need):
    """(capped gain, distance charged, samples newly seen) of driving ``views`` (with the
    distance before each and the leg's ``length``) from the ``seen`` state: the gain capped at
    ``need`` m² (None = uncapped) and, when the cap is reached, the distance at the view that
    reaches it instead of the whole leg."""
    idx = [table.view_samples(v, h) for v, h in views]
    if not idx:
        return 0.0, float(length), np.zeros(0, np.int64)
    flat = np.concatenate(idx)
    which = np.repeat(np.arange(len(idx)), [len(i) for i in idx])
    new = ~seen[flat]
    flat, which = flat[new], which[new]
    uniq, first = np.unique(flat, return_index=True)
    gain_per_view = np.bincount(which[first], weights=table.sample_w[uniq], minlength=len(idx))
    total = float(gain_per_view.sum())
    if need is None or total < need:
        return total, float(length), uniq
    j = int(np.searchsorted(np.cumsum(gain_per_view), need))
    return float(need), float(before[min(j, len(before) - 1)]), uniq


def _two_step_values(env: FastDecisionEnv, cands: Candidates, cfg: TeacherConfig) -> np.ndarray:
    """Each candidate's best rate of going there and then on to another candidate (or stopping
    there); with ``target_sc`` below the seen share, the legs' gains capped at what the target
    still needs (:func:`leg_to_target`) and a first leg that reaches it charged no second."""
    t, lam, need = env.table, cfg.lambda_m, _need(env, cfg)
    first = {}  # candidate → (node, heading on arrival, new samples, gain, distance, length)
    for k in np.flatnonzero(cands.mask):
        node = env.snap(cands.xy[k])
        m = None if node is None else env.motion(node)
        if m is None:
            continue
        views, before, length = m
        gain, d, s = leg_to_target(t, views, before, length, env.seen, need)
        first[int(k)] = (node, views[-1][1] if views else env.heading, s, gain, d, length)
    v = np.full(len(cands.mask), -np.inf)
    for k, (node, heading, s, gain, d, length) in first.items():
        best = gain / (d + lam)
        if need is None or gain < need:
            dist, pred = dijkstra(t.graph, indices=node, return_predecessors=True)
            seen = env.seen.copy()
            seen[s] = True
            rest = None if need is None else need - gain
            for j, (node_j, *_more) in first.items():
                if j == k:
                    continue
                m = lattice_motion(t, node, heading, node_j, dist, pred)
                if m is None:
                    continue
                g2, d2, _ = leg_to_target(t, m[0], m[1], m[2], seen, rest)
                best = max(best, (gain + g2) / (length + d2 + 2 * lam))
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

    def values(self, obs, cands: Candidates) -> np.ndarray:
        """:func:`teacher_values` of ``cands`` with what the robot has seen so far and the
        lattice robot at ``obs``'s pose."""
        self.sync()
        self.env.node, self.env.heading = self._view_of(*obs.pose_xy_yaw)
        return teacher_values(self.env, cands, self.cfg)

    def select(self, obs):
        from scanbot_global_planner.core.candidates import find_candidates
        from scanbot_global_planner.core.interface import RoiGoal

        obs = self.prepare(obs)
        cands = find_candidates(obs, self.ccfg, self.visited)
        if cands.count == 0:
            return None
        v = self.values(obs, cands)
        if not np.isfinite(v).any():
            return None
        k = int(np.argmax(v))
        xy = (float(cands.xy[k, 0]), float(cands.xy[k, 1]))
        self.visited.append(xy)
        return RoiGoal(xy, self.name, float(v[k]), {"index": k, "candidates": cands.count,
                                                    "seen_proxy": self.env.sc})  # fmt: skip


class DaggerPolicy:
    """DAgger in the real pipeline: a :class:`~..core.interface.GlobalPolicy` whose decisions
    are the learner's, each labelled by the tracked teacher on the same candidates.

    At every decision the learner (a :class:`~..core.learned.LearnedPolicy`) builds its
    candidates and inputs from the real observation and advances its GRU; the
    :class:`TrackedTeacherPolicy` (synced to the robot's poses) scores the same candidates and
    its soft target is recorded with the inputs in ``steps`` — the states the learner meets
    in the pipeline it is judged in, not in the fast environment. The goal is the teacher's
    best with probability ``beta``, else the learner's (sampled from its softmax when
    ``sample``, else its argmax). Privileged (the teacher reads the GT): for training only.
    """

    name = "dagger"

    def __init__(self, learned, teacher: TrackedTeacherPolicy, beta: float,
                 rng: np.random.Generator, sample: bool = True):  # fmt: skip
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"beta: in [0, 1], got {beta}")
        self.learned, self.teacher, self.beta, self.rng, self.sample = (
            learned, teacher, beta, rng, sample)  # fmt: skip
        self.steps: list = []
        self.agree = 0

    def reset(self, seed: int) -> None:
        self.learned.reset(seed)
        self.teacher.reset(seed)
        self.steps = []
        self.agree = 0

    def select(self, obs):
        import torch

        from scanbot_global_planner.core.interface import RoiGoal

        cands, logits, di = self.learned.scores(obs)
        if cands.count == 0:
            return None
        v = self.teacher.values(obs, cands)
        target = teacher_target(v, self.teacher.cfg)
        p = torch.softmax(logits, 0).numpy().astype(np.float64)
        student = int(np.argmax(p))
        if target is not None:
            self.steps.append((di, target))
            best = int(np.argmax(v))
            self.agree += int(best == student)
        if target is not None and self.rng.random() < self.beta:
            k = best
        elif self.sample:
            k = int(self.rng.choice(len(p), p=p / p.sum()))
        else:
            k = student
        xy = (float(cands.xy[k, 0]), float(cands.xy[k, 1]))
        self.learned.visited.append(xy)
        self.learned.previous_goal = xy
        return RoiGoal(xy, self.name, float(p[k]), {"index": k, "candidates": cands.count,
                                                    "labelled": target is not None})  # fmt: skip
