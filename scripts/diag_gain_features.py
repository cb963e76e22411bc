"""How well do the candidates' gain features alone predict the privileged teacher's choice?

    python scripts/diag_gain_features.py --scenes "small:90000-90007" \
        --out docs/results/global_diag/gain_features_small_val.json

Drives each house of the fast environment with the one-step teacher (``TeacherConfig``, v2
view tables) and, at every decision, compares the teacher's best candidate with the argmax of
each rule: the frontier policy (candidate 0), the shipped learned model, the largest visible
unknown area, the highest unknown rate (visible unknown area per metre of path) and the
shortest path. Reports each rule's agreement and its mean **value ratio** (the teacher's value
of the rule's choice over the best value; 1 = as good as the teacher). Validation seeds only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from scanbot_common.core.seeds import BUDGET_M, parse_scenes
from scanbot_global_planner.core.candidates import (
    FEATURES,
    GAIN_FEATURES,
    CandidateConfig,
    find_candidates,
)
from scanbot_global_planner.core.decision_env import DecisionEnvConfig, FastDecisionEnv
from scanbot_global_planner.core.learned import LearnedPolicy, find_model_dir
from scanbot_global_planner.core.view_table import cached_table
from scanbot_global_planner.training.teacher import TeacherConfig, teacher_values


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="small:90000-90007")
    ap.add_argument("--cache", default="runs/view_tables")
    ap.add_argument("--model", default="")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    torch.set_num_threads(1)
    learned = LearnedPolicy.from_dir(find_model_dir(a.model))
    ccfg = CandidateConfig(gain_features=True)
    tcfg = TeacherConfig()
    n = len(FEATURES)
    col = {name: n + i for i, name in enumerate(GAIN_FEATURES)}
    rules = ("frontier", "learned", "visible_unknown", "unknown_rate", "shortest_path")
    rows = []
    for split, seed in parse_scenes(a.scenes, "validation"):
        env = FastDecisionEnv(cached_table(split, seed, a.cache),
                              DecisionEnvConfig(max_distance_m=BUDGET_M[split]))  # fmt: skip
        obs = env.reset()
        learned.reset(0)
        visited: list[tuple[float, float]] = []
        while True:
            cands = find_candidates(obs, ccfg, visited)
            if cands.count == 0:
                break
            v = teacher_values(env, cands, tcfg)
            ok = cands.mask & np.isfinite(v)
            if not ok.any():
                break
            learned.visited = list(visited)
            _, logits, _ = learned.scores(obs)
            f = cands.features
            pick = {
                "frontier": 0,
                "learned": int(torch.argmax(logits)),
                "visible_unknown": int(np.argmax(np.where(ok, f[:, col["visible_unknown"]], -1))),
                "unknown_rate": int(np.argmax(np.where(ok, f[:, col["unknown_rate"]], -1))),
                "shortest_path": int(np.argmin(np.where(ok, f[:, col["path_distance"]], 9))),
            }
            best = int(np.argmax(np.where(ok, v, -np.inf)))
            vb = float(v[best])
            rows.append({"split": split, "seed": seed, "candidates": int(ok.sum()),
                         **{r: {"agree": int(k == best),
                                "ratio": float(v[k] / vb) if ok[k] and vb > 0 else 0.0}
                            for r, k in pick.items()}})  # fmt: skip
            xy = (float(cands.xy[best, 0]), float(cands.xy[best, 1]))
            visited.append(xy)
            learned.previous_goal = xy
            out = env.step(xy)
            obs = out.obs
            if out.truncated:
                break
        print(split, seed, len(rows), flush=True)
    summary = {r: {"agreement": float(np.mean([x[r]["agree"] for x in rows])),
                   "value_ratio": float(np.mean([x[r]["ratio"] for x in rows]))}
               for r in rules}  # fmt: skip
    summary["decisions"] = len(rows)
    summary["mean_candidates"] = float(np.mean([x["candidates"] for x in rows]))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps({"scenes": a.scenes, "summary": summary, "rows": rows}))
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
