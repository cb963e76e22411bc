"""The decision-level environment, full backend: the in-process runner stepped one global goal
at a time, with the fast backend's API (:mod:`scanbot_global_planner.core.decision_env`).

``reset()`` builds the episode (simulator, perception, quality map, navigator) and looks
around; ``step(goal_xy)`` drives the navigator core to the goal with frames rendered and fused
on the way, exactly as an evaluation episode does. The observation is what
:meth:`Episode._select_roi` hands a learned policy. Used to check the fast backend against the
real pipeline (``bench/bench_decision_env.py``) and for training runs that can afford ~1–2 s of
CPU per decision.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scanbot_bringup.core.episode import Episode, EpisodeConfig
from scanbot_global_planner.core.decision_env import DecisionStep
from scanbot_global_planner.core.interface import GlobalObservation, observation_of_map
from scanbot_perception.core.quality_map import EXPLORATION, QUALITY0


def backend_agreement(fast_qmap, full_qmap) -> tuple[float, float, float]:
    """How far the fast backend's quality map is from the full one's after the same goals:
    (IoU of the explored cells, mean |Δ| of the quality channels over the cells either
    scored, the same over every explored cell) — ``bench/bench_decision_env.py``'s figures."""
    ef = fast_qmap.layers[EXPLORATION] > 0
    eu = full_qmap.layers[EXPLORATION] > 0
    iou = float((ef & eu).sum() / max(1, (ef | eu).sum()))
    nb = fast_qmap.cfg.num_direction_bins
    qa = fast_qmap.layers[QUALITY0 : QUALITY0 + nb]
    qb = full_qmap.layers[QUALITY0 : QUALITY0 + nb]
    scored = (qa > 0).any(0) | (qb > 0).any(0)
    dq = float(np.abs(qa - qb)[:, scored].mean()) if scored.any() else 0.0
    dq_all = float(np.abs(qa - qb)[:, ef | eu].mean()) if (ef | eu).any() else 0.0
    return iou, dq, dq_all


class FullDecisionEnv:
    def __init__(self, cfg: EpisodeConfig):
        self.cfg = cfg
        self.ep: Episode | None = None

    def close(self) -> None:
        if self.ep is not None:
            self.ep.world.close()
            self.ep = None

    def reset(self) -> GlobalObservation:
        self.close()
        self.ep = Episode(dataclasses.replace(self.cfg, metrics_every_m=1e9))
        self.ep.sense()
        self.ep.look_around()
        self.failed: list[tuple[float, float]] = []
        self.last_sc = self.sc()
        return self.observe()

    def sc(self) -> float:
        from scanbot_bringup.core import metrics

        ep = self.ep
        sc = ep.gt.coverage.completeness(ep.tsdf, ep.gt.samples.weights_m2, metrics.SC_EPSILONS_M)
        return float(sc[0.05])

    def observe(self) -> GlobalObservation:
        return observation_of_map(self.ep.qmap, self.ep.est_pose(), self.failed)

    def step(self, goal_xy) -> DecisionStep:
        ep = self.ep
        d0 = ep.distance_m
        n_results = len(ep.nav_results)
        ok, reason = ep.navigate((float(goal_xy[0]), float(goal_xy[1]), float("nan")), "roi")
        if not ok:
            self.failed.append((float(goal_xy[0]), float(goal_xy[1])))
        sc = self.sc()
        budget = self.cfg.max_distance_m
        reward = -(1.0 - self.last_sc) * (ep.distance_m - d0) / budget
        self.last_sc = sc
        truncated = ep.distance_m >= budget
        info = {"reached": ok, "reason": reason, "sc": sc, "distance_m": ep.distance_m,
                "step_m": ep.distance_m - d0}  # fmt: skip
        if len(ep.nav_results) > n_results:  # the navigator's PCP turn events of this goal
            res = ep.nav_results[-1]
            info["turns_left"], info["turns_right"] = res["turns_left"], res["turns_right"]
        return DecisionStep(self.observe(), reward, False, truncated, info)
