"""``scanbot``: the command-line entry point of the bringup package.

scanbot evaluate ...   methods × scenes × seeds in the in-process runner (see --help)
scanbot launch GRAPH   start a graph file's nodes with the launcher
"""

from __future__ import annotations

import argparse
import sys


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


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {"evaluate": None, "scan": None, "replay": None, "launch": _launch}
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
    if cmd == "scan":
        from scanbot_bringup.scan import main as scan_main

        return scan_main(rest)
    return commands[cmd](rest)


if __name__ == "__main__":
    sys.exit(main())
