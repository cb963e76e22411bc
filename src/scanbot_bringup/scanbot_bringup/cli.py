"""``scanbot``: the command-line entry point of the bringup package.

scanbot evaluate ...   methods × scenes × seeds in the in-process runner (see --help)
scanbot launch GRAPH   start a graph file's nodes with the launcher
scanbot compare RUN... paired comparison of methods against a baseline (see --help)
scanbot train global tables|run|ppo ...   view tables / DAgger training / PPO fine-tuning
                       of the learned global policy (docs/training.md)
scanbot degraded [--seeds ...]        the degraded-sensing table (docs/reliability.md)
scanbot soak [--scans 10 --fresh]     consecutive scans in one graph: resources and metrics
                       per scan (docs/reliability.md)
scanbot killtable [--nodes ...]       kill -9 of each node in turn mid-scan (docs/reliability.md)
scanbot train local run|evaluate ...  DAgger training of the learned local policy, and its
                       Fig. 17 / 18 evaluation on held-out rooms (docs/local_policy.md)
scanbot lifecycle NODE [get|configure|activate|deactivate|cleanup|shutdown]
                       a managed node's lifecycle state, or a transition (docs/ros_graph.md)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _launch(argv) -> int:
    from scanbot_bringup.graph import load_graph
    from scanbot_bringup.launcher import Launcher

    p = argparse.ArgumentParser(prog="scanbot launch", description="start a ScanBot graph file")
    p.add_argument("graph", help="a graph file (ROS 2 YAML launch format)")
    p.add_argument("args", nargs="*", help="graph arguments as name:=value")
    p.add_argument("--domain-id", type=int, default=0)
    p.add_argument("--use-sim-time", action="store_true")
    p.add_argument("--discovery", default="LOCALHOST", choices=["LOCALHOST", "SUBNET"])
    p.add_argument("--timeout-s", type=float, default=None)
    a = p.parse_args(argv)
    overrides = {}
    for kv in a.args:
        if ":=" not in kv:
            p.error(f"graph argument {kv!r}: expected name:=value")
        k, v = kv.split(":=", 1)
        overrides[k] = v
    try:
        graph = load_graph(a.graph, overrides)
    except ValueError as exc:
        p.error(str(exc))
    res = Launcher(graph, a.domain_id, a.use_sim_time, a.discovery).run(a.timeout_s)
    return 0 if res.ok else 1


def _compare(argv) -> int:
    from scanbot_bringup.report import HOW_TO_READ, load_runs, paired_tables
    from scanbot_common.core.paired import DEFAULT_METRICS, METRICS, compare_episodes, method_of

    p = argparse.ArgumentParser(
        prog="scanbot compare",
        description="paired comparison (per scene) of methods against a baseline, as markdown",
    )
    p.add_argument("runs", nargs="+", metavar="RUN_DIR",
                   help="run directories (episodes/*.json); a later one's episode replaces an "
                   "earlier one's of the same method and scene")  # fmt: skip
    p.add_argument("--baseline", default="frontier", help="the method compared against")
    p.add_argument("--methods", default="", help="comma-separated (default: every other one)")
    p.add_argument("--metrics", default=",".join(DEFAULT_METRICS),
                   help=f"comma-separated, from {', '.join(METRICS)}")  # fmt: skip
    p.add_argument("--out", default="", help="also write the tables to this file")
    a = p.parse_args(argv)
    for r in a.runs:
        if not Path(r, "episodes").is_dir():
            p.error(f"{r}: not a run directory (no episodes/ folder)")
    try:
        eps, replaced = load_runs(a.runs)
    except (OSError, ValueError, KeyError) as exc:
        p.error(f"reading episodes: {exc!r}")
    if not eps:
        p.error(f"no episodes in {', '.join(f'{r}/episodes/' for r in a.runs)}")
    present = sorted({method_of(e) for e in eps})
    metrics = [m.strip() for m in a.metrics.split(",") if m.strip()]
    for m in metrics:
        if m not in METRICS:
            p.error(f"--metrics: unknown metric {m!r}; choose from {', '.join(METRICS)}")
    if not metrics:
        p.error("--metrics: none given")
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    for m in [a.baseline, *methods]:
        if m not in present:
            p.error(f"unknown method {m!r}: the episodes have {', '.join(present)}")
    if not methods:
        methods = [m for m in present if m != a.baseline]
        if not methods:
            p.error(f"only the baseline {a.baseline!r} is in the episodes: nothing to compare")
    comps = compare_episodes(eps, a.baseline, methods, metrics)
    if a.methods:
        for m in methods:
            if not any(c.method == m for c in comps):
                p.error(f"no common scenes: {m!r} and {a.baseline!r} share no (split, seed, "
                        "pose mode, sensor)")  # fmt: skip
    if not comps:
        p.error(f"no common scenes: no method shares a scene with {a.baseline!r}")
    for m in methods:
        if not any(c.method == m for c in comps):
            print(f"note: {m!r} shares no scene with {a.baseline!r}: left out", file=sys.stderr)
    if replaced:
        print(
            f"note: {replaced} episodes replaced by a later run directory's (same method, scene)",
            file=sys.stderr,
        )
    text = "\n".join([f"## Paired comparison against {a.baseline}", "", HOW_TO_READ, "",
                      *paired_tables(comps)])  # fmt: skip
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")
        print(f"written: {a.out}", file=sys.stderr)
    return 0


def _lifecycle(argv) -> int:
    from scanbot_common.lifecycle_client import TRANSITIONS

    p = argparse.ArgumentParser(
        prog="scanbot lifecycle",
        description="get or change a running managed node's lifecycle state over DDS (as "
        "`ros2 lifecycle get|set`; the pip-installed ROS has no ros2 command)",
    )
    p.add_argument("node", help="the node's name: slam_fusion, quality_map, navigator, "
                   "global_policy, local_policy")  # fmt: skip
    p.add_argument("transition", nargs="?", default="get", choices=["get", *TRANSITIONS])
    p.add_argument("--domain-id", type=int, default=0, help="the graph's ROS_DOMAIN_ID")
    p.add_argument("--discovery", default="LOCALHOST", choices=["LOCALHOST", "SUBNET"],
                   help="as the graph was launched with")  # fmt: skip
    p.add_argument("--timeout-s", type=float, default=30.0,
                   help="how long to wait for the node to answer (s)")  # fmt: skip
    a = p.parse_args(argv)
    if not a.node.replace("_", "").isalnum():
        p.error(f"node: a plain node name, got {a.node!r}")
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from scanbot_common import dds
    from scanbot_common.lifecycle_client import lifecycle_state, lifecycle_transition

    try:
        dds.apply_to_current_process(domain_id=a.domain_id, discovery_range=a.discovery)
    except ValueError as exc:
        p.error(str(exc))
    rclpy.init()
    node = rclpy.create_node("scanbot_lifecycle_cli")
    ex = SingleThreadedExecutor()
    ex.add_node(node)

    def spin_until(cond, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not cond():
            ex.spin_once(timeout_sec=0.05)
        return cond()

    try:
        if a.transition != "get":
            ok = lifecycle_transition(node, a.node, a.transition, spin_until, a.timeout_s)
            if not ok:
                state = lifecycle_state(node, a.node, spin_until, a.timeout_s)
                print(f"{a.node}: {a.transition} refused in state {state}", file=sys.stderr)
                return 1
        print(f"{a.node}: {lifecycle_state(node, a.node, spin_until, a.timeout_s)}")
        return 0
    except TimeoutError as exc:
        print(f"{a.node}: {exc}", file=sys.stderr)
        return 1
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def _train(argv) -> int:
    if not argv or argv[0] not in ("global", "local"):
        print("usage: scanbot train global tables|run|ppo ... | scanbot train local run|evaluate "
              "... (docs/training.md)", file=sys.stderr)  # fmt: skip
        return 2
    if argv[0] == "local":
        from scanbot_local_planner.training.cli import main as train_main
    else:
        from scanbot_global_planner.training.cli import main as train_main

    return train_main(argv[1:])


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {"evaluate": None, "scan": None, "replay": None, "launch": _launch,
                "compare": _compare, "train": _train, "degraded": None,
                "soak": None, "killtable": None, "lifecycle": _lifecycle}  # fmt: skip
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in commands:
        print(__doc__.strip(), file=sys.stderr)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    cmd, rest = argv[0], argv[1:]
    if cmd == "evaluate":
        from scanbot_bringup.evaluate import main as evaluate_main

        return evaluate_main(rest)
    if cmd == "replay":
        from scanbot_bringup.replay import main as replay_main

        return replay_main(rest)
    if cmd == "degraded":
        from scanbot_bringup.degraded import main as degraded_main

        return degraded_main(rest)
    if cmd == "killtable":
        from scanbot_bringup.killtable import main as killtable_main

        return killtable_main(rest)
    if cmd == "soak":
        from scanbot_bringup.soak import main as soak_main

        return soak_main(rest)
    if cmd == "scan":
        from scanbot_bringup.scan import main as scan_main

        return scan_main(rest)
    return commands[cmd](rest)


if __name__ == "__main__":
    sys.exit(main())
