"""Cross-process publish/subscribe at 30 Hz: the shipped Fast DDS profile vs Fast DDS defaults.

    python bench/bench_dds.py [--count 150]

Each case starts a subscriber and a publisher process (``scanbot_common.dds_probe``) on a
private domain, with localhost discovery, and records messages lost and latency p50/p95.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _report  # noqa: E402

from scanbot_common import dds  # noqa: E402
from scanbot_common.dds import allocate_domain_id  # noqa: E402

KINDS = {"image320": "Image 320×240 32FC1 (300 KB)", "image640": "Image 640×480 32FC1 (1.2 MB)",
         "cloud50k": "PointCloud2 50k points (800 KB)"}  # fmt: skip


def run_case(kind: str, qos: str, use_profile: bool, count: int, rate_hz: float) -> dict:
    with allocate_domain_id() as domain:
        env = dds.node_environment(domain_id=domain, use_profile=use_profile)
        args = ["--kind", kind, "--qos", qos, "--count", str(count), "--rate-hz", str(rate_hz)]
        probe = [sys.executable, "-m", "scanbot_common.dds_probe"]
        sub = subprocess.Popen([*probe, "sub", *args, "--timeout-s", "60"], env=env,
                               stdout=subprocess.PIPE, text=True)  # fmt: skip
        pub = subprocess.Popen([*probe, "pub", *args, "--timeout-s", "30"], env=env)
        out, _ = sub.communicate(timeout=180)
        pub.wait(timeout=60)
    result = json.loads(out.strip().splitlines()[-1])
    result["profile"] = "shipped" if use_profile else "defaults"
    return result


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--count", type=int, default=150)
    p.add_argument("--rate-hz", type=float, default=30.0)
    args = p.parse_args()
    results = []
    for qos in ("sensor", "command"):
        for kind in KINDS:
            for use_profile in (True, False):
                r = run_case(kind, qos, use_profile, args.count, args.rate_hz)
                print(json.dumps(r), flush=True)
                results.append(r)
    md = [f"## Cross-process pub/sub at {args.rate_hz:g} Hz (`bench/bench_dds.py`)", "",
          f"{args.count} messages per case, one publisher and one subscriber process on a "
          "private domain, localhost discovery. *sensor* = best effort keep-last 5, "
          "*command* = reliable keep-last 10. Latency = publish → subscriber callback after "
          "conversion to numpy.", "",
          "| message | QoS | DDS profile | lost | p50 latency (ms) | p95 latency (ms) |",
          "|---|---|---|---|---|---|"]  # fmt: skip
    for r in results:
        md.append(
            f"| {KINDS[r['kind']]} | {r['qos']} | {r['profile']} | {r['lost']}/{r['expected']} "
            f"| {r['latency_p50_ms']:.1f} | {r['latency_p95_ms']:.1f} |"
        )
    _report.write("dds", {"results": results}, "\n".join(md), "python bench/bench_dds.py")
    print("\n".join(md))


if __name__ == "__main__":
    main()
