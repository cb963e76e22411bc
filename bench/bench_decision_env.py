"""Fast vs full decision backend: decisions per second, and agreement on scripted trajectories.

Trajectories: per scene (validation seeds, small houses) ``--per-scene`` scripted goal lists of
``--goals`` reachable lattice nodes drawn with a fixed seed; each list is driven by both
backends (full: the in-process runner with GT poses and the ``--sensor`` model). After every
trajectory: the IoU of the explored cells (quality-map exploration channel > 0), the mean |Δ|
of the 8 quality channels over the cells either backend scored, and per step the reward
−(1 − SC before the step) · step length / budget (each backend with its own SC: the fast one's
GT-sample proxy, the full one's TSDF surface coverage @ 5 cm).

Run: ``source install/setup.bash && python bench/bench_decision_env.py [--scenes 5]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _report import write  # noqa: E402

from scanbot_bringup.core.decision_env_full import FullDecisionEnv, backend_agreement  # noqa: E402
from scanbot_bringup.core.episode import EpisodeConfig  # noqa: E402
from scanbot_common.core.seeds import BUDGET_M  # noqa: E402
from scanbot_global_planner.core.candidates import CandidateConfig, find_candidates  # noqa: E402
from scanbot_global_planner.core.decision_env import DecisionEnvConfig, FastDecisionEnv  # noqa: E402
from scanbot_global_planner.core.view_table import cached_table  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--scenes", type=int, default=5)
    p.add_argument("--per-scene", type=int, default=4)
    p.add_argument("--goals", type=int, default=4)
    p.add_argument("--sensor", default="ideal", choices=["ideal", "realistic"])
    p.add_argument("--cache", default="runs/view_tables")
    a = p.parse_args()
    split = "small"
    budget = BUDGET_M[split]
    rows, rf, ru = [], [], []
    t_fast = t_full = 0.0
    n_dec = 0
    rate = {}
    for seed in range(90000, 90000 + a.scenes):
        table = cached_table(split, seed, a.cache)
        fast = FastDecisionEnv(table, DecisionEnvConfig(max_distance_m=budget))
        rng = np.random.default_rng(seed)
        for j in range(a.per_scene):
            goals = table.node_xy[rng.integers(table.num_nodes, size=a.goals)]
            fast.reset()
            full = FullDecisionEnv(EpisodeConfig(split=split, seed=seed, sensor=a.sensor,
                                                 global_policy="frontier",
                                                 max_distance_m=budget))  # fmt: skip
            full.reset()
            sc_f, sc_u = fast.sc, full.last_sc
            for g in goals:
                t0 = time.perf_counter()
                of = fast.step(g)
                t1 = time.perf_counter()
                ou = full.step(g)
                t2 = time.perf_counter()
                t_fast += t1 - t0
                t_full += t2 - t1
                n_dec += 1
                rf.append(-(1 - sc_f) * of.info["step_m"] / budget)
                ru.append(-(1 - sc_u) * ou.info["step_m"] / budget)
                sc_f, sc_u = of.info["sc"], ou.info["sc"]
                if of.truncated or ou.truncated:
                    break
            iou, dq, dq_all = backend_agreement(fast.qmap, full.ep.qmap)
            rows.append({"seed": seed, "trajectory": j, "iou": iou, "quality_dabs": dq,
                         "quality_dabs_explored": dq_all, "sc_fast": fast.sc,
                         "sc_full": full.last_sc})  # fmt: skip
            print(json.dumps(rows[-1]), flush=True)
            full.close()
        if "fast_with_candidates" not in rate:  # decisions/s with the candidate search
            obs = fast.reset()
            t0, k = time.perf_counter(), 0
            while k < 20:
                c = find_candidates(obs, CandidateConfig())
                if c.count == 0:
                    break
                out = fast.step(c.xy[0])
                obs, k = out.obs, k + 1
                if out.truncated:
                    break
            rate["fast_with_candidates"] = k / (time.perf_counter() - t0)
        if "fast_without_aux_labels" not in rate:  # the same goals, no PCP / SPR labels
            bare = FastDecisionEnv(table, DecisionEnvConfig(max_distance_m=1e9, max_decisions=10**6,
                                                            aux_labels=False))  # fmt: skip
            with_l = FastDecisionEnv(table, DecisionEnvConfig(max_distance_m=1e9,
                                                              max_decisions=10**6))  # fmt: skip
            gl = table.node_xy[np.random.default_rng(seed + 1).integers(table.num_nodes, size=100)]
            for key, e in (("fast_without_aux_labels", bare), ("fast_with_aux_labels", with_l)):
                e.reset()
                t0 = time.perf_counter()
                for g in gl:
                    e.step(g)
                rate[key] = len(gl) / (time.perf_counter() - t0)
    iou = np.array([r["iou"] for r in rows])
    dq = np.array([r["quality_dabs"] for r in rows])
    dqa = np.array([r["quality_dabs_explored"] for r in rows])
    corr = float(np.corrcoef(rf, ru)[0, 1])
    data = {
        "trajectories": rows, "reward_fast": rf, "reward_full": ru, "reward_corr": corr,
        "fast_decisions_per_s": n_dec / t_fast, "full_decisions_per_s": n_dec / t_full,
        **{f"{k}_decisions_per_s": v for k, v in rate.items()}, "sensor": a.sensor,
    }  # fmt: skip
    md = f"""## Decision-level environment: fast (view table) vs full (in-process runner) backend

`bench/bench_decision_env.py`: {len(rows)} scripted trajectories of {a.goals} goals (random
reachable lattice nodes) on small validation houses 90000–{90000 + a.scenes - 1}, each driven by
both backends (full: GT poses, `{a.sensor}` sensor).

| | fast | full |
|---|---|---|
| decisions per second (env step) | {n_dec / t_fast:.1f} | {n_dec / t_full:.2f} |
| decisions per second with the candidate search | {rate.get("fast_with_candidates", float("nan")):.1f} | – |
| decisions per second, 100 random goals in a row: with / without the PCP + SPR labels | {rate["fast_with_aux_labels"]:.1f} / {rate["fast_without_aux_labels"]:.1f} | – |

| agreement (target) | mean | worst |
|---|---|---|
| explored-cell IoU (≥ 0.95) | {iou.mean():.3f} | {iou.min():.3f} |
| mean abs. Δ of the quality channels over scored cells (≤ 0.05) | {dq.mean():.3f} | {dq.max():.3f} |
| … over all explored cells | {dqa.mean():.3f} | {dqa.max():.3f} |
| per-step reward correlation (≥ 0.95) | {corr:.3f} | – |
"""
    write("decision_env", data, md, "python bench/bench_decision_env.py " + " ".join(sys.argv[1:]))


if __name__ == "__main__":
    main()
