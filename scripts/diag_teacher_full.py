"""The privileged teacher in the real pipeline: how much of its fast-environment margin over
frontier survives the transfer (issue #13's distance bar). Validation seeds only.

The learned policy imitates a teacher that scores candidates in the fast environment; if the
teacher itself, driving the in-process runner (simulator, perception, quality map, navigator,
GT poses, realistic sensor, exactly as `scanbot evaluate` runs a method), is not 10 % shorter
to SC ≥ 0.7 & MC ≥ 0.6 than frontier, no imitation of it will be.
(:class:`~scanbot_global_planner.training.teacher.TrackedTeacherPolicy`.)
Episodes are written as `scanbot evaluate` writes them (``<out>/episodes/*.json``, method
``teacher-h<lookahead>[-t<target>]``), so `scanbot compare <frontier run> <out>` pairs them; a rerun skips
the episodes already written.

    python scripts/diag_teacher_full.py --scenes "small:90000-90007" --lookahead 2,1 \
        --out runs/teacher_full_small
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from scanbot_bringup.core.episode import Episode, EpisodeConfig
from scanbot_bringup.evaluate import episode_id
from scanbot_common.core.seeds import BUDGET_M, parse_scenes
from scanbot_global_planner.core.decision_env import DecisionEnvConfig, FastDecisionEnv
from scanbot_global_planner.core.learned import LearnedPolicy, find_model_dir
from scanbot_global_planner.core.view_table import cached_table
from scanbot_global_planner.training.teacher import TeacherConfig, TrackedTeacherPolicy


def run(split: str, seed: int, lookahead: int, lam: float, cache: str, target: float) -> dict:
    cfg = EpisodeConfig(split=split, seed=seed, pose_mode="gt", sensor="realistic",
                        global_policy="learned", local_policy="none",
                        max_distance_m=BUDGET_M[split])  # fmt: skip
    ep = Episode(cfg)  # 'learned': the runner hands the policy the quality map's observation
    learned = ep.global_policy
    assert isinstance(learned, LearnedPolicy)
    env = FastDecisionEnv(cached_table(split, seed, cache),
                          DecisionEnvConfig(max_distance_m=BUDGET_M[split]))  # fmt: skip
    ep.global_policy = TrackedTeacherPolicy(
        env, TeacherConfig(lambda_m=lam, lookahead=lookahead, target_sc=target),
        learned.cfg.candidates,
        lambda: ep.traj_gt, learned.prepare,
    )  # fmt: skip
    res = ep.run()
    data = res.to_json()
    method = f"teacher-h{lookahead}" + (f"-t{target:g}" if target > 0 else "")
    data["method"] = method
    data["config"]["method"] = method
    data["config"]["global_policy"] = method
    data["episode"] = episode_id(split, str(seed), method, "gt", "realistic")
    return data


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenes", default="small:90000-90007")
    p.add_argument("--lookahead", default="2,1")
    p.add_argument("--lambda-m", type=float, default=1.0)
    p.add_argument(
        "--target-sc",
        type=float,
        default=0.0,
        help="the teacher's rates to this seen share (0 = plain rates)",
    )
    p.add_argument("--cache", default="runs/view_tables")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    out = Path(a.out, "episodes")
    out.mkdir(parents=True, exist_ok=True)
    find_model_dir("")  # fail early without the shipped model (the candidates' config)
    for la in [int(x) for x in a.lookahead.split(",")]:
        for split, seed in parse_scenes(a.scenes, "validation"):
            name = f"teacher-h{la}" + (f"-t{a.target_sc:g}" if a.target_sc > 0 else "")
            f = out / f"{episode_id(split, str(seed), name, 'gt', 'realistic')}.json"
            if f.exists():
                continue
            t0 = time.perf_counter()
            data = run(split, seed, la, a.lambda_m, a.cache, a.target_sc)
            tmp = f.with_suffix(".tmp")
            tmp.write_text(json.dumps(data))
            tmp.replace(f)
            print(f"{f.name}: SC@5 {data['final']['sc']['0.05']:.3f}, to threshold "
                  f"{data['stats']['distance_to_threshold_m']}, {time.perf_counter() - t0:.0f} s",
                  flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
