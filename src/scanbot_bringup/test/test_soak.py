"""The soak's parts: per-process resources from /proc, the scan-end sampler, the per-scan split
of a multi-scan run's bag (with the reset's teleport not counted as travel), the table."""

import json
import os
import subprocess
import sys
import time

import numpy as np
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from scanbot_bringup.core.bag import BagRecorder
from scanbot_bringup.scan import run_metrics
from scanbot_bringup.soak import SCAN_END_MARK, ScanEndSampler, growth, process_usage, table
from scanbot_common import conversions as cv
from scanbot_common.core.transforms import se2_to_matrix


def test_process_usage_counts_a_process_tree_from_proc():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        time.sleep(0.3)
        me = process_usage(os.getpid())
        alone = process_usage(child.pid)
        assert me["rss_mb"] > alone["rss_mb"] > 1 and me["threads"] >= 1 + alone["threads"]
        assert me["fds"] >= 3 and alone["fds"] >= 3
    finally:
        child.kill()
        child.wait()
    assert process_usage(child.pid) == {}, "a process that is gone has no usage"


class _Spec:
    def __init__(self, name):
        self.name = name


class _Proc:
    def __init__(self, name, pid):
        self.spec, self.popen = _Spec(name), type("P", (), {"pid": pid})()


class _Launcher:
    def __init__(self):
        self.procs = [_Proc("this", os.getpid())]


class _Console:
    def __init__(self):
        self.lines = []

    def node_line(self, node, line):
        self.lines.append((node, line))

    def message(self, line):
        self.lines.append(("", line))

    def close(self):
        pass


def test_the_sampler_samples_every_node_when_the_mission_ends_a_scan_and_passes_lines_on():
    inner = _Console()
    s = ScanEndSampler(inner)
    s.launcher = _Launcher()
    s.node_line("mission", "[progress] state idle")
    s.node_line("navigator", f"{SCAN_END_MARK} not the mission")
    assert s.samples == []
    s.node_line("mission", f"[INFO] [mission]: {SCAN_END_MARK} budget_spent (...)")
    assert len(s.samples) == 1 and s.samples[0]["this"]["rss_mb"] > 0
    assert len(inner.lines) == 3


def test_growth_and_table():
    samples = [{"a": {"rss_mb": 100.0, "threads": 9, "fds": 20}},
               {"a": {"rss_mb": 200.0, "threads": 10, "fds": 21}},
               {"a": {"rss_mb": 210.0, "threads": 10, "fds": 21}}]  # fmt: skip
    assert growth(samples, "rss_mb") == {"a": 0.05}
    rows = [{"scan": k + 1, "mc": 1.0, "sc": 0.8, "oc": 0.3, "distance_m": 25.0,
             "termination": "budget_spent", "usage": samples[k]} for k in range(3)]  # fmt: skip
    text = table(rows, None, samples)
    assert "| 3 | 1.000 | 0.800 | 0.300 | 25.0 | budget_spent | 210 | 10 | 21 |" in text
    assert "| a | 200 → 210 | +5.0% | 10 → 10 | 21 → 21 |" in text


def _state(scan, termination=None) -> bytes:
    return serialize_message(String(data=json.dumps(
        {"scan": scan, "state": "finished" if termination else "idle",
         "termination": termination})))  # fmt: skip


def test_run_metrics_splits_a_multi_scan_bag_by_the_missions_scan_number(tmp_path):
    """Two scans in one bag: each scan's distance is its own travel (the ground-truth jump back
    to the start at the reset is not travel) and its mission state its own."""
    bag = tmp_path / "bag"
    t = [0]

    def clock():
        return t[0] * 0.01

    def gt(x):
        t[0] += 1
        msg = cv.transform_to_odometry(se2_to_matrix(x, 0.0, 0.0), "map", "base_link",
                                       t[0] * 10_000_000)  # fmt: skip
        rec.write("/sim/ground_truth/odom", t[0] * 10_000_000, serialize_message(msg))

    with BagRecorder(bag, segment_s=1.0, clock=clock) as rec:
        rec.add_topic("/scanbot/mission", "std_msgs/msg/String")
        rec.add_topic("/sim/ground_truth/odom", "nav_msgs/msg/Odometry")
        rec.write("/scanbot/mission", 0, _state(1))
        for x in np.linspace(0.0, 3.0, 151):  # scan 1: 3 m
            gt(x)
        rec.write("/scanbot/mission", t[0] * 10_000_000, _state(1, "budget_spent"))
        rec.write("/scanbot/mission", t[0] * 10_000_000 + 1, _state(2))
        gt(3.0)  # the robot still where it stopped, then put back at the start by the reset
        for x in np.linspace(0.0, 2.0, 101):  # scan 2: 2 m
            gt(x)
        rec.write("/scanbot/mission", t[0] * 10_000_000, _state(2, "no_reachable_goal"))
    one = run_metrics(tmp_path, "small", 100000, scan=1)
    two = run_metrics(tmp_path, "small", 100000, scan=2)
    whole = run_metrics(tmp_path, "small", 100000)
    assert abs(one["distance_m"] - 3.0) < 1e-6 and abs(two["distance_m"] - 2.0) < 1e-6
    assert abs(whole["distance_m"] - 5.0) < 1e-6, "the reset's jump back is not travel"
    assert one["mission"]["termination"] == "budget_spent"
    assert two["mission"]["termination"] == "no_reachable_goal"


def test_run_metrics_reads_the_bags_of_respawned_recorders_too(tmp_path):
    """A recorder killed mid-scan is respawned into bag.2 (then bag.3): the run's metrics
    cover all of them in order — before, only bag/, i.e. the scan up to the kill."""
    from scanbot_bringup.scan import run_bags

    def record(bag, first, last, x0, x1, state=None):
        with BagRecorder(bag, segment_s=1.0, clock=lambda: 0.0) as rec:
            rec.add_topic("/scanbot/mission", "std_msgs/msg/String")
            rec.add_topic("/sim/ground_truth/odom", "nav_msgs/msg/Odometry")
            for i, x in zip(range(first, last), np.linspace(x0, x1, last - first), strict=True):
                msg = cv.transform_to_odometry(se2_to_matrix(x, 0.0, 0.0), "map", "base_link",
                                               i * 10_000_000)  # fmt: skip
                rec.write("/sim/ground_truth/odom", i * 10_000_000, serialize_message(msg))
            if state:
                rec.write("/scanbot/mission", last * 10_000_000, _state(1, state))

    record(tmp_path / "bag", 0, 101, 0.0, 1.0)
    record(tmp_path / "bag.2", 101, 202, 1.01, 2.0)
    record(tmp_path / "bag.10", 202, 303, 2.01, 3.0, "budget_spent")
    assert [p.name for p in run_bags(tmp_path)] == ["bag", "bag.2", "bag.10"]
    m = run_metrics(tmp_path, "small", 100000)
    assert abs(m["distance_m"] - 3.0) < 1e-6 and m["mission"]["termination"] == "budget_spent"
