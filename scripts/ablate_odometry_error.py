"""How much of the estimated-pose loss the wheel odometry's yaw error causes: frontier episodes
with frame-to-model tracking (``slam_model``) on the realistic sensor, with the odometry's
error terms removed arm by arm, scene by scene, on *validation* houses (never evaluation
ones). Arms: ``realistic`` (as evaluated), ``no_yaw_error`` (the odometry's rotation noise,
yaw drift and turn-scale bias set to 0: what a perfect gyro would give the filter),
``no_odom_error`` (every odometry error 0; the depth noise stays). Each episode is paired with
the ground-truth-pose episode of the same house from ``--gt`` (an ``evaluate`` run dir) for
the SC ratio. One JSON line per episode in ``--out``/episodes.jsonl (resumable), the table in
``--out``/table.md (docs/perception.md, "What limits estimated-pose scans").

    python scripts/ablate_odometry_error.py --seeds 90000-90009 --gt runs/slam_val_s14 \\
        --out docs/results/slam_breakdown/odometry_ablation
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _ablation import run_cells

#: arm → the NoiseConfig fields set to 0
ARMS = {
    "realistic": (),
    "no_yaw_error": ("odom_angular_sigma", "odom_yaw_drift_radps", "odom_turn_bias"),
    "no_odom_error": ("odom_angular_sigma", "odom_yaw_drift_radps", "odom_turn_bias",
                      "odom_linear_sigma", "odom_linear_bias"),
}  # fmt: skip


def run_one(split: str, seed: int, arm: str, budget_m: float) -> dict:
    from scanbot_bringup.core.episode import Episode, EpisodeConfig
    from scanbot_sim_bridge.config import WorldConfig, with_sensor

    world = with_sensor(WorldConfig(), "realistic", seed)
    world = replace(world, noise=replace(world.noise, **{f: 0.0 for f in ARMS[arm]}))
    cfg = EpisodeConfig(split=split, seed=seed, pose_mode="slam_model", sensor="custom",
                        world=world, global_policy="frontier", local_policy="none",
                        max_distance_m=budget_m)  # fmt: skip
    t0 = time.perf_counter()
    res = Episode(cfg).run()
    gt, est = np.asarray(res.trajectory_gt), np.asarray(res.trajectory_est)
    err = np.hypot(*(est[:, :2] - gt[:, :2]).T)
    yaw = np.degrees(np.abs((est[:, 2] - gt[:, 2] + np.pi) % (2 * np.pi) - np.pi))
    return {"split": split, "seed": seed, "arm": arm, "sc": res.final["sc"]["0.05"],
            "oc": res.final["oc"], "distance_m": res.final["distance_m"],
            "termination": res.termination, "rmse_m": float(np.sqrt((err**2).mean())),
            "yaw_rmse_deg": float(np.sqrt((yaw**2).mean())),
            "wall_s": round(time.perf_counter() - t0, 1)}  # fmt: skip


def seeds_of(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", default="small")
    ap.add_argument("--seeds", default="90000-90009")
    ap.add_argument("--arms", default="realistic,no_yaw_error,no_odom_error")
    ap.add_argument("--budget-m", type=float, default=60.0)
    ap.add_argument("--gt", type=Path, required=True, help="evaluate run dir with GT episodes")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--report-only", action="store_true",
                    help="the table from the episodes already run (houses with every arm)")  # fmt: skip
    a = ap.parse_args()
    seeds = seeds_of(a.seeds)
    if min(seeds) >= 100_000:
        raise SystemExit("evaluation seeds (≥ 100000) are for judging, not for ablations")
    arms = a.arms.split(",")
    if a.report_only:
        path = a.out / "episodes.jsonl"
        rows = [json.loads(line) for line in path.read_text().splitlines()]
        have = {s for s in seeds if all(any(r["seed"] == s and r["arm"] == arm for r in rows)
                                        for arm in arms)}  # fmt: skip
        rows = [r for r in rows if r["seed"] in have]
    else:
        rows = run_cells(a.out, ("seed", "arm"), (seeds, arms),
                         lambda s, arm: run_one(a.split, s, arm, a.budget_m))  # fmt: skip
    gt = {}
    for s in seeds:
        f = a.gt / "episodes" / f"{a.split}_{s}_frontier_gt_realistic.json"
        if f.is_file():
            gt[s] = json.loads(f.read_text())["final"]["sc"]["0.05"]
    lines = ["| arm | n | SC@5 | SC ratio to GT poses (mean) | ≥ 0.9× | position RMSE m | "
             "yaw RMSE ° |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for arm in arms:
        rs = [r for r in rows if r["arm"] == arm and r["seed"] in gt and r["split"] == a.split]
        if not rs:
            continue
        ratio = np.array([r["sc"] / gt[r["seed"]] for r in rs])
        lines.append(f"| {arm} | {len(rs)} | {np.mean([r['sc'] for r in rs]):.3f} | "
                     f"{ratio.mean():.2f} | {int((ratio >= 0.9).sum())}/{len(rs)} | "
                     f"{np.mean([r['rmse_m'] for r in rs]):.3f} | "
                     f"{np.mean([r['yaw_rmse_deg'] for r in rs]):.2f} |")  # fmt: skip
    (a.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
