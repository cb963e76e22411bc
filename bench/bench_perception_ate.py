"""ATE/RPE of KISS-ICP-on-odometry vs odometry alone on noisy simulated drives (≥ 20 m each).

Scenes: seeds 0–9 of the small and medium splits alternately (parameters were
tuned on medium seeds 900–902 only). The driver is that of bench_perception.py, and so is the
sensor: exactly the evaluation's realistic one, ``sensor_preset("realistic")`` (0.35–4 m
structured-light depth noise with grazing and edge dropouts; wheel odometry with random 2 % /
5 % and systematic 1 % / 2 % distance / rotation errors; docs/sim.md, "Sensor models").

Run: ``source install/setup.bash && python bench/bench_perception_ate.py [--runs N]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _report import write  # noqa: E402
from bench_perception import NOISE, drive  # noqa: E402

from scanbot_perception.config import PoseConfig  # noqa: E402
from scanbot_perception.core import metrics  # noqa: E402
from scanbot_perception.core.cloud import depth_normals, depth_to_cloud  # noqa: E402
from scanbot_perception.core.pose import PoseEstimator  # noqa: E402


def run(split: str, seed: int, length_m: float, cfg: PoseConfig) -> dict:
    _, world, frames = drive(split, seed, length_m)
    est = PoseEstimator(cfg, world.T_base_camera)
    intr = world.intrinsics
    out, ms, degraded = [], [], 0
    for f in frames:
        t0 = time.perf_counter()
        c = depth_to_cloud(f.depth_m, intr, cfg.min_range_m, cfg.max_range_m)
        n = depth_normals(f.depth_m, intr)[c.pixels[:, 0], c.pixels[:, 1]]
        e = est.update(f.T_odom_base, c.points, n)
        ms.append((time.perf_counter() - t0) * 1000)
        out.append(e.T_map_base)
        degraded += int(e.degraded)
    gt = np.array([f.T_map_base for f in frames])
    odo = np.array([f.T_odom_base for f in frames])
    slam = np.array(out)
    length = metrics.path_length(gt)
    rpe_o, rpe_s = metrics.rpe(odo, gt, 1.0), metrics.rpe(slam, gt, 1.0)
    return {
        "split": split, "seed": seed, "frames": len(frames), "path_m": length,
        "ate_odom_m": metrics.ate_rmse(odo, gt), "ate_slam_m": metrics.ate_rmse(slam, gt),
        "rpe_odom_m": rpe_o[0], "rpe_slam_m": rpe_s[0],
        "rpe_odom_rad": rpe_o[1], "rpe_slam_rad": rpe_s[1],
        "ms_per_frame": float(np.mean(ms[5:])), "degraded_share": degraded / len(frames),
    }  # fmt: skip


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--length-m", type=float, default=22.0)
    ap.add_argument("--dev", action="store_true", help="the tuning seeds 900–902 (no report)")
    args = ap.parse_args()
    cfg = PoseConfig()
    if args.dev:
        scenes = [("medium", 900 + i) for i in range(3)]
    else:
        scenes = [("small" if i % 2 == 0 else "medium", i) for i in range(args.runs)]
    rows = []
    for split, seed in scenes:
        r = run(split, seed, args.length_m, cfg)
        rows.append(r)
        print(
            f"{split}/{seed}: {r['path_m']:.1f} m, ATE odom {r['ate_odom_m']:.3f} slam "
            f"{r['ate_slam_m']:.3f} m, {r['ms_per_frame']:.1f} ms/frame",
            flush=True,
        )
    if args.dev:
        return
    table = "\n".join(
        f"| {r['split']}/{r['seed']} | {r['path_m']:.1f} | {r['ate_odom_m']:.3f} | "
        f"{r['ate_slam_m']:.3f} | {100 * r['ate_slam_m'] / r['path_m']:.2f} % | "
        f"{r['rpe_odom_m']:.3f} / {r['rpe_slam_m']:.3f} | "
        f"{r['rpe_odom_rad']:.4f} / {r['rpe_slam_rad']:.4f} | {r['ms_per_frame']:.1f} | "
        f"{100 * r['degraded_share']:.0f} % |"
        for r in rows
    )
    mean = {
        k: float(np.mean([r[k] for r in rows])) for k in rows[0] if isinstance(rows[0][k], float)
    }
    ok_pct = sum(r["ate_slam_m"] <= 0.01 * r["path_m"] for r in rows)
    ok_half = sum(r["ate_slam_m"] <= 0.5 * r["ate_odom_m"] for r in rows)
    md = f"""### Perception: pose accuracy (ATE / RPE)

KISS-ICP 1.3.0 refining noisy wheel odometry (`PoseConfig()` defaults, planar, degeneracy-aware)
vs odometry alone, on {len(rows)} drives of ≥ {args.length_m:.0f} m through generated houses
(scene seeds 0, 1, …: the training range of scanbot_common.core.seeds — KISS-ICP was never tuned on them; its parameters were set on medium 900–902). Default camera 128×128 at 10 Hz with the
evaluation's realistic sensor (`sensor_preset("realistic")`, docs/sim.md "Sensor models"):
{", ".join(f"{k} {v}" for k, v in NOISE.items())}. ATE: RMSE of x, y after rigid alignment;
RPE over 1 m segments.

| scene | path m | ATE odom m | ATE slam m | ATE slam / path | RPE m odom / slam | RPE rad odom / slam | ms/frame | degraded |
|---|---|---|---|---|---|---|---|---|
{table}
| **mean** | {mean["path_m"]:.1f} | {mean["ate_odom_m"]:.3f} | {mean["ate_slam_m"]:.3f} | {100 * mean["ate_slam_m"] / mean["path_m"]:.2f} % | {mean["rpe_odom_m"]:.3f} / {mean["rpe_slam_m"]:.3f} | {mean["rpe_odom_rad"]:.4f} / {mean["rpe_slam_rad"]:.4f} | {mean["ms_per_frame"]:.1f} | {100 * mean["degraded_share"]:.0f} % |

Targets: ATE ≤ 1 % of the path in {ok_pct}/{len(rows)} runs; ATE ≤ ½ odometry ATE in {ok_half}/{len(rows)} runs.
"""
    write("perception_ate", {"runs": rows, "mean": mean, "noise": NOISE}, md,
          "python bench/bench_perception_ate.py" + (f" --runs {args.runs}" if args.runs != 10 else ""))  # fmt: skip
    print(md)


if __name__ == "__main__":
    main()
