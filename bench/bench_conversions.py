"""Cost of the message⇄numpy conversions every node runs per frame.

python bench/bench_conversions.py
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _report  # noqa: E402

from scanbot_common import conversions as cv  # noqa: E402


def _time_ms(fn, repeat: int = 50) -> float:
    fn()
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(samples)


def main() -> None:
    rng = np.random.default_rng(0)
    rows = []
    for w, h in ((320, 240), (640, 480)):
        depth = rng.uniform(0.3, 8.0, (h, w)).astype(np.float32)
        depth[rng.random((h, w)) < 0.05] = np.nan
        for enc in ("32FC1", "16UC1"):
            msg = cv.metres_to_depth_image(depth, "cam", 0, enc)
            rows.append(
                (f"depth Image {w}×{h} {enc}",
                 _time_ms(lambda d=depth, e=enc: cv.metres_to_depth_image(d, "cam", 0, e)),
                 _time_ms(lambda m=msg: cv.depth_image_to_metres(m)))
            )  # fmt: skip
        ids = rng.integers(0, 200, (h, w)).astype(np.int32)
        imsg = cv.ids_to_instance_image(ids, "cam")
        rows.append(
            (f"instance Image {w}×{h} 16UC1",
             _time_ms(lambda i=ids: cv.ids_to_instance_image(i, "cam")),
             _time_ms(lambda m=imsg: cv.instance_image_to_ids(m)))
        )  # fmt: skip
    xyz = rng.normal(size=(50_000, 3)).astype(np.float32)
    inst = rng.integers(0, 100, 50_000)
    cmsg = cv.points_to_cloud(xyz, "map", 0, inst)
    rows.append(
        ("PointCloud2 50k x,y,z,instance",
         _time_ms(lambda: cv.points_to_cloud(xyz, "map", 0, inst)),
         _time_ms(lambda: cv.cloud_to_points(cmsg)))
    )  # fmt: skip
    md = ["## Message conversions (`bench/bench_conversions.py`)", "",
          "Median of 50 calls. *to msg* = numpy → message, *from msg* = message → numpy, "
          "both including validation.", "",
          "| message | to msg (ms) | from msg (ms) |", "|---|---|---|"]  # fmt: skip
    md += [f"| {name} | {a:.3f} | {b:.3f} |" for name, a, b in rows]
    data = {"rows": [{"message": n, "to_msg_ms": a, "from_msg_ms": b} for n, a, b in rows]}
    _report.write("conversions", data, "\n".join(md), "python bench/bench_conversions.py")
    print("\n".join(md))


if __name__ == "__main__":
    main()
