"""The kill -9 table's parts: finding a node's process, the table, the argument checks."""

import subprocess
import sys
import time

import pytest

from scanbot_bringup.killtable import main, pid_of, table


def test_pid_of_finds_the_node_of_this_run_only(tmp_path):
    code = "import time; time.sleep(30)"
    mine = subprocess.Popen([sys.executable, "-c", code, "--ros-args", "-r", "__node:=navigator",
                             "-p", f"out:={tmp_path}/run"])  # fmt: skip
    other = subprocess.Popen([sys.executable, "-c", code, "--ros-args", "-r",
                              "__node:=navigator", "-p", f"out:={tmp_path}/other"])  # fmt: skip
    try:
        time.sleep(0.3)
        assert pid_of("navigator", tmp_path / "run") == mine.pid
        assert pid_of("quality_map", tmp_path / "run") is None
    finally:
        for p in (mine, other):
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
