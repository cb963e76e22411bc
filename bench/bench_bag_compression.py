"""Bag size with and without MCAP chunk compression, and the recorder's CPU, on a scan bag.

Every message of BAG is written twice through the recorder's own writer
(``scanbot_bringup.core.bag.BagRecorder``, one segment per second of messages, then
``consolidate_bag`` as ``scan`` does): uncompressed (what bags were before) and with zstd
chunks (the default). Reports the total size of each, the ratio, the write time, and the
payload of the largest topics; checks the compressed copy reads back message for message.

Run: ``source install/setup.bash && python bench/bench_bag_compression.py runs/<scan>/bag``
(any rosbag2 bag ``scan`` recorded).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _report import write  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402

from scanbot_bringup.core.bag import BagRecorder, consolidate_bag, read_bag  # noqa: E402


class _MessageClock:
    """The recorder's segment clock driven by the messages' own stamps (seconds)."""

    t = 0.0

    def __call__(self) -> float:
        return self.t


def rewrite(src: Path, dst: Path, compression: str) -> dict:
    """Record every message of ``src`` into ``dst`` as the recorder does (1 s segments of the
    messages' own time), then consolidate; the recording's CPU time is the recorder's cost."""
    with Reader(src) as reader:
        conns = [(c.topic, c.msgtype, c.ext.offered_qos_profiles) for c in reader.connections]
        msgs = [(c.topic, ts, bytes(raw)) for c, ts, raw in reader.messages()]
    clock = _MessageClock()
    t0 = time.process_time()
    rec = BagRecorder(dst, segment_s=1.0, clock=clock, compression=compression)
    for topic, msgtype, qos in conns:
        rec.add_topic(topic, msgtype, qos[0] if qos else None)
    for topic, ts, raw in msgs:
        clock.t = ts / 1e9
        rec.write(topic, ts, raw)
    rec.close()
    record_cpu_s = time.process_time() - t0
    segments = rec._seg_index
    t1 = time.perf_counter()
    consolidate_bag(dst)
    return {"bytes": sum(f.stat().st_size for f in dst.glob("*.mcap")),
            "record_cpu_s": record_cpu_s, "segments": segments,
            "consolidate_s": time.perf_counter() - t1}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("bag", type=Path)
    args = ap.parse_args()
    payload: Counter = Counter()
    count = 0
    for topic, _, _, raw in read_bag(args.bag):
        payload[topic] += len(raw)
        count += 1
    with tempfile.TemporaryDirectory() as tmp:
        plain = rewrite(args.bag, Path(tmp) / "none", "none")
        zstd = rewrite(args.bag, Path(tmp) / "zstd", "zstd")
        back = sum(1 for _ in read_bag(Path(tmp) / "zstd"))
        if back != count:
            raise SystemExit(f"compressed copy holds {back} messages, the bag {count}")
    ratio = plain["bytes"] / zstd["bytes"]
    top = payload.most_common(5)
    rows = "\n".join(f"| `{t}` | {b / 1e6:.1f} MB |" for t, b in top)
    md = f"""## Bag size: zstd MCAP chunk compression (`bench/bench_bag_compression.py`)

A recorded `scan` bag ({count} messages, {sum(payload.values()) / 1e6:.1f} MB of CDR payload)
recorded again by the recorder's writer both ways (1 s segments of the messages' own time,
then consolidated as `scan` does).

| | size | recorder CPU ({zstd["segments"]} segments of 1 s) | consolidation |
|---|---|---|---|
| uncompressed (before) | {plain["bytes"] / 1e6:.1f} MB | {plain["record_cpu_s"]:.1f} s | {plain["consolidate_s"]:.1f} s |
| zstd chunks (default) | {zstd["bytes"] / 1e6:.1f} MB | {zstd["record_cpu_s"]:.1f} s | {zstd["consolidate_s"]:.1f} s |
| **ratio** (target ≥ 5×) | **{ratio:.1f}×** | | |

Largest topics (uncompressed payload):

| topic | payload |
|---|---|
{rows}

The compressed copy reads back message for message (rosbags)."""
    data = {"messages": count, "payload_bytes": sum(payload.values()), "uncompressed": plain,
            "zstd": zstd, "ratio": ratio, "top_topics": dict(top)}  # fmt: skip
    write("bag_compression", data, md, f"python bench/bench_bag_compression.py {args.bag}")
    print(md)


if __name__ == "__main__":
    main()
