"""Real-time factor of the in-process episode runner: simulated time / wall time, per pose mode.

python bench/bench_episode.py [--distance-m 30] [--seeds 100000,100001]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _report  # noqa: E402

from scanbot_bringup.core.episode import Episode, EpisodeConfig  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--distance-m", type=float, default=30.0)
    p.add_argument("--seeds", default="100000,100001")
    args = p.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    rows = []
    cfg = EpisodeConfig(split="small", seed=seeds[0])
    cam = cfg.world.camera
    for pose in ("gt", "slam"):
        for seed in seeds:
            cfg = EpisodeConfig(
                split="small", seed=seed, pose_mode=pose, max_distance_m=args.distance_m
            )
            t0 = time.perf_counter()
            ep = Episode(cfg)
            setup_s = time.perf_counter() - t0
            res = ep.run()
            rows.append({"pose": pose, "seed": seed, "setup_s": setup_s, "wall_s": res.wall_s,
                         "sim_s": res.sim_s, "frames": res.stats["frames"],
                         "distance_m": res.final["distance_m"], "rtf": res.sim_s / res.wall_s})  # fmt: skip
            print(rows[-1], flush=True)
    md = ["## In-process episode runner (`bench/bench_episode.py`)", "",
          f"Small houses, frontier + greedy NBV, episodes capped at {args.distance_m:g} m, camera "
          f"{cam.width_px}×{cam.height_px} at {cfg.camera_rate_hz:g} Hz, control {cfg.control_rate_hz:g} "
          f"Hz, TSDF {100 * cfg.tsdf_voxel_m:g} cm. Real-time factor = simulated / wall time "
          "(excluding the one-off setup: scene ground truth).", "",
          "| pose mode | seed | setup (s) | wall (s) | sim time (s) | frames | ms/frame | RTF |",
          "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        md.append(f"| {r['pose']} | {r['seed']} | {r['setup_s']:.1f} | {r['wall_s']:.1f} | "
                  f"{r['sim_s']:.0f} | {r['frames']} | {1000 * r['wall_s'] / r['frames']:.0f} | "
                  f"{r['rtf']:.1f} |")  # fmt: skip
    command = (
        f"python bench/bench_episode.py --distance-m {args.distance_m:g} --seeds {args.seeds}"
    )
    _report.write("episode", {"rows": rows}, "\n".join(md), command)
    print("\n".join(md))


if __name__ == "__main__":
    main()
