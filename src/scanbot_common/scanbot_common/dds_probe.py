"""Cross-process DDS probe: a publisher and a subscriber of ScanBot-sized messages.

Used by the system tests and by ``bench/bench_dds.py`` to measure loss and latency::

    python -m scanbot_common.dds_probe pub --kind image640 --rate-hz 30 --count 150
    python -m scanbot_common.dds_probe sub --kind image640 --count 150 --timeout-s 20

The subscriber prints one JSON line: received, lost, latency p50/p95 (ms), payload checks.
Latency is wall clock (publisher stamp → subscriber callback after conversion to numpy), valid
because both ends run on one machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zlib

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import Image, PointCloud2

from scanbot_common import conversions as cv
from scanbot_common import qos

KINDS = {
    "image320": (Image, (240, 320)),
    "image640": (Image, (480, 640)),
    "cloud50k": (PointCloud2, (50_000,)),
}
TOPIC = "/scanbot_probe/data"


def make_message(kind: str, seq: int):
    rng = np.random.default_rng(seq)
    msg_type, shape = KINDS[kind]
    if msg_type is Image:
        msg = cv.metres_to_depth_image(
            rng.uniform(0.3, 8.0, shape).astype(np.float32), "cam", time.time_ns()
        )
    else:
        xyz = rng.normal(size=(shape[0], 3)).astype(np.float32)
        msg = cv.points_to_cloud(xyz, "map", time.time_ns(), rng.integers(0, 50, shape[0]))
    msg.header.frame_id = f"{seq}:{zlib.crc32(bytes(msg.data))}"
    return msg


def run_pub(args) -> int:
    msg_type, _ = KINDS[args.kind]
    node = rclpy.create_node("scanbot_probe_pub")
    pub = node.create_publisher(msg_type, TOPIC, qos.qos_from_name(args.qos))
    deadline = time.monotonic() + args.timeout_s
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    if pub.get_subscription_count() == 0:
        print("probe pub: no subscriber matched", file=sys.stderr)
        return 2
    time.sleep(args.settle_s)  # let the subscriber finish matching all its endpoints
    period = 1.0 / args.rate_hz
    messages = [make_message(args.kind, i) for i in range(min(args.count, 8))]
    t0 = time.monotonic()
    for i in range(args.count):
        msg = messages[i % len(messages)]
        msg.header.frame_id = f"{i}:{zlib.crc32(bytes(msg.data))}"
        msg.header.stamp = cv.ns_to_time(time.time_ns())
        pub.publish(msg)
        sleep = t0 + (i + 1) * period - time.monotonic()
        if sleep > 0:
            time.sleep(sleep)
    time.sleep(args.linger_s)
    node.destroy_node()
    return 0


def run_sub(args) -> int:
    msg_type, _ = KINDS[args.kind]
    node = rclpy.create_node("scanbot_probe_sub")
    seen: dict[int, float] = {}
    corrupt = 0

    def on_msg(msg):
        nonlocal corrupt
        now = time.time_ns()
        if msg_type is Image:
            cv.depth_image_to_metres(msg)
        else:
            cv.cloud_to_points(msg)
        seq, crc = msg.header.frame_id.split(":")
        if zlib.crc32(bytes(msg.data)) != int(crc):
            corrupt += 1
        seen[int(seq)] = (now - cv.time_to_ns(msg.header.stamp)) / 1e6

    node.create_subscription(msg_type, TOPIC, on_msg, qos.qos_from_name(args.qos))
    deadline = time.monotonic() + args.timeout_s
    last_new = None
    while time.monotonic() < deadline and len(seen) < args.count:
        n = len(seen)
        rclpy.spin_once(node, timeout_sec=0.05)
        if len(seen) != n:
            last_new = time.monotonic()
        if last_new is not None and time.monotonic() - last_new > args.idle_s:
            break
    lat = np.array(list(seen.values())) if seen else np.array([np.nan])
    print(
        json.dumps(
            {
                "kind": args.kind,
                "qos": args.qos,
                "expected": args.count,
                "received": len(seen),
                "lost": args.count - len(seen),
                "corrupt": corrupt,
                "latency_p50_ms": float(np.nanpercentile(lat, 50)),
                "latency_p95_ms": float(np.nanpercentile(lat, 95)),
            }
        ),
        flush=True,
    )
    node.destroy_node()
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("role", choices=["pub", "sub"])
    p.add_argument("--kind", choices=sorted(KINDS), default="image640")
    p.add_argument("--qos", choices=sorted(qos.PROFILES), default="sensor")
    p.add_argument("--rate-hz", type=float, default=30.0)
    p.add_argument("--count", type=int, default=150)
    p.add_argument("--timeout-s", type=float, default=30.0)
    p.add_argument("--settle-s", type=float, default=1.0)
    p.add_argument("--linger-s", type=float, default=1.0)
    p.add_argument(
        "--idle-s", type=float, default=3.0, help="sub: stop after this long without news"
    )
    args = p.parse_args(argv)
    rclpy.init()
    try:
        return run_pub(args) if args.role == "pub" else run_sub(args)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
