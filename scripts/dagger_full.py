"""DAgger on the real pipeline's observations: fine-tune a learned global policy on the states
it meets in the in-process runner (simulator, perception, quality map, navigator; GT poses,
the realistic sensor — what `scanbot evaluate` runs), labelled by the privileged teacher kept
in step with the robot (:class:`~scanbot_global_planner.training.teacher.DaggerPolicy`).

Why: in the fast environment the learners' margins over frontier shrink in the real pipeline
more than the teacher's does (docs/training.md); the fast environment's observations differ
from the real pipeline's (explored-cell IoU 0.90, docs/benchmarks.md), and the teacher, reading
the GT, does not see that difference. Training on the real observations removes it.

    python scripts/dagger_full.py --out runs/dagger_full --init-model models/global_policy \
        --train "small:0-19" --iterations 3 --episodes-per-iteration 16 --workers 2

One iteration: ``episodes_per_iteration`` episodes on training houses (seeds drawn with the
run's seed), the goal the teacher's with probability β (``--betas``, one per iteration) else
the learner's sampled choice; every decision labelled; aggregated with the earlier iterations'
states (``data.npz``); ``epochs`` passes of the imitation loss (soft cross-entropy through
each episode's GRU, :func:`~scanbot_global_planner.training.train.train_epoch`); ``last/``,
``checkpoint.pt``, ``log.csv``. A rerun resumes after the last finished iteration. No
checkpoint is chosen on validation here: judge ``last/`` with `scanbot evaluate` on validation
houses, paired with frontier. Training seeds only.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np
import torch

from scanbot_common.core.model_files import append_row
from scanbot_common.core.seeds import BUDGET_M, parse_scenes


def run_episode(job: dict) -> dict:
    """One training episode in the in-process runner (a worker process)."""
    torch.set_num_threads(1)
    from scanbot_bringup.core.episode import Episode, EpisodeConfig
    from scanbot_global_planner.core.decision_env import DecisionEnvConfig, FastDecisionEnv
    from scanbot_global_planner.core.learned import LearnedPolicy
    from scanbot_global_planner.core.view_table import cached_table
    from scanbot_global_planner.training.teacher import (
        DaggerPolicy,
        TeacherConfig,
        TrackedTeacherPolicy,
    )
    from scanbot_global_planner.training.train import _compact

    split, seed = job["split"], job["seed"]
    cfg = EpisodeConfig(split=split, seed=seed, pose_mode="gt", sensor="realistic",
                        global_policy="learned", local_policy="none",
                        max_distance_m=BUDGET_M[split], model_path=job["model"])  # fmt: skip
    ep = Episode(cfg)
    learned = ep.global_policy
    assert isinstance(learned, LearnedPolicy)
    learned.reset(seed)
    env = FastDecisionEnv(cached_table(split, seed, job["cache"]),
                          DecisionEnvConfig(max_distance_m=BUDGET_M[split]))  # fmt: skip
    teacher = TrackedTeacherPolicy(env, TeacherConfig(), learned.cfg.candidates,
                                   lambda: ep.traj_gt, learned.prepare)  # fmt: skip
    policy = DaggerPolicy(learned, teacher, job["beta"], np.random.default_rng(job["rng"]))
    ep.global_policy = policy
    t0 = time.perf_counter()
    res = ep.run().to_json()
    steps = [(_compact(di), target) for di, target in policy.steps]
    return {"split": split, "seed": seed, "steps": steps, "agree": policy.agree,
            "sc": res["final"]["sc"]["0.05"], "distance_m": res["final"]["distance_m"],
            "wall_s": time.perf_counter() - t0}  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--init-model", default="models/global_policy")
    ap.add_argument("--train", default="small:0-19")
    ap.add_argument("--cache", default="runs/view_tables")
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--episodes-per-iteration", type=int, default=16)
    ap.add_argument("--betas", default="0.5,0.25,0.1", help="teacher share per iteration")
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    from scanbot_global_planner.core.learned import find_model_dir, load_model, save_model
    from scanbot_global_planner.training.train import (
        Step,
        TrainConfig,
        load_data,
        save_data,
        train_epoch,
    )

    torch.set_num_threads(1)
    scenes = parse_scenes(a.train, "train")
    betas = [float(b) for b in a.betas.split(",")]
    if len(betas) < a.iterations:
        betas += [betas[-1]] * (a.iterations - len(betas))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    net, lcfg, card = load_model(find_model_dir(a.init_model))
    opt = torch.optim.Adam(net.parameters(), lr=a.lr, weight_decay=1e-5)
    ckpt = out / "checkpoint.pt"
    args = {k: v for k, v in vars(a).items() if k not in ("iterations", "workers", "out")}
    start = 0
    if ckpt.exists():
        state = torch.load(ckpt, weights_only=True)
        if json.loads(state["config"]) != args:
            raise SystemExit(f"{ckpt}: made with other arguments; use another --out")
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["opt"])
        start = int(state["iteration"]) + 1
        print(f"resuming after iteration {start - 1}", flush=True)
    episodes = load_data(out / "data.npz")
    if not (out / "last").exists():
        save_model(out / "last", net, lcfg, {**card, "dagger_full_iteration": -1})
    tcfg = TrainConfig(lr=a.lr)
    rng = np.random.default_rng(a.seed)
    for it in range(start, a.iterations):
        rng = np.random.default_rng([a.seed, it])
        t0 = time.perf_counter()
        jobs = []
        for _ in range(a.episodes_per_iteration):
            split, seed = scenes[int(rng.integers(len(scenes)))]
            jobs.append({"split": split, "seed": seed, "model": str(out / "last"),
                         "beta": betas[it], "rng": int(rng.integers(2**31)),
                         "cache": a.cache})  # fmt: skip
        ctx = mp.get_context("spawn")
        with ctx.Pool(a.workers) as pool:
            results = pool.map(run_episode, jobs, chunksize=1)
        t_roll = time.perf_counter() - t0
        new = [[Step(di, target) for di, target in r["steps"]] for r in results if r["steps"]]
        episodes += new
        loss = math.nan
        net.train()
        for _ in range(a.epochs):
            loss = train_epoch(net, opt, episodes, tcfg, rng)
        net.eval()
        n_new = sum(len(e) for e in new)
        row = {"iteration": it, "beta": betas[it], "episodes": len(episodes),
               "decisions": sum(len(e) for e in episodes), "new_decisions": n_new,
               "loss": round(loss, 5),
               "agreement": round(sum(r["agree"] for r in results) / max(1, n_new), 4),
               "final_sc": round(float(np.mean([r["sc"] for r in results])), 4),
               "rollout_s": round(t_roll, 1), "wall_s": round(time.perf_counter() - t0, 1)}  # fmt: skip
        append_row(out / "log.csv", row)
        save_model(out / "last", net, lcfg, {**card, "dagger_full_iteration": it,
                                              "dagger_full_train": a.train})  # fmt: skip
        save_data(out / "data.npz", episodes)
        tmp = ckpt.with_suffix(".tmp")
        torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "iteration": it,
                    "config": json.dumps(args)}, tmp)  # fmt: skip
        tmp.replace(ckpt)
        print(" ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
