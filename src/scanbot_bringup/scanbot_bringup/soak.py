"""``scanbot soak``: many consecutive scans in one running graph (issue #17, item 3).

Starts ``sim.launch.yaml`` once with the mission's ``scans`` set (the mission resets the
navigator, the simulator, the maps and the planners between two scans, docs/reliability.md)
and, at the end of every scan, samples each node's process (with its child processes):
resident memory, threads and open file descriptors from ``/proc``. Optionally first runs one
fresh scan (a new graph) with the same arguments as the reference. Writes to ``--out``:

    soak/      the multi-scan run (bag, logs, each scan's outputs: scan_<n>/)
    fresh/     the fresh reference scan (with --fresh)
    soak.json  per scan: MC, SC@5 cm, OC, distance, termination, and the resources per node
    soak.md    the table, the memory growth from scan 2 to the last, threads and files

    python -m scanbot_bringup.soak --scans 10 --max-distance-m 25 --fresh --out runs/soak
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path

#: the mission's line when a scan ends (mission_node.MissionRunner.run_scan logs it)
SCAN_END_MARK = "[mission] finished:"


def process_tree(pid: int) -> list[int]:
    """``pid`` and its descendants (from /proc/<pid>/task/*/children)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                todo.extend(int(c) for c in (task / "children").read_text().split())
            except (OSError, ValueError):
                continue
    return out


def process_usage(pid: int) -> dict:
    """Resident memory (MB), threads and open files of ``pid`` and its descendants, summed; {}
    when the process is gone."""
    rss_kb = threads = fds = 0
    alive = False
    for p in process_tree(pid):
        try:
            status = Path(f"/proc/{p}/status").read_text()
            n_fds = len(os.listdir(f"/proc/{p}/fd"))
        except OSError:
            continue
        alive = True
        for line in status.splitlines():
            key, _, value = line.partition(":")
            if key == "VmRSS":
                rss_kb += int(value.split()[0])
            elif key == "Threads":
                threads += int(value)
        fds += n_fds
    return {"rss_mb": round(rss_kb / 1024, 1), "threads": threads, "fds": fds} if alive else {}


class ScanEndSampler:
    """A console wrapper: passes every line on, and when the mission logs the end of a scan
    records every node's usage (``samples[k]`` = {node: usage} after scan k + 1)."""

    def __init__(self, inner):
        self.inner = inner
        self.launcher = None  # set before the launcher starts
        self.samples: list[dict] = []
        self._lock = threading.Lock()

    def sample(self) -> dict:
        procs = list(self.launcher.procs) if self.launcher is not None else []
        return {p.spec.name: process_usage(p.popen.pid) for p in procs}

    def node_line(self, node: str, line: str) -> None:
        if node == "mission" and SCAN_END_MARK in line:
            with self._lock:
                self.samples.append(self.sample())
        self.inner.node_line(node, line)

    def message(self, line: str) -> None:
        self.inner.message(line)

    def close(self) -> None:
        self.inner.close()


def growth(samples: list[dict], key: str, first: int = 1) -> dict[str, float]:
    """Per node, the relative change of ``key`` from sample ``first`` (scan 2) to the last."""
    out = {}
    if len(samples) <= first:
        return out
    a, b = samples[first], samples[-1]
    for node in a:
        if a[node].get(key) and b.get(node, {}).get(key) is not None:
            out[node] = (b[node][key] - a[node][key]) / a[node][key]
    return out


def table(rows: list[dict], fresh: dict | None, samples: list[dict]) -> str:
    lines = ["| scan | MC | SC@5 cm | OC | distance m | ended | RSS all nodes MB | threads | "
             "open files |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    runs = ([("fresh", fresh)] if fresh else []) + [(str(r["scan"]), r) for r in rows]
    for name, r in runs:
        use = r.get("usage") or {}
        tot = {k: sum(u.get(k, 0) for u in use.values()) for k in ("rss_mb", "threads", "fds")}
        lines.append(
            f"| {name} | {r.get('mc', float('nan')):.3f} | {r.get('sc', float('nan')):.3f} | "
            f"{r.get('oc', float('nan')):.3f} | {r.get('distance_m', 0.0):.1f} | "
            f"{r.get('termination')} | "
            + (
                f"{tot['rss_mb']:.0f} | {tot['threads']} | {tot['fds']} |"
                if use
                else "– | – | – |"
            )
        )
    out = "\n".join(lines) + "\n"
    if len(samples) >= 3:
        out += "\nChange from the end of scan 2 to the end of the last scan, per node:\n\n"
        out += "| node | RSS MB (scan 2 → last) | growth | threads | open files |\n"
        out += "|---|---|---|---|---|\n"
        a, b = samples[1], samples[-1]
        rss = growth(samples, "rss_mb")
        for node in sorted(a):
            ua, ub = a[node], b.get(node, {})
            if not ua or not ub:
                out += f"| {node} | (process gone) | | | |\n"
                continue
            g = rss.get(node, float("nan"))
            out += (f"| {node} | {ua['rss_mb']:.0f} → {ub['rss_mb']:.0f} | {g:+.1%} | "
                    f"{ua['threads']} → {ub['threads']} | {ua['fds']} → {ub['fds']} |\n")  # fmt: skip
    return out


def scan_row(run_dir: Path, split: str, seed: int, scan: int | None) -> dict:
    from scanbot_bringup.scan import run_metrics

    m = run_metrics(run_dir, split, seed, scan=scan)
    m.pop("_trajectories", None)
    return {"scan": scan or 1, "mc": m.get("mc"), "sc": (m.get("sc") or {}).get("0.05"),
            "oc": m.get("oc"), "distance_m": m.get("distance_m"),
            "termination": (m.get("mission") or {}).get("termination")}  # fmt: skip


def run_graph(a, run_dir: Path, scans: int, sampler_console) -> bool:
    from scanbot_bringup.launcher import Launcher
    from scanbot_bringup.scan import build_graph
    from scanbot_common.dds import allocate_domain_id

    run_dir.mkdir(parents=True, exist_ok=True)
    graph = build_graph(a, run_dir, "", "", scans=scans)
    with allocate_domain_id() as domain:
        launcher = Launcher(graph, domain, use_sim_time=True, log_dir=run_dir / "logs",
                            console=sampler_console)  # fmt: skip
        sampler_console.launcher = launcher
        res = launcher.run(a.timeout_s)
    if not res.ok:
        print(f"soak: {run_dir.name} FAILED: {res.reason} (logs: {run_dir / 'logs'})",
              file=sys.stderr)  # fmt: skip
        return False
    from scanbot_bringup.scan import merge_bags

    merge_bags(run_dir, lambda text: print(f"soak: {text}", file=sys.stderr, flush=True))
    return True


def main(argv=None) -> int:
    from scanbot_bringup.console import make_console
    from scanbot_bringup.scan import add_scan_arguments

    p = argparse.ArgumentParser(prog="scanbot soak", description=__doc__.splitlines()[0])
    add_scan_arguments(p)
    p.add_argument("--out", default="runs/soak", help="output directory")
    p.add_argument("--scans", type=int, default=10, help="consecutive scans in one graph")
    p.add_argument("--fresh", action="store_true",
                   help="also run one fresh scan (its own graph) as the reference")  # fmt: skip
    p.set_defaults(max_distance_m=25.0, timeout_s=7200.0)
    a = p.parse_args(argv)
    if a.scans < 2:
        p.error("--scans: at least 2")
    if a.global_policy == "learned" or a.local_policy == "learned":
        p.error("soak runs the classical planners (the learned ones reset like them)")
    out = Path(a.out).resolve()
    if (out / "soak" / "bag").exists():
        p.error(f"{out} already holds a soak; choose another --out")
    t0 = time.monotonic()
    fresh = None
    if a.fresh:
        print(f"soak: a fresh scan first ({a.max_distance_m:.0f} m)", flush=True)
        c = ScanEndSampler(make_console(a.console))
        if not run_graph(a, out / "fresh", 1, c):
            return 1
        fresh = scan_row(out / "fresh", a.split, a.seed, None)
        fresh["usage"] = c.samples[0] if c.samples else {}
    print(f"soak: {a.scans} scans of {a.max_distance_m:.0f} m in one graph", flush=True)
    c = ScanEndSampler(make_console(a.console))
    ok = run_graph(a, out / "soak", a.scans, c)
    rows = []
    if (out / "soak" / "bag").exists():
        for k in range(1, a.scans + 1):
            r = scan_row(out / "soak", a.split, a.seed, k)
            r["usage"] = c.samples[k - 1] if k - 1 < len(c.samples) else {}
            rows.append(r)
    res = {"args": vars(a), "wall_s": round(time.monotonic() - t0),
           "fresh": fresh, "scans": rows, "samples": c.samples,
           "rss_growth_scan2_to_last": growth(c.samples, "rss_mb")}  # fmt: skip
    (out / "soak.json").write_text(json.dumps(res, indent=1) + "\n")
    text = table(rows, fresh, c.samples)
    (out / "soak.md").write_text(text)
    print(text)
    return 0 if ok and len(rows) == a.scans else 1


if __name__ == "__main__":
    sys.exit(main())
