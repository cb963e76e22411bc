"""Pose trackers through the real perception pipeline: odometry alone, KISS-ICP on odometry
(``odometry_icp``) and frame-to-model tracking against the TSDF (``odometry_model``).

Drives: bench_perception's driver between random goals with a 360° turn in place every
``--spin-every-m`` metres (the missions' look-arounds: most of the wheels' drift comes from
turning), the evaluation's realistic sensor. Each drive is rendered once and fed to one
``PerceptionPipeline`` per mode (TSDF 3 cm, as the episodes). ``--seeds`` defaults to training
seeds 0–2 of small and medium (tuning); evaluation seeds (≥ 100000) only for the final table.

Run: ``source install/setup.bash && python bench/bench_slam_tracking.py [--seeds 0-2]
[--length-m 20] [--splits small,medium] [--modes odometry,odometry_icp,odometry_model]``.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _report import write  # noqa: E402
from bench_perception import drive  # noqa: E402

from scanbot_perception.config import PoseConfig, TSDFConfig  # noqa: E402
from scanbot_perception.core import metrics  # noqa: E402
from scanbot_perception.core.pipeline import PerceptionPipeline  # noqa: E402


def parse_seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def run_mode(mode: str, world, frames) -> dict:
    pipe = PerceptionPipeline(world.T_base_camera, PoseConfig(mode=mode),
                              TSDFConfig(voxel_size_m=0.03, block_count=30000))  # fmt: skip
    intr = world.intrinsics
    est, ms = [], []
    for f in frames:
        t0 = time.perf_counter()
        out = pipe.process(f.depth_m, intr, f.T_odom_base, f.instance_ids)
        ms.append((time.perf_counter() - t0) * 1000)
        est.append(out.estimate.T_map_base)
    gt = np.array([f.T_map_base for f in frames])
    slam = np.array(est)
    rpe = metrics.rpe(slam, gt, 1.0)
    return {"ate_m": metrics.ate_rmse(slam, gt), "rpe_m": rpe[0], "rpe_rad": rpe[1],
            "ms_per_frame": float(np.mean(ms[5:])),
            "degraded_share": pipe.degraded_frames / max(1, pipe.frames)}  # fmt: skip


_LINE = re.compile(r"^(\w+)/(\d+): ([\d.]+) m, (\d+) frames; (.*)$")
_MODE = re.compile(r"(\w+) ATE ([\d.]+) m \((\d+) ms, (\d+) % degraded\)")


def parse_log(text: str, modes: list[str]) -> list[dict]:
    """The rows of the per-drive lines this script prints (``split/seed: … m, … frames; mode
    ATE … m (… ms, … % degraded), …``)."""
    rows = []
    for line in text.splitlines():
        m = _LINE.match(line.strip())
        if not m:
            continue
        row = {"split": m[1], "seed": int(m[2]), "path_m": float(m[3]), "frames": int(m[4])}
        for mode, ate, ms, deg in _MODE.findall(m[5]):
            row[mode] = {"ate_m": float(ate), "ms_per_frame": float(ms),
                         "degraded_share": float(deg) / 100}  # fmt: skip
        if all(k in row for k in modes):
            rows.append(row)
    if not rows:
        raise SystemExit("--report-from: no complete drive line for the modes " + ",".join(modes))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-2")
    ap.add_argument("--splits", default="small,medium")
    ap.add_argument("--length-m", type=float, default=20.0)
    ap.add_argument("--spin-every-m", type=float, default=3.0)
    ap.add_argument("--modes", default="odometry,odometry_icp,odometry_model")
    ap.add_argument("--no-report", action="store_true", help="print only (tuning runs)")
    ap.add_argument("--note", default="", help="a sentence appended to the report (conditions)")
    ap.add_argument("--report-from", metavar="LOG", default="",
                    help="write the report from the lines a --no-report run printed to LOG "
                         "(ATE, ms/frame, degraded share; no RPE) instead of running")  # fmt: skip
    args = ap.parse_args()
    modes = args.modes.split(",")
    rows = parse_log(Path(args.report_from).read_text(), modes) if args.report_from else []
    for split in [] if args.report_from else args.splits.split(","):
        for seed in parse_seeds(args.seeds):
            _, world, frames = drive(split, seed, args.length_m, spin_every_m=args.spin_every_m)
            path = metrics.path_length(np.array([f.T_map_base for f in frames]))
            row = {"split": split, "seed": seed, "frames": len(frames), "path_m": path}
            for m in modes:
                row[m] = run_mode(m, world, frames)
            world.close()
            rows.append(row)
            print(f"{split}/{seed}: {path:.1f} m, {len(frames)} frames; " + ", ".join(
                f"{m} ATE {row[m]['ate_m']:.3f} m ({row[m]['ms_per_frame']:.0f} ms, "
                f"{100 * row[m]['degraded_share']:.0f} % degraded)" for m in modes), flush=True)  # fmt: skip
    if args.no_report:
        return
    head = " | ".join(f"ATE {m} m" for m in modes)
    lines = []
    for r in rows:
        cells = " | ".join(f"{r[m]['ate_m']:.3f}" for m in modes)
        ms = " / ".join(f"{r[m]['ms_per_frame']:.0f}" for m in modes)
        deg = " / ".join(f"{100 * r[m]['degraded_share']:.0f} %" for m in modes)
        lines.append(f"| {r['split']}/{r['seed']} | {r['path_m']:.1f} | {cells} | {ms} | {deg} |")
    mean = {m: {k: float(np.mean([r[m][k] for r in rows])) for k in rows[0][m]} for m in modes}
    seeds = sorted({r["seed"] for r in rows})
    splits = sorted({r["split"] for r in rows})
    best = {m: sum(r[m]["ate_m"] <= min(r[k]["ate_m"] for k in modes) for r in rows)
            for m in modes}  # fmt: skip
    within = {m: sum(r[m]["ate_m"] <= 0.01 * r["path_m"] for r in rows) for m in modes}
    md = f"""### Perception: pose trackers on drives with look-arounds (ATE)

{len(rows)} drives of {args.length_m:.0f} m (a 360° turn every {args.spin_every_m:g} m), seeds
{", ".join(map(str, seeds))} of {", ".join(splits)} (training seeds: the tracker's parameters were set on
them), the evaluation's realistic sensor, through `PerceptionPipeline`
(TSDF 3 cm). ATE: RMSE of x, y after rigid alignment. ms/frame: the whole pipeline (pose, TSDF,
object map, frame cloud), one core.

| scene | path m | {head} | ms/frame ({" / ".join(modes)}) | degraded |
|---|---|{"---|" * len(modes)}---|---|
{chr(10).join(lines)}
| **mean** | | {" | ".join(f"{mean[m]['ate_m']:.3f}" for m in modes)} | {" / ".join(f"{mean[m]['ms_per_frame']:.0f}" for m in modes)} | |

Lowest ATE in: {", ".join(f"{m} {best[m]}/{len(rows)}" for m in modes)}. ATE ≤ 1 % of the path:
{", ".join(f"{m} {within[m]}/{len(rows)}" for m in modes)}. {args.note}
"""
    cmd = "python bench/bench_slam_tracking.py " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items()
        if k not in ("no_report", "report_from", "note"))  # fmt: skip
    if args.report_from:
        cmd += f" --no-report (the report written from its printed lines: --report-from {args.report_from})"
    write("slam_tracking", {"runs": rows, "mean": mean, "args": vars(args)}, md, cmd)
    print(md)


if __name__ == "__main__":
    main()
