"""``scanbot degraded``: the degraded-sensing table (issue #17, item 4) from one command.

Frontier scans of held-out houses in the in-process runner with the realistic sensor and, one
at a time, a degradation on top of it (:data:`CONDITIONS`: 30 % random depth dropout, 3× depth
noise, wheel-slip bursts, 5 s camera freezes), in GT-pose and estimated-pose modes. Per episode
one JSON in ``--out`` (resumable: a finished one is kept); the table (``table.md``) gives per
condition and pose mode the mean final SC@5 / MC / OC, the distance, how the scans ended, the
frames the SLAM flagged degraded, the frozen frames and slip bursts, and the position error of
the estimated trajectory; each coverage figure also as a share of the undegraded run's on the
same houses.

    python -m scanbot_bringup.degraded --out runs/degraded --seeds 100000-100002
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from scanbot_common.core.seeds import BUDGET_M, EVAL_SEED_BASE, parse_seeds

#: name → NoiseConfig changes on top of the realistic preset ({} = the undegraded reference)
CONDITIONS: dict[str, dict] = {
    "realistic": {},
    "dropout_30": {"depth_dropout": 0.3},
    "noise_3x": {"depth_sigma_base_m": 3 * 0.0012, "depth_sigma_quadratic_per_m": 3 * 0.0019},
    "wheel_slip": {"slip_rate_hz": 1 / 20, "slip_duration_s": 1.0, "slip_factor": 0.3},
    "camera_freeze": {"freeze_rate_hz": 1 / 60, "freeze_duration_s": 5.0},
}
POSES = ("gt", "slam_model")


def episode_config(split: str, seed: int, condition: str, pose: str, budget_m: float):
    """The EpisodeConfig of one cell: frontier, the realistic sensor plus the condition."""
    from scanbot_bringup.core.episode import EpisodeConfig
    from scanbot_sim_bridge.config import WorldConfig, with_sensor

    if condition not in CONDITIONS:
        raise ValueError(f"condition: one of {', '.join(CONDITIONS)}, got {condition!r}")
    world = with_sensor(WorldConfig(), "realistic", seed)
    world = replace(world, noise=replace(world.noise, **CONDITIONS[condition]))
    return EpisodeConfig(split=split, seed=seed, pose_mode=pose, sensor="custom", world=world,
                         global_policy="frontier", local_policy="none",
                         max_distance_m=budget_m)  # fmt: skip


def summarise(res, condition: str, pose: str) -> dict:
    """The figures of one episode the table needs."""
    gt = np.asarray(res.trajectory_gt, float).reshape(-1, 3)
    est = np.asarray(res.trajectory_est, float).reshape(-1, 3)
    n = min(len(gt), len(est))
    rmse = float(np.sqrt(np.mean(np.sum((gt[:n, :2] - est[:n, :2]) ** 2, axis=1)))) if n else 0.0
    f, s = res.final, res.stats
    return {
        "condition": condition, "pose": pose, "split": res.scene["split"],
        "seed": res.scene["seed"], "termination": res.termination, "detail": res.detail,
        "sc": f["sc"]["0.05"], "mc": f["mc"], "oc": f["oc"], "distance_m": f["distance_m"],
        "frames": s["frames"], "degraded_frames": s["degraded_frames"],
        "frozen_frames": s.get("frozen_frames", 0), "slip_bursts": s.get("slip_bursts", 0),
        "collisions": s["collisions"], "position_rmse_m": rmse,
    }  # fmt: skip


def table(rows: list[dict]) -> str:
    ref = {(r["pose"], r["split"], r["seed"]): r for r in rows if r["condition"] == "realistic"}
    lines = [
        "| condition | pose | scans | SC@5 | MC | OC | SC / undegraded | OC / undegraded | "
        "distance m | ended | degraded frames | frozen frames | slip bursts | position RMSE m |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cond in CONDITIONS:
        for pose in POSES:
            rr = [r for r in rows if r["condition"] == cond and r["pose"] == pose]
            if not rr:
                continue

            def share(key, rr=rr):
                pairs = [(r[key], ref[(r["pose"], r["split"], r["seed"])][key]) for r in rr
                         if (r["pose"], r["split"], r["seed"]) in ref]  # fmt: skip
                ok = [a / b for a, b in pairs if b > 0]
                return f"{np.mean(ok):.2f}×" if ok else "–"

            ends: dict[str, int] = {}
            for r in rr:
                ends[r["termination"]] = ends.get(r["termination"], 0) + 1
            lines.append(
                f"| {cond} | {pose} | {len(rr)} | {np.mean([r['sc'] for r in rr]):.3f} | "
                f"{np.mean([r['mc'] for r in rr]):.3f} | {np.mean([r['oc'] for r in rr]):.3f} | "
                f"{share('sc')} | {share('oc')} | {np.mean([r['distance_m'] for r in rr]):.1f} | "
                f"{', '.join(f'{k} {v}' for k, v in sorted(ends.items()))} | "
                f"{sum(r['degraded_frames'] for r in rr)}/{sum(r['frames'] for r in rr)} | "
                f"{sum(r['frozen_frames'] for r in rr)} | {sum(r['slip_bursts'] for r in rr)} | "
                f"{np.mean([r['position_rmse_m'] for r in rr]):.3f} |"
            )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="scanbot degraded", description=__doc__.split("\n")[0])
    p.add_argument("--out", default="runs/degraded")
    p.add_argument("--split", default="small", choices=list(BUDGET_M))
    p.add_argument("--seeds", default="100000-100002", help="evaluation seeds")
    p.add_argument("--conditions", default=",".join(CONDITIONS))
    p.add_argument("--poses", default=",".join(POSES))
    p.add_argument("--budget-m", type=float, default=0.0, help="default: the split's budget")
    a = p.parse_args(argv)
    try:
        seeds = parse_seeds(a.seeds)
        if min(seeds) < EVAL_SEED_BASE:
            raise ValueError(f"--seeds: evaluation seeds only (≥ {EVAL_SEED_BASE})")
        conds = [c.strip() for c in a.conditions.split(",") if c.strip()]
        poses = [x.strip() for x in a.poses.split(",") if x.strip()]
        for c in conds:
            if c not in CONDITIONS:
                raise ValueError(f"--conditions: {c!r} is not one of {', '.join(CONDITIONS)}")
        for x in poses:
            if x not in POSES:
                raise ValueError(f"--poses: {x!r} is not one of {', '.join(POSES)}")
        budget = a.budget_m or BUDGET_M[a.split]
        if not (math.isfinite(budget) and budget > 0):
            raise ValueError(f"--budget-m: must be > 0, got {a.budget_m}")
    except ValueError as exc:
        p.error(str(exc))
    from scanbot_bringup.core.episode import run_episode

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for seed in seeds:
        for cond in conds:
            for pose in poses:
                f = out / f"{a.split}_{seed}_{cond}_{pose}.json"
                if f.exists():
                    continue
                res = run_episode(episode_config(a.split, seed, cond, pose, budget))
                row = summarise(res, cond, pose)
                f.write_text(json.dumps(row))
                print(f"{f.stem}: {row['termination']} SC {row['sc']:.3f} OC {row['oc']:.3f} "
                      f"{row['distance_m']:.1f} m", flush=True)  # fmt: skip
    rows = [json.loads(f.read_text()) for f in sorted(out.glob("*.json"))]
    text = table(rows)
    (out / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
