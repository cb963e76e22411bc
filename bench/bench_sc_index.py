"""What sampling scene completeness costs an episode: the incremental `SurfaceCoverage.nearest`
against a full pass over every TSDF voxel, call by call, on one in-process episode.

The evaluation samples its metrics every metre of travel; a full pass visits every voxel of
the map each time, so its cost grows with the map and an extra-large house spent 77 % of its
CPU in it (py-spy on a running XL frontier episode, docs/benchmarks.md). The incremental pass
keeps the last distances and recomputes only the samples near the blocks integrated since.
Both run at every metric sample of one episode (frontier, GT poses, realistic sensor) and
must agree exactly, or the script fails. A validation seed by default (nothing here tunes,
but evaluation seeds are for judging).

Run: ``source install/setup.bash && python bench/bench_sc_index.py [--split large] [--seed
90000] [--max-distance-m 80]``.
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


class TimedCoverage:
    """Stands in for the episode's SurfaceCoverage: each call runs the incremental pass (whose
    result the episode uses) and a full pass, times both and checks they agree."""

    def __init__(self, inner, points, max_eps_m):
        from scanbot_bringup.core.sc_index import SurfaceCoverage

        self.inc, self.full = inner, SurfaceCoverage(points, max_eps_m)
        self.inc_ms: list[float] = []
        self.full_ms: list[float] = []
        self.blocks: list[int] = []

    def completeness(self, tsdf, weights_m2, epsilons_m):
        t0 = time.perf_counter()
        got = self.inc.completeness(tsdf, weights_m2, epsilons_m)
        t1 = time.perf_counter()
        d_full = self.full.nearest(tsdf, full=True)
        t2 = time.perf_counter()
        if not np.array_equal(self.inc._finish(self.inc._cache[3]), d_full):
            raise SystemExit("incremental SC distances differ from the full pass")
        self.inc_ms.append((t1 - t0) * 1e3)
        self.full_ms.append((t2 - t1) * 1e3)
        self.blocks.append(tsdf.blocks_used)
        return got


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", default="large")
    ap.add_argument("--seed", type=int, default=90_000)
    ap.add_argument("--max-distance-m", type=float, default=80.0)
    args = ap.parse_args()
    from scanbot_bringup.core import metrics
    from scanbot_bringup.core.episode import Episode, EpisodeConfig

    ep = Episode(EpisodeConfig(split=args.split, seed=args.seed, global_policy="frontier",
                               local_policy="none", sensor="realistic",
                               max_distance_m=args.max_distance_m))  # fmt: skip
    g = ep.gt
    timed = TimedCoverage(g.coverage, g.samples.points, max(metrics.SC_EPSILONS_M))
    g.coverage = timed
    t0 = time.perf_counter()
    res = ep.run()
    wall = time.perf_counter() - t0
    inc, full = np.array(timed.inc_ms), np.array(timed.full_ms)
    data = {
        "split": args.split, "seed": args.seed, "distance_m": res.final["distance_m"],
        "frames": res.stats["frames"], "calls": len(inc), "blocks_at_end": timed.blocks[-1],
        "gt_samples": len(g.samples.points), "final_sc": res.final["sc"]["0.05"],
        "incremental_ms_mean": float(inc.mean()), "incremental_ms_p95": float(np.percentile(inc, 95)),
        "full_ms_mean": float(full.mean()), "full_ms_p95": float(np.percentile(full, 95)),
        "full_ms_last10": float(full[-10:].mean()), "incremental_ms_last10": float(inc[-10:].mean()),
        "incremental_s_total": float(inc.sum() / 1e3), "full_s_total": float(full.sum() / 1e3),
        "episode_wall_s_with_both": wall,
    }  # fmt: skip
    md = (
        "### Scene completeness sampling: incremental vs full pass (`bench/bench_sc_index.py`)\n\n"
        f"One frontier episode ({args.split}/{args.seed}, GT poses, realistic sensor, "
        f"{data['distance_m']:.0f} m, {data['frames']} frames, {data['calls']} metric samples, "
        f"{data['blocks_at_end']} TSDF blocks and {data['gt_samples']} GT samples at the end); "
        "both passes at every sample, equal every time.\n\n"
        "| pass | mean ms | p95 ms | last 10 samples, mean ms | whole episode s |\n|---|---|---|---|---|\n"
        f"| full (every voxel, before) | {data['full_ms_mean']:.1f} | {data['full_ms_p95']:.1f} | "
        f"{data['full_ms_last10']:.1f} | {data['full_s_total']:.1f} |\n"
        f"| incremental (blocks integrated since the last sample) | {data['incremental_ms_mean']:.1f} | "
        f"{data['incremental_ms_p95']:.1f} | {data['incremental_ms_last10']:.1f} | "
        f"{data['incremental_s_total']:.1f} |\n"
    )
    cmd = (f"python bench/bench_sc_index.py --split {args.split} --seed {args.seed} "
           f"--max-distance-m {args.max_distance_m:g}")  # fmt: skip
    write("sc_index", data, md, cmd)
    print(md)


if __name__ == "__main__":
    main()
