"""``scanbot evaluate``: methods × scenes × seeds × pose modes in the in-process runner.

Writes into the run directory::

    episodes/<split>_<seed>_<method>_<pose>_<sensor>.json
                                                   one file per episode (resumable: existing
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
import math
import os
import sys
import time
from pathlib import Path

from scanbot_common.core.seeds import (  # noqa: F401 (re-exported)
    BUDGET_M,
    EVAL_SEED_BASE,
    VALIDATION_SEEDS,
    parse_seeds,
    seed_role,
)

METHODS = ("frontier+greedy", "frontier", "random", "random+greedy", "oracle", "learned",
           "learned+greedy", "frontier+learned", "learned+learned")  # fmt: skip


def episode_id(split: str, scene: int | str, method: str, pose: str, sensor: str) -> str:
    """``<split>_<seed or scene file stem>_<method>_<pose>_<sensor>``."""
    return f"{split}_{scene}_{method.replace('+', '-')}_{pose}_{sensor}"


def split_of_area(area_m2: float) -> str:
    """The split of a navigable area (m²): the paper's ranges, the gaps between them split at
    their midpoints (a user's floor plan of 98 m² is small, of 250 m² large)."""
    from scanbot_sim_bridge.core.scene import SPLITS

    if not (math.isfinite(area_m2) and area_m2 > 0):
        raise ValueError(f"navigable area: must be > 0, got {area_m2}")
    names = list(SPLITS)
    for a, b in zip(names, names[1:], strict=False):
        if area_m2 <= (SPLITS[a][1] + SPLITS[b][0]) / 2:
            return a
    return names[-1]


def scene_files(pattern: str) -> list[Path]:
    """A directory (its ``*.json``) or a glob → sorted scene files; ValueError when none."""
    import glob

    p = Path(pattern)
    files = sorted(p.glob("*.json")) if p.is_dir() else sorted(Path(f) for f in glob.glob(pattern))
    files = [f for f in files if f.is_file()]
    if not files:
        raise ValueError(f"--scene-files: no scene file matches {pattern!r}")
    return files


def _episode_config(job: dict):
    from dataclasses import replace

    from scanbot_bringup.core.episode import EpisodeConfig

    method = job["method"]
    if method == "oracle":
        gp, lp = "oracle", "none"
    elif "+" in method:
        gp, lp = method.split("+", 1)
    else:
        gp, lp = method, "none"
    cfg = EpisodeConfig(split=job["split"], seed=job["seed"], scene_file=job.get("scene_file", ""),
                        pose_mode=job["pose"], sensor=job["sensor"], global_policy=gp,
                        local_policy=lp, max_distance_m=job["budget"])  # fmt: skip
    if job.get("frontier"):
        cfg = replace(cfg, frontier=replace(cfg.frontier, **job["frontier"]))
    if job.get("model"):
        cfg = replace(cfg, model_path=job["model"])
    if job.get("local_model"):
        cfg = replace(cfg, local_model_path=job["local_model"])
    return cfg


def run_one(job: dict) -> dict:
    """Worker: run one episode; returns its summary, with the episode JSON and trajectory plot
    under "files" (``backends.run_jobs`` writes them into job["out"] on the driver, the JSON
    last: it is the resume marker)."""
    import io

    from scanbot_bringup.core.episode import run_episode
    from scanbot_bringup.report import plot_trajectory

    res = run_episode(_episode_config(job))
    data = res.to_json()
    data["episode"] = job["id"]
    data["method"] = job["method"]
    if job.get("scene_file"):
        data["scene"].update(seed=job["scene"], file=job["scene_file"])
    png = io.BytesIO()
    plot_trajectory(data, png)
    return {"id": job["id"], "wall_s": res.wall_s, "sc": res.final["sc"]["0.05"],
            "files": {f"trajectories/{job['id']}.png": png.getvalue(),
                      f"episodes/{job['id']}.json": json.dumps(data)}}  # fmt: skip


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
    p.add_argument(
        "--scene-files",
        default="",
        help="evaluate on scene files instead of generated houses: a directory of *.json or a "
        "glob; each file's split comes from its navigable area (--splits and --seeds ignored)",
    )
    p.add_argument(
        "--pose-modes",
        default="gt",
        help="comma-separated: gt, slam (KISS-ICP), slam_model (frame-to-model), slam_loop "
        "(frame-to-model with loop closure)",
    )
    p.add_argument(
        "--sensors",
        default="realistic",
        help="comma-separated sensor models: realistic (structured-light noise, missing "
        "returns, odometry drift), ideal",
    )
    p.add_argument(
        "--frontier",
        default="",
        help="FrontierConfig overrides as JSON, e.g. '{\"potential_scale\": 2.0}' (tuning "
        "runs; recorded in every episode's config)",
    )
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)),
                   help="episodes at a time (with --backend ray: in flight, 0 = all)")  # fmt: skip
    p.add_argument("--backend", choices=("process", "ray"), default="process",
                   help="run the episodes in local processes or as Ray tasks "
                        "(docs/evaluation.md, 'Scale-out with Ray')")  # fmt: skip
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="with --backend ray: auto, host:6379, ray://host:10001 or local "
                        "(default: RAY_ADDRESS, else a Ray running on this machine, else a new "
                        "one)")  # fmt: skip
    p.add_argument("--out", default="", help="run directory (default runs/eval_<time>)")
    p.add_argument(
        "--budget-m",
        type=float,
        default=0.0,
        help="distance budget for every split (default: per split, see BUDGET_M)",
    )
    p.add_argument(
        "--model",
        default="",
        metavar="DIR",
        help="the learned global policy's model directory (default: the shipped "
        "models/global_policy)",
    )
    p.add_argument("--local-model", default="", metavar="DIR",
                   help="the learned local policy's model directory (default: the shipped "
                        "models/local_policy)")  # fmt: skip
    p.add_argument("--report-only", action="store_true", help="rebuild the report, run nothing")
    p.add_argument(
        "--allow-training-seeds",
        action="store_true",
        help=f"permit seeds < {EVAL_SEED_BASE} (these are the training scenes)",
    )
    args = p.parse_args(argv)  # fmt: skip

    if args.ray_address and args.backend != "ray":
        p.error("--ray-address needs --backend ray")
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for m in methods:
        if m not in METHODS:
            p.error(f"--methods: unknown method {m!r}; choose from {', '.join(METHODS)}")
    splits = [s.strip() for s in args.splits.split(",") if s.strip()]
    for s in splits:
        if s not in BUDGET_M:
            p.error(f"--splits: unknown split {s!r}")
    from scanbot_bringup.core.episode import POSE_MODES

    poses = [s.strip() for s in args.pose_modes.split(",") if s.strip()]
    for s in poses:
        if s not in POSE_MODES:
            p.error(f"--pose-modes: unknown pose mode {s!r}; choose from {', '.join(POSE_MODES)}")
    sensors = [s.strip() for s in args.sensors.split(",") if s.strip()]
    for s in sensors:
        if s not in ("realistic", "ideal"):
            p.error(f"--sensors: unknown sensor {s!r}; choose from realistic, ideal")
    frontier = {}
    if args.frontier:
        from dataclasses import fields

        from scanbot_global_planner.core.frontier import FrontierConfig

        try:
            frontier = json.loads(args.frontier)
            if not isinstance(frontier, dict):
                raise ValueError("expected a JSON object")
            FrontierConfig(**frontier)
        except (ValueError, TypeError) as exc:
            names = ", ".join(f.name for f in fields(FrontierConfig))
            p.error(f"--frontier: {exc} (fields: {names})")
    model = ""
    if any(m.startswith("learned") for m in methods):
        from scanbot_global_planner.core.learned import find_model_dir

        try:
            model = str(find_model_dir(args.model))
        except FileNotFoundError as exc:
            p.error(f"--model: {exc}")
    local_model = ""
    if any(m.endswith("+learned") for m in methods):
        from scanbot_local_planner.core.learned_nbv import find_model_dir as local_model_dir

        try:
            local_model = str(local_model_dir(args.local_model))
        except FileNotFoundError as exc:
            p.error(f"--local-model: {exc}")
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        p.error(str(exc))
    if not args.scene_files and min(seeds) < EVAL_SEED_BASE and not args.allow_training_seeds:
        p.error(
            f"--seeds: {min(seeds)} is a {seed_role(min(seeds))} seed (< {EVAL_SEED_BASE}); "
            "pass --allow-training-seeds to run it"
        )
    scenes = []  # (split, scene key, seed, scene file)
    if args.scene_files:
        from scanbot_sim_bridge.core import ground_truth as gt
        from scanbot_sim_bridge.core.scene import Scene

        try:
            for f in scene_files(args.scene_files):
                sc = Scene.load(f)
                split = split_of_area(gt.navigable_area_m2(sc))
                scenes.append((split, f.stem, 0, str(f.resolve())))
        except ValueError as exc:
            p.error(str(exc))
        splits = [s for s in BUDGET_M if any(x[0] == s for x in scenes)]
    else:
        scenes = [(split, seed, seed, "") for split in splits for seed in seeds]
    out = Path(args.out or f"runs/eval_{time.strftime('%Y%m%d_%H%M%S')}")
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    (out / "trajectories").mkdir(exist_ok=True)

    jobs = []
    for split, key, seed, sfile in scenes:
        budget = args.budget_m or BUDGET_M[split]
        for method in methods:
            for pose in poses:
                for sensor in sensors:
                    eid = episode_id(split, key, method, pose, sensor)
                    if (out / "episodes" / f"{eid}.json").exists():
                        continue
                    job = {"id": eid, "split": split, "seed": seed, "scene": key,
                           "scene_file": sfile, "method": method, "pose": pose,
                           "sensor": sensor, "budget": budget, "out": str(out)}  # fmt: skip
                    if frontier:
                        job["frontier"] = frontier
                    if model and method.startswith("learned"):
                        job["model"] = model
                    if local_model and method.endswith("+learned"):
                        job["local_model"] = local_model
                    jobs.append(job)
    # cheapest and most-used first: GT before SLAM, small before medium, then by scene
    jobs.sort(key=lambda j: (poses.index(j["pose"]), sensors.index(j["sensor"]),
                             splits.index(j["split"]), str(j["scene"]),
                             methods.index(j["method"])))  # fmt: skip
    meta_path = out / "run.json"
    run_meta = json.loads(meta_path.read_text()) if meta_path.exists() else {"commands": []}
    if not args.report_only and jobs:  # a command that runs nothing leaves no trace
        run_meta["commands"].append(
            "scanbot evaluate " + " ".join(argv if argv is not None else sys.argv[1:])
        )
        run_meta.setdefault("code", []).append(_code_version())
        run_meta["sensors"] = _sensor_parameters(sensors)
        run_meta.setdefault("backends", []).append(args.backend)
        if model:
            import hashlib

            digest = hashlib.sha256(Path(model, "model.pt").read_bytes()).hexdigest()[:16]
            run_meta.setdefault("models", []).append({"dir": model, "sha256_16": digest})
        meta_path.write_text(json.dumps(run_meta, indent=2))
    if not args.report_only and jobs:
        from scanbot_common.backends import run_jobs

        run_jobs(jobs, run_one, args.workers, backend=args.backend, ray_address=args.ray_address)
    from scanbot_bringup.report import write_report

    path = write_report(out)
    print(f"report: {path}")
    return 0


def _sensor_parameters(sensors: list[str]) -> dict:
    """Every parameter of each sensor model (camera ranges, depth and odometry noise)."""
    from dataclasses import asdict

    from scanbot_sim_bridge.config import sensor_preset

    out = {}
    for name in sensors:
        cam, noise = sensor_preset(name)
        d = asdict(noise)
        d.pop("seed")
        out[name] = {"camera_min_range_m": cam.min_range_m, "camera_max_range_m": cam.max_range_m,
                     **d, "seed": "the scene seed"}  # fmt: skip
    return out


def _code_version() -> str:
    """The git commit the episodes run on (+ '-dirty' with uncommitted changes), if any;
    ``SCANBOT_CODE_VERSION`` when set (a run from a frozen copy of a commit's packages,
    ``scripts/snapshot.sh``)."""
    import subprocess

    if os.environ.get("SCANBOT_CODE_VERSION"):
        return os.environ["SCANBOT_CODE_VERSION"]

    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


if __name__ == "__main__":
    sys.exit(main())
