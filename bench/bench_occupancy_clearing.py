"""Cost of occupancy clearing in the quality map: ``QualityMap.update`` and ``occupancy()``
with clearing on (the default) and off (``clear_min_frames=0``), on the same frames.

Frames: 16 384 points each (a 128×128 depth frame), a third on the floor, the rest in the
obstacle band, within 3 m of a robot moving 5 cm per frame through the default 36 m map.
Writes ``bench/results/occupancy_clearing.json``; prints a markdown table.

    python bench/bench_occupancy_clearing.py [--frames 200]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from scanbot_perception.config import QualityMapConfig
from scanbot_perception.core.quality_map import QualityMap


def frames(n: int, rng) -> list[tuple[np.ndarray, tuple[float, float]]]:
    out = []
    for k in range(n):
        x0 = 0.05 * k
        r = rng.uniform(0.3, 3.0, 16384)
        a = rng.uniform(-0.8, 0.8, 16384)
        z = np.where(rng.random(16384) < 1 / 3, rng.uniform(0.0, 0.05, 16384),
                     rng.uniform(0.25, 1.3, 16384))  # fmt: skip
        pts = np.stack([x0 + r * np.cos(a), r * np.sin(a), z], axis=1)
        out.append((pts, (x0, 0.0)))
    return out


def timed(cfg: QualityMapConfig, data) -> dict:
    m = QualityMap(cfg)
    m.update(data[0][0], None, data[0][1])  # numba compile / warm-up
    up, occ = [], []
    for pts, xy in data[1:]:
        t0 = time.perf_counter()
        m.update(pts, None, xy)
        t1 = time.perf_counter()
        m.occupancy()
        t2 = time.perf_counter()
        up.append(t1 - t0)
        occ.append(t2 - t1)
    return {"update_ms": 1e3 * float(np.mean(up)), "occupancy_ms": 1e3 * float(np.mean(occ))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=200)
    a = ap.parse_args(argv)
    data = frames(a.frames, np.random.default_rng(0))
    on = QualityMapConfig()
    res = {
        "frames": a.frames,
        "on": timed(on, data),
        "off": timed(replace(on, clear_min_frames=0), data),
    }
    out = Path(__file__).parent / "results" / "occupancy_clearing.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    print("| clearing | update ms/frame | occupancy() ms |\n|---|---|---|")
    for k in ("off", "on"):
        print(f"| {k} | {res[k]['update_ms']:.2f} | {res[k]['occupancy_ms']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
