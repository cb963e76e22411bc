"""Wall time of `scan` (the real multi-process graph) and what each node costs.

Runs ``python -m scanbot_bringup.cli scan`` (the default small house, as `make scan`) and
samples every node process's CPU time (``/proc/<pid>/stat``) while it runs. Reports the wall
time of the whole command and of the mission, the simulated time, the real-time factor, and
per node its CPU seconds and share of the mission's wall time — which node the lockstep chain
(sim → slam_fusion → quality_map → sim) waits on. The machine's load average at the start is
recorded: figures taken while other jobs run are not the machine's best.

Run: ``source install/setup.bash && python bench/bench_scan.py [--seed 100000]
[--real-time-factor 1.0] [--profile DIR] [--keep DIR]`` (the sim's pace cap, as ``scan --real-time-factor``;
in lockstep the graph runs at most this fast). ``--profile DIR`` attaches ``py-spy record``
(``pip install py-spy==0.4.3``; not a dependency) to every node as it starts and writes its
collapsed stacks to ``DIR/<node>.txt`` and the functions that cost each node most to
``DIR/summary.md`` (inclusive share of the node's samples).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _report import write  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def _node_cpu(pids: dict[str, int] | None = None) -> dict[str, float]:
    """CPU seconds (user + system) of every running ScanBot node process, by node name (and
    each node's pid into ``pids``)."""
    out = {}
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        # a node is `python <prefix>/lib/<pkg>/<exe> --ros-args ...` (a script with a shebang)
        exe = next((c.decode(errors="replace") for c in cmd[:2] if b"/lib/scanbot_" in c), "")
        if not exe:
            continue
        name = next((c.decode().split(":=", 1)[1] for c in cmd if c.startswith(b"__node:=")),
                    Path(exe).name)  # fmt: skip
        fields = stat.rsplit(")", 1)[1].split()
        out[name] = (int(fields[11]) + int(fields[12])) / TICK
        if pids is not None:
            pids[name] = int(pid)
    return out


def _summarise_profiles(folder: Path, top: int = 15) -> str:
    """Per node, the functions on the most sampled stacks (inclusive share of its samples)."""
    parts = []
    for f in sorted(folder.glob("*.txt")):
        total, incl = 0, {}
        for line in f.read_text().splitlines():
            stack, _, n = line.rpartition(" ")
            if not stack or not n.isdigit():
                continue
            total += int(n)
            for frame in set(stack.split(";")):
                incl[frame] = incl.get(frame, 0) + int(n)
        if not total:
            continue
        rows = sorted(incl.items(), key=lambda kv: -kv[1])
        rows = [(k, v) for k, v in rows if v < 0.97 * total][:top]
        parts.append(
            f"### `{f.stem}` ({total} samples)\n\n| share | function |\n|---|---|\n"
            + "\n".join(f"| {100 * v / total:.1f} % | `{k}` |" for k, v in rows)
        )
    return "\n\n".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=100000)
    ap.add_argument("--real-time-factor", type=float, default=None,
                    help="passed to scan (default: scan's own, 1.0)")  # fmt: skip
    ap.add_argument("--profile", type=Path, default=None,
                    help="py-spy every node into this folder (needs py-spy)")  # fmt: skip
    ap.add_argument("--rate", type=int, default=50, help="py-spy samples per second")
    ap.add_argument("--keep", type=Path, default=None,
                    help="run the scan into this directory and keep it (default: a temporary "
                         "one, removed)")  # fmt: skip
    args = ap.parse_args()
    spies: dict[str, subprocess.Popen] = {}
    if args.profile is not None:
        args.profile.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        run = args.keep if args.keep is not None else Path(tmp) / "run"
        cmd = [sys.executable, "-m", "scanbot_bringup.cli", "scan", "--out", str(run),
               "--seed", str(args.seed), "--console", "plain"]  # fmt: skip
        if args.real_time_factor is not None:
            cmd += ["--real-time-factor", str(args.real_time_factor)]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        cpu: dict[str, float] = {}
        first_node = mission_end = None
        for line in proc.stdout:
            now = time.perf_counter()
            pids: dict[str, int] = {}
            sample = _node_cpu(pids)
            for name, pid in pids.items():
                if args.profile is not None and name not in spies:
                    spies[name] = subprocess.Popen(
                        ["py-spy", "record", "--pid", str(pid), "--rate", str(args.rate),
                         "--format", "raw", "--nonblocking",
                         "--output", str(args.profile / f"{name}.txt")],
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
            if sample and first_node is None:
                first_node = now
            for k, v in sample.items():
                cpu[k] = max(cpu.get(k, 0.0), v)
            if "[launcher] finished" in line or "[launcher] FAILED" in line:
                mission_end = now
        proc.wait()
        total = time.perf_counter() - t0
        for spy in spies.values():
            try:
                spy.wait(timeout=60)
            except subprocess.TimeoutExpired:
                spy.terminate()
        if proc.returncode != 0:
            raise SystemExit(f"scan failed (exit {proc.returncode})")
        m = json.loads((run / "metrics.json").read_text())
    sim_s = float(m["mission"]["time_s"])
    mission_wall = (mission_end or time.perf_counter()) - (first_node or t0)
    rows = "\n".join(f"| `{k}` | {v:.0f} s | {100 * v / mission_wall:.0f} % |"
                     for k, v in sorted(cpu.items(), key=lambda kv: -kv[1]))  # fmt: skip
    rtf = args.real_time_factor if args.real_time_factor is not None else "1.0 (scan's default)"
    md = f"""## `scan` wall time and cost per node (`bench/bench_scan.py`)

The default small house (seed {args.seed}), the real multi-process graph in lockstep, GT poses,
realistic sensor, real-time factor cap {rtf}. Load average at the start: {load:.1f} (on {os.cpu_count()} cores: other jobs
were running when this is above ~0.5).

| | |
|---|---|
| whole `scan` command (start-up, mission, bag merge, metrics) | {total:.0f} s |
| mission (first node up → mission ends) | {mission_wall:.0f} s |
| simulated time | {sim_s:.0f} s (real-time factor {sim_s / mission_wall:.2f}) |
| result | MC {m["mc"]:.3f}, SC@5 cm {m["sc"]["0.05"]:.3f}, {m["distance_m"]:.1f} m, ended {m["mission"].get("termination", "?")}, {m["mission"].get("failed_goals", "?")} failed goals |

| node | CPU | of the mission's wall time |
|---|---|---|
{rows}"""
    data = {"total_s": total, "mission_wall_s": mission_wall, "sim_s": sim_s, "load": load,
            "node_cpu_s": cpu, "mc": m["mc"], "sc": m["sc"], "distance_m": m["distance_m"],
            "real_time_factor": args.real_time_factor, "mission": m["mission"]}  # fmt: skip
    how = f"python bench/bench_scan.py --seed {args.seed}"
    if args.real_time_factor is not None:
        how += f" --real-time-factor {args.real_time_factor:g}"
    if args.profile is not None:  # a profiled run is slower: its figures are not the bench's
        summary = _summarise_profiles(args.profile)
        (args.profile / "summary.md").write_text(md + "\n\n" + summary + "\n")
        print(md + "\n\n" + summary)
        return
    write("scan", data, md, how)
    print(md)


if __name__ == "__main__":
    main()
