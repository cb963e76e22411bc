"""The privileged teacher: a GT-greedy lookahead over the same candidates the learner sees.

For each candidate goal the fast environment reports, without moving, the GT surface area the
robot would newly see on its way there and the path length (:meth:`FastDecisionEnv.peek_gain`).
The teacher's value of a candidate is the gain rate ``gain / (length + lambda_m)`` — area per
metre, with ``lambda_m`` charging every goal a fixed overhead so a far, rich goal is not always
beaten by a near crumb. Its choice is the best value; its soft target for imitation is a
softmax of the values scaled by the best one (``temperature``), which also tells the learner
how much worse the other candidates are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanbot_global_planner.core.candidates import Candidates
from scanbot_global_planner.core.decision_env import FastDecisionEnv


@dataclass(frozen=True)
class TeacherConfig:
    lambda_m: float = 1.0
    temperature: float = 0.1

    def __post_init__(self):
        if not (self.lambda_m >= 0 and self.temperature > 0):
            raise ValueError("TeacherConfig: lambda_m ≥ 0 and temperature > 0")


def teacher_values(env: FastDecisionEnv, cands: Candidates, cfg: TeacherConfig) -> np.ndarray:
    """(K,) gain rate (m² of GT surface per metre) of each candidate; −inf for padding and for
    goals the robot cannot reach. Ties (no gain anywhere) go to the shortest path."""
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
