"""The recorder's cost per closed segment as a bag grows (a long scan, a soak).

Writes one tiny message per 1 s segment for ``--segments`` segments (default 2400 = 40 min of
recording) into a bag with the default recorder's 22 topics, through the recorder's own writer
(``scanbot_bringup.core.bag.BagRecorder``), and reports the mean time of the write that closes a
segment (finishing the MCAP file, renaming it, rewriting metadata.yaml) over the first and the
last ten segments.

Run: ``source install/setup.bash && python bench/bench_bag_metadata.py``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _report import write  # noqa: E402

from scanbot_bringup.core.bag import TYPESTORE, BagRecorder  # noqa: E402

#: measured at commit 6192e9b (whole-document metadata dump per segment), same machine,
#: same command: the reference the incremental metadata is compared with
BEFORE_MS = {"first": 11.6, "last": 223.5, "segments": 2400}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--segments", type=int, default=2400)
    args = ap.parse_args()
    raw = TYPESTORE.serialize_cdr(TYPESTORE.types["std_msgs/msg/String"](data="x"),
                                  "std_msgs/msg/String")  # fmt: skip
    t = [0.0]
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        rec = BagRecorder(Path(tmp) / "bag", segment_s=1.0, clock=lambda: t[0])
        for k in range(22):
            rec.add_topic(f"/topic_{k}", "std_msgs/msg/String")
        for i in range(args.segments):
            t[0] = float(i)
            t0 = time.perf_counter()
            rec.write("/topic_0", i * 1_000_000_000, raw)
            times.append(time.perf_counter() - t0)
        rec.close()
        meta_kb = (Path(tmp) / "bag" / "metadata.yaml").stat().st_size / 1e3
    first = 1000 * sum(times[1:11]) / 10
    last = 1000 * sum(times[-10:]) / 10
    md = f"""## Recorder: cost of closing a segment as the bag grows (`bench/bench_bag_metadata.py`)

One tiny message per 1 s segment, {args.segments} segments ({args.segments / 60:.0f} min of
recording), the default recorder's 22 topics; the mean time of the write that closes a segment
(MCAP file finished and renamed, metadata.yaml rewritten), first vs last ten segments.

| metadata.yaml per segment | first 10 segments | last 10 segments |
|---|---|---|
| whole document dumped (before, commit 6192e9b, {BEFORE_MS["segments"]} segments) | {BEFORE_MS["first"]:.1f} ms | {BEFORE_MS["last"]:.1f} ms |
| per-segment entries rendered once, appended (now) | {first:.1f} ms | {last:.1f} ms |

metadata.yaml at the end: {meta_kb:.0f} kB. The file is still rewritten whole (written aside and
renamed in, so a crash leaves the previous one); only the YAML rendering of the growing lists is
no longer repeated."""
    write("bag_metadata", {"segments": args.segments, "first_ms": first, "last_ms": last,
                           "before_ms": BEFORE_MS, "metadata_kb": meta_kb}, md,
          "python bench/bench_bag_metadata.py")  # fmt: skip
    print(md)


if __name__ == "__main__":
    main()
