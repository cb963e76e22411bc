"""``scanbot killtable``: kill -9 of each node in turn mid-scan (issue #17, item 2).

An undisturbed ``scanbot scan`` of the house first, then one scan per node in ``--nodes``
in which that node's process gets SIGKILL once the mission has driven ``--at-m`` metres. The
launcher respawns it (``respawn: true`` in sim.launch.yaml) with ``restore_checkpoint``; the
table says per node whether it was restarted, whether it restored a checkpoint, how the scan
ended and what it lost against the undisturbed run (SC@5 cm, MC, OC, distance). Writes
``<out>/<node>/`` (each scan's run directory), ``<out>/killtable.json`` and
``<out>/killtable.md``; a finished row is kept when the command is run again.

    python -m scanbot_bringup.killtable --out runs/killtable --at-m 15
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from scanbot_bringup.console import parse_progress

#: the nodes sim.launch.yaml respawns (the simulator is the robot, the mission ends the run)
RESPAWNED = ("slam_fusion", "quality_map", "navigator", "global_policy", "local_policy",
             "recorder")  # fmt: skip
#: per node, (the node whose log line shows the killed one resumed, that line's text): the
#: perception nodes restore their checkpoints, a respawned recorder goes on in <bag>.<n>, the
#: mission re-sends its goal to a respawned navigator; the planners restore their memory of
#: what they chose before (taken views, visited ROIs: scanbot_common.core.policy_memory)
RESTORED_MARK = {
    "slam_fusion": ("slam_fusion", "restored the TSDF, object map and pose"),
    "quality_map": ("quality_map", "restored the quality map"),
    "global_policy": ("global_policy", "restored the policy's memory"),
    "local_policy": ("local_policy", "restored the policy's memory"),
    "recorder": ("recorder", "/bag."),
    "navigator": ("mission", "published again"),
}


def pid_of(node: str, root_pid: int) -> int | None:
    """The pid of ``node`` among the descendants of ``root_pid`` (the ``scanbot scan``
    process whose launcher started the graph): the process whose command line names it."""
    from scanbot_bringup.soak import process_tree

    for pid in process_tree(root_pid)[1:]:  # not the root itself
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if f"__node:={node}" in cmd:
            return pid
    return None


def parse_log(log: str, node: str) -> dict:
    """From a scan's output: whether ``node`` was respawned, whether it resumed its state
    (:data:`RESTORED_MARK`), and how many goals the mission re-sent to a new navigator."""
    out = {"respawned": f"[launcher] respawned {node}" in log}
    after = log.split(f"[launcher] respawned {node}", 1)[-1] if out["respawned"] else ""
    if node in RESTORED_MARK:
        who, mark = RESTORED_MARK[node]
        out["restored"] = any(mark in ln for ln in after.splitlines()
                              if ln.startswith(f"[{who}]"))  # fmt: skip
    out["goals_reissued"] = sum(1 for ln in log.splitlines()
                                if ln.startswith("[mission]") and "published again" in ln)  # fmt: skip
    return out


def scan_command(run_dir: Path, a) -> list[str]:
    return [sys.executable, "-m", "scanbot_bringup.cli", "scan", "--out", str(run_dir),
            "--split", a.split, "--seed", str(a.seed), "--max-distance-m", str(a.max_distance_m),
            "--timeout-s", str(a.timeout_s), "--console", "plain",
            "--real-time-factor", str(a.real_time_factor)]  # fmt: skip


def run_case(run_dir: Path, a, node: str | None) -> dict:
    """One scan; with ``node``, SIGKILL of that node once the mission has driven ``a.at_m``."""
    t0 = time.monotonic()
    proc = subprocess.Popen(scan_command(run_dir, a), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip
    lines: list[str] = []
    killed_at = None
    for line in proc.stdout:
        lines.append(line)
        if node is None or killed_at is not None:
            continue
        p = parse_progress(line)
        if p is not None and "[mission]" in line and (p["distance_m"] or 0.0) >= a.at_m:
            pid = pid_of(node, proc.pid)
            if pid is not None:
                os.kill(pid, signal.SIGKILL)
                killed_at = p["distance_m"]
    proc.wait()
    log = "".join(lines)
    (run_dir / "killtable.log").write_text(log)
    row = {"node": node or "(none)", "exit_code": proc.returncode, "killed_at_m": killed_at,
           "wall_s": round(time.monotonic() - t0)}  # fmt: skip
    return score(row, run_dir, a)


def score(row: dict, run_dir: Path, a, recompute: bool = False) -> dict:
    """The row's metrics — the scan's metrics.json, or with ``recompute`` run_metrics over
    every bag of the run again (a respawned recorder goes on in bag.2) — and its log's
    restart facts."""
    from scanbot_bringup.scan import run_bags, run_metrics

    log = run_dir / "killtable.log"
    if row["node"] != "(none)" and log.is_file():
        row.update(parse_log(log.read_text(), row["node"]))
    m = None
    if recompute and run_bags(run_dir):
        m = run_metrics(run_dir, a.split, a.seed)
    elif (run_dir / "metrics.json").is_file():
        m = json.loads((run_dir / "metrics.json").read_text())
    if m is not None:
        row.update(sc=(m.get("sc") or {}).get("0.05"), mc=m.get("mc"), oc=m.get("oc"),
                   distance_m=m.get("distance_m"),
                   termination=(m.get("mission") or {}).get("termination"))  # fmt: skip
    return row


def _f(x, digits=3) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def table(rows: list[dict]) -> str:
    ref = next((r for r in rows if r["node"] == "(none)"), None)
    out = ["| node killed | at m | respawned | restored its state | scan ended | SC@5 cm | "
           "ΔSC vs undisturbed | MC | OC | distance m |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        d = ""
        if ref is not None and r is not ref and r.get("sc") is not None and ref.get("sc"):
            d = f"{(r['sc'] - ref['sc']) / ref['sc']:+.1%}"
        yes = {True: "yes", False: "no", None: "–"}
        ended = r.get("termination") or f"FAILED (exit {r['exit_code']})"
        out.append(
            f"| {r['node']} | {_f(r.get('killed_at_m'), 1)} | {yes[r.get('respawned')]} | "
            f"{yes[r.get('restored')]} | {ended} | "
            f"{_f(r.get('sc'))} | {d} | {_f(r.get('mc'))} | {_f(r.get('oc'))} | "
            f"{_f(r.get('distance_m'), 1)} |"
        )
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="scanbot killtable", description=__doc__.splitlines()[0])
    p.add_argument("--out", default="runs/killtable")
    p.add_argument("--split", default="small")
    p.add_argument("--seed", type=int, default=100_000)
    p.add_argument("--max-distance-m", type=float, default=60.0)
    p.add_argument("--at-m", type=float, default=15.0, help="kill once the mission drove this")
    p.add_argument("--nodes", default=",".join(RESPAWNED))
    p.add_argument("--timeout-s", type=float, default=2400.0, help="per scan (wall clock)")
    p.add_argument("--real-time-factor", type=float, default=1.0,
                   help="the simulator's pace cap for every scan of the table (as scan's)")  # fmt: skip
    p.add_argument("--rescore", action="store_true",
                   help="recompute every row's metrics from its run directory, run nothing")  # fmt: skip
    a = p.parse_args(argv)
    nodes = [n for n in a.nodes.split(",") if n]
    bad = [n for n in nodes if n not in RESPAWNED]
    if bad:
        p.error(f"--nodes: {bad} are not respawned by sim.launch.yaml ({', '.join(RESPAWNED)})")
    if not 0 < a.at_m < a.max_distance_m:
        p.error("--at-m: must be in (0, --max-distance-m)")
    out = Path(a.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    done_path = out / "killtable.json"
    rows = json.loads(done_path.read_text())["rows"] if done_path.is_file() else []
    if a.rescore:
        rows = [score(r, out / ("undisturbed" if r["node"] == "(none)" else r["node"]), a,
                      recompute=True) for r in rows]  # fmt: skip
        done_path.write_text(json.dumps({"args": vars(a), "rows": rows}, indent=1) + "\n")
        nodes = []  # run nothing
    for node in [None, *nodes]:
        name = node or "undisturbed"
        if any(r["node"] == (node or "(none)") and r.get("termination")
               and (node is None or r.get("killed_at_m") is not None) for r in rows):  # fmt: skip
            continue  # finished before (and, for a node, killed)
        rows = [r for r in rows if r["node"] != (node or "(none)")]
        run_dir = out / name
        if run_dir.exists():  # an interrupted attempt: start that row again
            import shutil

            shutil.rmtree(run_dir)
        print(f"killtable: {name} ...", flush=True)
        row = run_case(run_dir, a, node)
        print(f"killtable: {name}: {row}", flush=True)
        rows.append(row)
        done_path.write_text(json.dumps({"args": vars(a), "rows": rows}, indent=1) + "\n")
    order = {n: i for i, n in enumerate(["(none)", *RESPAWNED])}
    rows.sort(key=lambda r: order.get(r["node"], 99))
    text = table(rows)
    (out / "killtable.md").write_text(text)
    print(text)
    return 0 if all(r.get("termination") for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
