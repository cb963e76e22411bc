"""Fast-environment diagnostic on validation houses: how far each global policy travels to the
SC-proxy thresholds, next to the AUC training optimises.

The held-out bar of issue #13 includes "distance to SC ≥ 0.7 & MC ≥ 0.6 at least 10 % shorter
than frontier"; with version-1 view tables the proxy read 0.05–0.10 below the TSDF's SC@5
(0.55–0.65 stood for 0.7), version-2 ('zbuffer') tables read about as the TSDF does (0.7).
Validation seeds only.

    python scripts/diag_global_teacher.py --val "small:90000-90007;medium:90000-90005" \
        --out runs/diag_teacher.json [--model models/global_policy] [--lambdas 1] [--lookahead 1,2]
        [--distance-priors 0.05,0.1]

``--distance-priors`` adds the learned policy with α · (straight-line distance to the candidate,
m) subtracted from its logits, one method per α: does a plain preference for near goals
shorten the learner's distance to the thresholds?
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch

from scanbot_common.core.seeds import BUDGET_M, parse_scenes
from scanbot_global_planner.core.candidates import FEATURES
from scanbot_global_planner.core.decision_env import DecisionEnvConfig, FastDecisionEnv
from scanbot_global_planner.core.frontier import FrontierPolicy
from scanbot_global_planner.core.learned import LearnedPolicy, find_model_dir
from scanbot_global_planner.core.view_table import cached_table
from scanbot_global_planner.training.teacher import TeacherConfig
from scanbot_global_planner.training.train import run_policy, teacher_episode

THRESHOLDS = (0.55, 0.6, 0.65, 0.7)


class DistancePriorPolicy(LearnedPolicy):
    """The learned policy with ``alpha`` per metre of straight-line distance to each candidate
    subtracted from its logit (the candidates' ``goal_distance`` feature)."""

    alpha = 0.0

    def scores(self, obs):
        cands, logits, di = super().scores(obs)
        d = cands.features[:, FEATURES.index("goal_distance")] * self.cfg.candidates.scale_m
        return cands, logits - self.alpha * torch.from_numpy(d.astype(np.float32)), di


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--val", default="small:90000-90007;medium:90000-90005")
    p.add_argument("--out", required=True)
    p.add_argument("--model", default="", help="learned policy directory ('' = shipped)")
    p.add_argument("--lambdas", default="1")
    p.add_argument("--lookahead", default="1,2")
    p.add_argument("--targets", default="0", help="teacher target_sc values (0 = plain rates)")
    p.add_argument("--cache", default="runs/view_tables")
    p.add_argument("--distance-priors", default="", help="α values (1/m), e.g. 0.05,0.1")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    scenes = parse_scenes(a.val, "validation")
    learned = LearnedPolicy.from_dir(find_model_dir(a.model))
    lcfg = learned.cfg
    methods = {"frontier": None, "learned": None}
    priors = {}
    for alpha in [float(x) for x in a.distance_priors.split(",") if x]:
        priors[f"learned_prior{alpha:g}"] = alpha
        methods[f"learned_prior{alpha:g}"] = None
    for lam in [float(x) for x in a.lambdas.split(",") if x]:
        for la in [int(x) for x in a.lookahead.split(",") if x]:
            for tg in [float(x) for x in a.targets.split(",")]:
                name = f"teacher_l{lam:g}_h{la}" + (f"_t{tg:g}" if tg > 0 else "")
                methods[name] = TeacherConfig(lambda_m=lam, lookahead=la, target_sc=tg)
    rows = []
    for split, seed in scenes:
        env = FastDecisionEnv(cached_table(split, seed, a.cache),
                              DecisionEnvConfig(max_distance_m=BUDGET_M[split]))  # fmt: skip
        for name, tcfg in methods.items():
            t0 = time.perf_counter()
            if name == "frontier":
                r = run_policy(env, FrontierPolicy(lcfg.candidates.frontier))
            elif name == "learned":
                r = run_policy(env, learned)
            elif name in priors:
                policy = DistancePriorPolicy(learned.net, lcfg)
                policy.alpha = priors[name]
                r = run_policy(env, policy)
            else:
                r = teacher_episode(env, lcfg, tcfg)
            r.update(split=split, seed=seed, method=name, wall_s=time.perf_counter() - t0)
            r.update({f"d{th:g}": env.distance_to(th) for th in THRESHOLDS})
            rows.append(r)
            print(json.dumps(r), flush=True)
    with open(a.out, "w") as f:
        json.dump(rows, f, indent=1)
    # summary: per method, mean AUC and distance to each threshold (censored at the budget),
    # paired with frontier
    print("\nmethod | AUC | " + " | ".join(f"d({th:g}) Δ% vs frontier" for th in THRESHOLDS))
    key = {(r["split"], r["seed"], r["method"]): r for r in rows}
    for name in methods:
        aucs, deltas = [], {th: [] for th in THRESHOLDS}
        for split, seed in scenes:
            r, f = key[(split, seed, name)], key[(split, seed, "frontier")]
            aucs.append(r["auc"])
            for th in THRESHOLDS:
                dm = r[f"d{th:g}"] if r[f"d{th:g}"] is not None else BUDGET_M[split]
                df = f[f"d{th:g}"] if f[f"d{th:g}"] is not None else BUDGET_M[split]
                deltas[th].append((dm - df) / max(df, 1e-6))
        cells = [f"{100 * np.mean(deltas[th]):+.1f} %" for th in THRESHOLDS]
        print(f"{name} | {np.mean(aucs):.4f} | " + " | ".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
