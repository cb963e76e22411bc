"""How long the end-of-scan bag merge (`consolidate_bag`) takes, against rosbags' reader/writer.

A scan records its bag in one-second segments (crash safety, `scanbot_bringup.core.bag`) and
merges them into one MCAP file at the end; that merge was the largest part of the time a
`make scan` spends after its mission (16.8 s for a 25 m scan, docs/benchmarks.md, "Scan wall
time"). This builds a segmented bag with the recorder itself — from a scan's bag (``--bag
runs/<time>/bag``: its messages re-recorded into segments of ``--segment-s`` seconds of message
time) or, without ``--bag``, a synthetic one shaped like a default scan's (the same 22 topics,
their rates and message sizes, 200 s) — and merges a copy of it twice: with the shipped
`consolidate_bag` (the ``mcap`` library, record by record) and with the reference it replaced
(rosbags ``Reader`` → ``Writer``). Both results are read back with rosbags and must hold the
segments' messages with the same QoS (``consolidate_bag``'s in time order; rosbags reads a
multi-file bag file by file), or the script fails.

Run: ``source install/setup.bash && python bench/bench_bag_merge.py [--bag DIR]
[--segment-s 1.0]``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _report import write  # noqa: E402

# (topic, type, Hz, bytes per message, durability) of a default scan's bag, from the bag of a
# 60 m graph scan of small/100000 (message counts and sizes over its 300 s)
SCAN_TOPICS = [
    ("/scanbot/occupancy", "nav_msgs/msg/OccupancyGrid", 1.0, 510_000, "transient_local"),
    ("/scanbot/map_cloud", "sensor_msgs/msg/PointCloud2", 0.07, 3_400_000, "transient_local"),
    ("/camera/depth/image_raw", "sensor_msgs/msg/Image", 2.0, 65_600, "volatile"),
    ("/camera/instances/image_raw", "sensor_msgs/msg/Image", 2.0, 65_600, "volatile"),
    ("/scanbot/object_map", "sensor_msgs/msg/PointCloud2", 0.2, 360_000, "transient_local"),
    ("/odom", "nav_msgs/msg/Odometry", 50.0, 720, "volatile"),
    ("/sim/ground_truth/odom", "nav_msgs/msg/Odometry", 50.0, 712, "volatile"),
    ("/scanbot/path", "nav_msgs/msg/Path", 10.0, 1_050, "volatile"),
    ("/tf", "tf2_msgs/msg/TFMessage", 50.0, 106, "volatile"),
    ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", 5.0, 610, "volatile"),
    ("/scanbot/pose", "geometry_msgs/msg/PoseStamped", 2.0, 1_420, "volatile"),
    ("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo", 2.0, 764, "volatile"),
    ("/cmd_vel", "geometry_msgs/msg/Twist", 10.0, 52, "volatile"),
    ("/scanbot/markers", "visualization_msgs/msg/MarkerArray", 0.5, 512, "transient_local"),
    ("/scanbot/mission", "std_msgs/msg/String", 1.0, 190, "transient_local"),
    ("/scanbot/progress", "std_msgs/msg/String", 0.5, 210, "volatile"),
    ("/sim/scene", "std_msgs/msg/String", 0.0, 12_292, "transient_local"),
    ("/scanbot/navigation_result", "std_msgs/msg/String", 0.1, 104, "volatile"),
    ("/scanbot/nbv_goal", "geometry_msgs/msg/PoseStamped", 0.05, 76, "volatile"),
    ("/camera/instances/categories", "std_msgs/msg/String", 0.0, 432, "transient_local"),
    ("/scanbot/roi_goal", "geometry_msgs/msg/PoseStamped", 0.05, 76, "volatile"),
    ("/tf_static", "tf2_msgs/msg/TFMessage", 0.0, 124, "transient_local"),
]


def record_synthetic(dst: Path, seconds: float, segment_s: float) -> None:
    """A bag shaped like a scan's: each topic at its rate with payloads of its size (smooth
    values plus noise, so they compress about as real maps and depth images do); latched
    topics without a rate once at the start."""
    from scanbot_bringup.core.bag import BagRecorder, make_qos

    rng = np.random.default_rng(0)
    now = [0.0]
    events = []
    for topic, _, hz, size, _ in SCAN_TOPICS:
        times = [0.0] if hz == 0 else np.arange(0.0, seconds, 1.0 / hz)
        events += [(float(t), topic, size) for t in times]
    events.sort()
    with BagRecorder(dst, segment_s=segment_s, clock=lambda: now[0]) as rec:
        for topic, msgtype, _, _, durability in SCAN_TOPICS:
            rec.add_topic(topic, msgtype, make_qos("reliable", durability, 1))
        for t, topic, size in events:
            now[0] = t
            ramp = (np.arange(size) // 64 % 251).astype(np.uint8)
            noise = rng.integers(0, 4, size, dtype=np.uint8)
            rec.write(topic, 1_000_000_000 + int(t * 1e9), (ramp + noise).tobytes())


def resegment(src: Path, dst: Path, segment_s: float) -> None:
    """The messages of the bag ``src`` recorded again into segments of ``segment_s`` seconds
    of message time."""
    from rosbags.rosbag2 import Reader

    from scanbot_bringup.core.bag import BagRecorder

    now = [0.0]
    with Reader(src) as r, BagRecorder(dst, segment_s=segment_s, clock=lambda: now[0]) as rec:
        for c in r.connections:
            q = c.ext.offered_qos_profiles
            rec.add_topic(c.topic, c.msgtype, q[0] if q else None)
        t0 = None
        for c, ts, raw in r.messages():
            t0 = ts if t0 is None else t0
            now[0] = (ts - t0) / 1e9
            rec.write(c.topic, ts, raw)


def reference_merge(path: Path) -> None:
    """The merge `consolidate_bag` replaced: rosbags' reader over all segments into rosbags'
    writer (zstd chunks), into ``path/.ref`` (timed only; the bag is not switched to it)."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer

    from scanbot_bringup.core.bag import TYPESTORE

    out = path / ".ref"
    with Reader(path) as reader:
        w = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
        w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        w.open()
        conns = {}
        for c in reader.connections:
            if c.topic not in conns:
                conns[c.topic] = w.add_connection(
                    c.topic, c.msgtype, typestore=TYPESTORE,
                    offered_qos_profiles=c.ext.offered_qos_profiles)  # fmt: skip
        for conn, ts, raw in reader.messages():
            w.write(conns[conn.topic], ts, raw)
        w.close()


def contents(path: Path):
    from rosbags.rosbag2 import Reader

    with Reader(path) as r:
        msgs = [(c.topic, ts, bytes(raw)) for c, ts, raw in r.messages()]
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    return msgs, qos


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bag", type=Path, help="a scan's bag directory (default: a synthetic one)")
    ap.add_argument("--segment-s", type=float, default=1.0)
    ap.add_argument("--seconds", type=float, default=200.0, help="length of the synthetic bag")
    args = ap.parse_args()
    from scanbot_bringup.core.bag import consolidate_bag

    with tempfile.TemporaryDirectory(prefix="bench_bag_merge_") as tmp:
        seg = Path(tmp) / "bag"
        if args.bag:
            resegment(args.bag, seg, args.segment_s)
            source = f"the bag {args.bag} re-recorded in {args.segment_s:g} s segments"
        else:
            record_synthetic(seg, args.seconds, args.segment_s)
            source = (
                f"a synthetic {args.seconds:g} s scan-shaped bag, {args.segment_s:g} s segments"
            )
        info = yaml.safe_load((seg / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        n_seg, n_msg = len(info["relative_file_paths"]), info["message_count"]
        mb = sum(f.stat().st_size for f in seg.glob("*.mcap")) / 1e6
        before, _ = contents(seg)
        ref, new = Path(tmp) / "ref", Path(tmp) / "new"
        shutil.copytree(seg, ref)
        shutil.copytree(seg, new)
        t = time.perf_counter()
        reference_merge(ref)
        t_ref = time.perf_counter() - t
        t = time.perf_counter()
        out = consolidate_bag(new)
        t_new = time.perf_counter() - t
        ref_msgs, ref_qos = contents(ref / ".ref")
        new_msgs, new_qos = contents(new)
        in_time_order = sorted(before, key=lambda m: m[1])  # rosbags reads file by file
        if not (new_msgs == in_time_order == sorted(ref_msgs, key=lambda m: m[1])
                and new_qos == ref_qos):  # fmt: skip
            sys.exit("FAIL: the merged bags differ from the segments or from each other")
        out_mb = out.stat().st_size / 1e6
    data = {"source": source, "segments": n_seg, "messages": n_msg, "segments_mb": round(mb, 1),
            "merged_mb": round(out_mb, 1), "rosbags_s": round(t_ref, 2),
            "consolidate_bag_s": round(t_new, 2)}  # fmt: skip
    print(data)
    md = (
        f"## Bag merge at the end of a scan{' (a real scan bag)' if args.bag else ''} "
        "(`bench/bench_bag_merge.py`)\n\n"
        f"{source}: {n_seg} segments, {n_msg} messages, {mb:.1f} MB of zstd segments → "
        f"one {out_mb:.1f} MB MCAP file. Both merges give the same messages "
        "with the same QoS, `consolidate_bag` in time order (checked by the script).\n\n"
        "| merge | seconds |\n|---|---|\n"
        f"| rosbags `Reader` → `Writer` (before) | {t_ref:.2f} |\n"
        f"| `consolidate_bag` with the `mcap` library (now) | {t_new:.2f} |\n\n"
        "Most of the rosbags time is its pure-Python YAML parser reading every segment's channel "
        "QoS (85 % of the samples under cProfile for a 199-segment scan bag)."
    )
    cmd = "python bench/bench_bag_merge.py" + (f" --bag {args.bag}" if args.bag else "")
    # a scan's bag and the synthetic one each keep their own section of the page
    write("bag_merge_scan" if args.bag else "bag_merge", data, md, cmd)


if __name__ == "__main__":
    main()
