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

import math
import multiprocessing as mp
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from scanbot_common.core.model_files import (
    append_row,
    config_from_argv,
    resume_checkpoint,
    save_checkpoint,
)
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


@dataclass(frozen=True)
class DaggerFullConfig:
    out: str = "runs/dagger_full"
    init_model: str = "models/global_policy"
    train: str = "small:0-19"
    """Training scenes — training seeds only."""
    cache: str = "runs/view_tables"
    iterations: int = 3
    episodes_per_iteration: int = 16
    betas: str = "0.5,0.25,0.1"
    """The teacher's share per iteration (the last repeats)."""
    epochs: int = 4
    lr: float = 3e-4
    workers: int = 2
    seed: int = 0

    def __post_init__(self):
        for name in ("iterations", "episodes_per_iteration", "epochs", "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be ≥ 1")
        if not all(0.0 <= float(b) <= 1.0 for b in self.betas.split(",")):
            raise ValueError(f"betas: each in [0, 1], got {self.betas!r}")


#: What a resumed run may change.
MAY_CHANGE = ("iterations", "out", "cache", "workers")


def main(argv=None) -> int:
    from scanbot_global_planner.core.learned import find_model_dir, load_model, save_model
    from scanbot_global_planner.training.train import (
        Step,
        TrainConfig,
        load_data,
        save_data,
        train_epoch,
    )

    a = config_from_argv(DaggerFullConfig, argv, "dagger_full.py", __doc__.split("\n")[0])
    torch.set_num_threads(1)
    scenes = parse_scenes(a.train, "train")
    betas = [float(b) for b in a.betas.split(",")]
    betas += [betas[-1]] * max(0, a.iterations - len(betas))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    net, lcfg, card = load_model(find_model_dir(a.init_model))
    opt = torch.optim.Adam(net.parameters(), lr=a.lr, weight_decay=1e-5)
    ckpt = out / "checkpoint.pt"
    start = resume_checkpoint(ckpt, net, opt, a, MAY_CHANGE)
    if start:
        print(f"resuming after iteration {start - 1}", flush=True)
    episodes = load_data(out / "data.npz")
    if not (out / "last").exists():
        save_model(out / "last", net, lcfg, {**card, "dagger_full_iteration": -1})
    tcfg = TrainConfig(lr=a.lr)
    for it in range(start, a.iterations):
        rng = np.random.default_rng([a.seed, it])
        t0 = time.perf_counter()
        jobs = []
        for _ in range(a.episodes_per_iteration):
            split, seed = scenes[int(rng.integers(len(scenes)))]
            jobs.append({"split": split, "seed": seed, "model": str(out / "last"),
                         "beta": betas[it], "rng": int(rng.integers(2**31)),
                         "cache": a.cache})  # fmt: skip
        with mp.get_context("spawn").Pool(a.workers) as pool:
            results = pool.map(run_episode, jobs, chunksize=1)
        t_roll = time.perf_counter() - t0
        new = [[Step(di, target) for di, target in r["steps"]] for r in results if r["steps"]]
        episodes += new
        loss = math.nan
        for _ in range(a.epochs):
            loss = train_epoch(net, opt, episodes, tcfg, rng)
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
        save_checkpoint(ckpt, net, opt, it, a)
        print(" ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
