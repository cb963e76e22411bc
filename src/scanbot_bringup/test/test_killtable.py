"""The kill -9 table's parts: finding a node's process, the table, the argument checks."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scanbot_bringup.killtable import main, pid_of, table


def test_pid_of_finds_the_node_among_the_descendants_of_the_scan_only(tmp_path):
    """The node of this scan's graph (a grandchild here, as launcher → node), not a process of
    the same node name elsewhere; the navigator's command line names no run directory, so
    only the process tree tells them apart (before, its row was never killed)."""
    code = "import time; time.sleep(30)"
    node = [sys.executable, "-c", code, "--ros-args", "-r", "__node:=navigator"]
    parent = subprocess.Popen([sys.executable, "-c",
                               f"import subprocess, time; subprocess.Popen({node!r}); time.sleep(30)"])  # fmt: skip
    other = subprocess.Popen(node)
    try:
        time.sleep(0.5)
        pid = pid_of("navigator", parent.pid)
        assert pid is not None and pid not in (parent.pid, other.pid)
        assert "__node:=navigator" in Path(f"/proc/{pid}/cmdline").read_text(errors="replace")
        assert pid_of("quality_map", parent.pid) is None
    finally:
        if pid is not None:
            os.kill(pid, 9)
        for p in (parent, other):
            p.kill()
            p.wait()


def test_table_gives_the_loss_against_the_undisturbed_scan():
    rows = [
        {"node": "(none)", "exit_code": 0, "killed_at_m": None, "sc": 0.880, "mc": 1.0,
         "oc": 0.4, "distance_m": 60.1, "termination": "budget_spent"},
        {"node": "slam_fusion", "exit_code": 0, "killed_at_m": 15.2, "respawned": True,
         "restored": True, "sc": 0.8624, "mc": 0.99, "oc": 0.38, "distance_m": 60.3,
         "termination": "budget_spent"},
        {"node": "global_policy", "exit_code": 1, "killed_at_m": 15.0, "respawned": False},
    ]  # fmt: skip
    text = table(rows)
    assert "| slam_fusion | 15.2 | yes | yes | budget_spent | 0.862 | -2.0% | 0.990 |" in text
    assert "| global_policy | 15.0 | no | – | FAILED (exit 1) | – |" in text
    assert "| (none) | – | – | – | budget_spent | 0.880 |  |" in text


def test_bad_arguments_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--nodes", "sim_bridge"])
    assert "not respawned" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--at-m", "70"])
    assert "--at-m" in capsys.readouterr().err


def test_the_log_says_what_the_restart_did():
    log = "\n".join([
        "[slam_fusion] [WARN] skipped input (depth_frame_repeated, 1 so far): its outputs published again",
        "[launcher] navigator died with exit code -9; restarting it in 1.0 s (1/3)",
        "[launcher] respawned navigator (pid 7, restart 1/3)",
        "[mission] [WARN] a new navigator instance appeared: roi goal (1.00, 2.00) published again",
    ])  # fmt: skip
    from scanbot_bringup.killtable import parse_log

    assert parse_log(log, "navigator") == {
        "respawned": True,
        "restored": True,
        "goals_reissued": 1,
    }
    assert parse_log(log, "local_policy") == {
        "respawned": False,
        "restored": False,
        "goals_reissued": 1,
    }
    planner = "\n".join([
        "[launcher] respawned local_policy (pid 9, restart 1/3)",
        "[local_policy] [INFO] restored the policy's memory from runs/x/checkpoint/"
        "local_policy.json (3 views selected before)",
    ])  # fmt: skip
    assert parse_log(planner, "local_policy")["restored"] is True
    assert parse_log(planner, "global_policy")["restored"] is False
    assert parse_log(log.split("\n")[0], "quality_map")["goals_reissued"] == 0, (
        "not a mission line"
    )


def test_every_scan_of_the_table_runs_at_the_requested_pace(tmp_path):
    from types import SimpleNamespace

    from scanbot_bringup.killtable import scan_command

    a = SimpleNamespace(split="small", seed=100000, max_distance_m=60.0, timeout_s=2400.0,
                        real_time_factor=3.0)  # fmt: skip
    cmd = scan_command(tmp_path / "run", a)
    assert cmd[cmd.index("--real-time-factor") + 1] == "3.0"
    assert cmd[cmd.index("--out") + 1] == str(tmp_path / "run")
