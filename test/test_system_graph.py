"""System tests: the real multi-process ScanBot graph on a private DDS domain."""

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from scanbot_bringup.graph import find_pkg_share, load_graph
from scanbot_bringup.launcher import Launcher


def test_scan_of_a_small_house_leaves_every_output_and_replays(ros_domain, tmp_path):
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "scanbot_bringup.cli", "scan", "--out", str(run),
           "--max-distance-m", "40", "--domain-id", str(ros_domain), "--timeout-s", "900"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1000)
    log = proc.stdout[-4000:] + proc.stderr[-4000:]
    assert proc.returncode == 0, log
    for name in ("mesh_instances.ply", "mesh_categories.ply", "quality_map.png", "trajectory.png",
                 "metrics.json", "bag/metadata.yaml"):  # fmt: skip
        assert (run / name).is_file() and (run / name).stat().st_size > 0, f"missing {name}\n{log}"
    m = json.loads((run / "metrics.json").read_text())
    assert m["mission"]["state"] == "finished", m
    assert m["distance_m"] > 5.0 and m["mc"] > 0.4 and m["sc"]["0.1"] > 0.4, m
    assert "[progress]" in proc.stdout
    # the bag opens with rosbags and with mcap + mcap-ros2-support
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader

    with Reader(run / "bag") as r:
        topics = {c.topic for c in r.connections}
        assert {
            "/camera/depth/image_raw",
            "/scanbot/pose",
            "/tf",
            "/sim/ground_truth/odom",
        } <= topics
        assert r.message_count > 100
    first = sorted((run / "bag").glob("*.mcap"))[0]
    with open(first, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert next(iter(reader.iter_decoded_messages())) is not None

    # replay: the same perception cores offline reproduce the live run's MC and SC within
    # 0.05 (frames the best-effort sensor QoS dropped in one process but not the other and the
    # last map cloud being up to 5 s old make the two differ slightly)
    rep = subprocess.run([sys.executable, "-m", "scanbot_bringup.cli", "replay", str(run / "bag")],
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert rep.returncode == 0, rep.stderr[-3000:]
    r = json.loads((run / "replay_metrics.json").read_text())
    assert abs(r["mc"] - m["mc"]) <= 0.05, (r["mc"], m["mc"])
    assert abs(r["sc"]["0.05"] - m["sc"]["0.05"]) <= 0.05, (r["sc"], m["sc"])
    assert "oc" in r and "oq" in r


def test_a_dead_node_is_reported_and_the_graph_shuts_down(ros_domain, tmp_path):
    graph = load_graph(
        find_pkg_share("scanbot_bringup") / "launch" / "sim.launch.yaml",
        {"run_dir": str(tmp_path / "run"), "max_distance_m": "100"},
    )
    out = io.StringIO()
    launcher = Launcher(graph, ros_domain, use_sim_time=True, grace_s=5.0, out=out)
    launcher.start()

    def kill_when_moving():
        end = time.monotonic() + 120
        while time.monotonic() < end and "travel_to_roi" not in out.getvalue():
            time.sleep(0.2)
        victim = next(p for p in launcher.procs if p.spec.name == "slam_fusion")
        os.killpg(victim.popen.pid, signal.SIGKILL)

    t = threading.Thread(target=kill_when_moving, daemon=True)
    t.start()
    res = launcher.wait(timeout_s=300)
    t.join(5)
    log = out.getvalue()
    assert not res.ok and res.failed_node == "slam_fusion", res.reason
    assert "died with exit code -9" in res.reason
    assert "[launcher] ERROR: node slam_fusion died" in log
    assert all(code is not None for code in res.exit_codes.values()), res.exit_codes
    for p in launcher.procs:
        assert p.popen.poll() is not None, f"{p.spec.name} still running"


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v"]))
