"""``scanbot evaluate``: methods × scenes × seeds × pose modes in the in-process runner.

Writes into the run directory::

    episodes/<split>_<seed>_<method>_<pose>.json   one file per episode (resumable: existing
                                                   files are kept, only missing ones run)
    results.md                                      mean ± std per split, method and pose mode
    curves_<split>.png                              SC, MC, OQ against distance (mean ± std)
    trajectories/<episode>.png                      top-down trajectory of every episode
    run.json                                        the command, versions, seeds, camera

Episodes run in ``--workers`` processes (each one episode at a time; episodes are
deterministic for their seed, so the order and the worker count do not change results).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

#: Seeds ≥ this are the evaluation split; training uses seeds below it (never evaluated on).
EVAL_SEED_BASE = 100_000
#: Distance budget per split (m): the curves and the area under them are taken up to it.
BUDGET_M = {"small": 60.0, "medium": 120.0, "large": 200.0, "xlarge": 400.0}
METHODS = ("frontier+greedy", "frontier", "random", "random+greedy", "oracle")


def parse_seeds(text: str) -> list[int]:
    """'100000-100009' or '1,2,5' or a mix → sorted unique ints."""
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part:
            a, b = part.split("-", 1)
            lo, hi = int(a), int(b)
            if hi < lo:
                raise ValueError(f"seeds: empty range {part!r}")
            out.update(range(lo, hi + 1))
        else:
            out.add(int(part))
    if not out:
        raise ValueError("seeds: none given")
    return sorted(out)


def episode_id(split: str, seed: int, method: str, pose: str) -> str:
    return f"{split}_{seed}_{method.replace('+', '-')}_{pose}"


def _episode_config(split, seed, method, pose, max_distance_m):
    from scanbot_bringup.core.episode import EpisodeConfig

    if method == "oracle":
        gp, lp = "oracle", "none"
    elif "+" in method:
        gp, lp = method.split("+", 1)
    else:
        gp, lp = method, "none"
    return EpisodeConfig(split=split, seed=seed, pose_mode=pose, global_policy=gp,
                         local_policy=lp, max_distance_m=max_distance_m)  # fmt: skip


def run_one(job: dict) -> dict:
    """Worker: run one episode, write its JSON and trajectory plot; returns a summary."""
    from scanbot_bringup.core.episode import run_episode
    from scanbot_bringup.report import plot_trajectory

    out = Path(job["out"])
    cfg = _episode_config(job["split"], job["seed"], job["method"], job["pose"], job["budget"])
    res = run_episode(cfg)
    data = res.to_json()
    data["episode"] = job["id"]
    data["method"] = job["method"]
    tmp = out / "episodes" / (job["id"] + ".json.tmp")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, out / "episodes" / (job["id"] + ".json"))
    plot_trajectory(data, out / "trajectories" / (job["id"] + ".png"))
    return {"id": job["id"], "wall_s": res.wall_s, "sc": res.final["sc"]["0.05"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="scanbot evaluate", description=__doc__.splitlines()[0])
    p.add_argument(
        "--methods",
        default="frontier+greedy,frontier,random,oracle",
        help=f"comma-separated, from {', '.join(METHODS)}",
    )
    p.add_argument("--splits", default="small", help="comma-separated: small,medium,large,xlarge")
    p.add_argument(
        "--seeds",
        default=f"{EVAL_SEED_BASE}-{EVAL_SEED_BASE + 9}",
        help="scene seeds, e.g. 100000-100009 (evaluation seeds are ≥ 100000)",
    )
    p.add_argument("--pose-modes", default="gt", help="comma-separated: gt,slam")
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)))
    p.add_argument("--out", default="", help="run directory (default runs/eval_<time>)")
    p.add_argument(
        "--budget-m",
        type=float,
        default=0.0,
        help="distance budget for every split (default: per split, see BUDGET_M)",
    )
    p.add_argument("--report-only", action="store_true", help="rebuild the report, run nothing")
    p.add_argument(
        "--allow-training-seeds",
        action="store_true",
        help=f"permit seeds < {EVAL_SEED_BASE} (these are the training scenes)",
    )
    args = p.parse_args(argv)  # fmt: skip

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for m in methods:
        if m not in METHODS:
            p.error(f"--methods: unknown method {m!r}; choose from {', '.join(METHODS)}")
    splits = [s.strip() for s in args.splits.split(",") if s.strip()]
    for s in splits:
        if s not in BUDGET_M:
            p.error(f"--splits: unknown split {s!r}")
    poses = [s.strip() for s in args.pose_modes.split(",") if s.strip()]
    for s in poses:
        if s not in ("gt", "slam"):
            p.error(f"--pose-modes: unknown pose mode {s!r}")
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        p.error(str(exc))
    if min(seeds) < EVAL_SEED_BASE and not args.allow_training_seeds:
        p.error(f"--seeds: {min(seeds)} is a training seed (< {EVAL_SEED_BASE})")
    out = Path(args.out or f"runs/eval_{time.strftime('%Y%m%d_%H%M%S')}")
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    (out / "trajectories").mkdir(exist_ok=True)

    jobs = []
    for split in splits:
        budget = args.budget_m or BUDGET_M[split]
        for seed in seeds:
            for method in methods:
                for pose in poses:
                    eid = episode_id(split, seed, method, pose)
                    if (out / "episodes" / f"{eid}.json").exists():
                        continue
                    jobs.append({"id": eid, "split": split, "seed": seed, "method": method,
                                 "pose": pose, "budget": budget, "out": str(out)})  # fmt: skip
    # cheapest and most-used first: GT before SLAM, small before medium, then by seed
    jobs.sort(key=lambda j: (poses.index(j["pose"]), splits.index(j["split"]), j["seed"],
                             methods.index(j["method"])))  # fmt: skip
    meta_path = out / "run.json"
    run_meta = json.loads(meta_path.read_text()) if meta_path.exists() else {"commands": []}
    if not args.report_only and jobs:  # a command that runs nothing leaves no trace
        run_meta["commands"].append(
            "scanbot evaluate " + " ".join(argv if argv is not None else sys.argv[1:])
        )
        run_meta.setdefault("code", []).append(_code_version())
        meta_path.write_text(json.dumps(run_meta, indent=2))
    if not args.report_only and jobs:
        _run_jobs(jobs, args.workers)
    from scanbot_bringup.report import write_report

    path = write_report(out)
    print(f"report: {path}")
    return 0


def _code_version() -> str:
    """The git commit the episodes run on (+ '-dirty' with uncommitted changes), if any."""
    import subprocess

    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _one_thread() -> None:
    """Worker processes share the cores: one thread each for numba and OpenMP (Open3D)."""
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["NUMBA_NUM_THREADS"] = "1"


def _run_jobs(jobs: list[dict], workers: int) -> None:
    from tqdm import tqdm

    t0 = time.time()
    bar = tqdm(total=len(jobs), desc="episodes", unit="ep", file=sys.stderr)
    failures = []
    if workers <= 1:
        for job in jobs:
            try:
                r = run_one(job)
                bar.set_postfix_str(f"{r['id']} SC={r['sc']:.2f}")
            except Exception as exc:  # noqa: BLE001 - report every failed episode, keep going
                failures.append((job["id"], repr(exc)))
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=workers, initializer=_one_thread) as pool:
            futs = {pool.submit(run_one, j): j for j in jobs}
            for f in as_completed(futs):
                try:
                    r = f.result()
                    bar.set_postfix_str(f"{r['id']} SC={r['sc']:.2f}")
                except Exception as exc:  # noqa: BLE001 - as above
                    failures.append((futs[f]["id"], repr(exc)))
                bar.update()
    bar.close()
    print(f"{len(jobs) - len(failures)}/{len(jobs)} episodes in {time.time() - t0:.0f} s",
          file=sys.stderr)  # fmt: skip
    for eid, err in failures:
        print(f"FAILED {eid}: {err}", file=sys.stderr)
    if failures:
        raise SystemExit(f"{len(failures)} episodes failed (rerun the same command to retry)")


if __name__ == "__main__":
    sys.exit(main())
