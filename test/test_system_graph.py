"""System tests: the real multi-process ScanBot graph on a private DDS domain."""

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from scanbot_bringup.graph import find_pkg_share, load_graph
from scanbot_bringup.killtable import pid_of
from scanbot_bringup.launcher import Launcher

#: The scanned house and the mission budget (as `make scan`'s defaults).
SPLIT, SEED, BUDGET_M = "small", 100_000, 60.0
#: In-process and graph runs of one scene and seed take different paths (the graph's timing is
#: not the runner's lock-step), so they agree on the outcome, not on every metre.
AGREEMENT_TOL = 0.05


@pytest.fixture(scope="module")
def graph_scan(tmp_path_factory):
    """One `scanbot scan` of the small house as the real multi-process graph (its own private
    domain), shared by the tests below: (run directory, metrics, the command's output)."""
    run = tmp_path_factory.mktemp("graph") / "run"
    cmd = [sys.executable, "-m", "scanbot_bringup.cli", "scan", "--out", str(run),
           "--split", SPLIT, "--seed", str(SEED), "--max-distance-m", str(BUDGET_M),
           "--timeout-s", "1500"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1600)
    log = proc.stdout[-4000:] + proc.stderr[-4000:]
    assert proc.returncode == 0, log
    return run, json.loads((run / "metrics.json").read_text()), proc.stdout, log


def _why(run: Path) -> str:
    """What to read when a scan falls short: the mission's and global policy's last log lines
    and the frontier search replayed on the last recorded decisions."""
    from scanbot_global_planner.core.decision_record import explain

    out = io.StringIO()
    for name in ("mission.log", "global_policy.log"):
        f = run / "logs" / name
        if f.is_file():
            lines = [ln for ln in f.read_text().splitlines() if "[progress]" not in ln]
            out.write(f"--- {name}\n" + "\n".join(lines[-15:]) + "\n")
    for rec in sorted((run / "decisions").glob("*.npz"))[-3:]:
        out.write(f"--- {rec.name}\n")
        try:
            explain(rec, out=out)
        except (OSError, ValueError) as exc:
            out.write(f"{exc}\n")
    return out.getvalue()[-6000:]


def test_the_graph_scans_a_small_house_to_sc_0_8_and_leaves_every_output(graph_scan):
    run, m, stdout, log = graph_scan
    why = "" if m["sc"]["0.05"] >= 0.8 and m["mc"] >= 0.9 else _why(run)
    for name in ("mesh_instances.ply", "mesh_categories.ply", "quality_map.png", "trajectory.png",
                 "metrics.json", "bag/metadata.yaml"):  # fmt: skip
        assert (run / name).is_file() and (run / name).stat().st_size > 0, f"missing {name}\n{log}"
    assert m["mission"]["state"] == "finished", m
    assert m["sc"]["0.05"] >= 0.8, (m, why)
    assert m["mc"] >= 0.9 and m["distance_m"] > 5.0, (m, why)
    # every decision of the global policy is recorded with the observation it was made on
    assert len(list((run / "decisions").glob("*.npz"))) >= max(1, m["mission"]["rois"]), m[
        "mission"
    ]
    assert "[progress]" in stdout  # not a terminal: plain lines
    logs = run / "logs"
    assert {"launcher.log", "mission.log", "slam_fusion.log", "navigator.log",
            "recorder.log"} <= {f.name for f in logs.iterdir()}, log  # fmt: skip
    assert "[progress]" in (logs / "mission.log").read_text()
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
        offered = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    # replay must re-latch the static transform and the maps (rosbag2 #1049)
    for topic in ("/tf_static", "/scanbot/occupancy", "/scanbot/map_cloud"):
        assert offered[topic][0].durability.name == "TRANSIENT_LOCAL", (topic, offered[topic])
    first = sorted((run / "bag").glob("*.mcap"))[0]
    with open(first, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert next(iter(reader.iter_decoded_messages())) is not None
        fh.seek(0)
        chunks = make_reader(fh).get_summary().chunk_indexes
        assert chunks and {c.compression for c in chunks} == {"zstd"}


def test_the_bag_holds_the_rep105_tree_published_live(graph_scan):
    """map→odom (slam_fusion) ∘ odom→base_link (sim) ∘ base_link→camera (/tf_static) as the
    graph published them; map→odom ∘ odom→base_link at a pose stamp is the estimated pose."""
    import numpy as np
    from rosbags.rosbag2 import Reader

    from scanbot_bringup.core.bag import TYPESTORE
    from scanbot_common.core import transforms as tr

    run, *_ = graph_scan
    edges: dict[tuple[str, str, str], dict[int, np.ndarray]] = {}
    poses: dict[int, np.ndarray] = {}

    def matrix(t):
        q, v = t.rotation, t.translation
        return tr.make_transform(tr.quat_to_matrix([q.x, q.y, q.z, q.w]), [v.x, v.y, v.z])

    with Reader(run / "bag") as r:
        for c, _, raw in r.messages():
            if c.topic in ("/tf", "/tf_static"):
                for t in TYPESTORE.deserialize_cdr(raw, c.msgtype).transforms:
                    stamp = t.header.stamp.sec * 10**9 + t.header.stamp.nanosec
                    key = (c.topic, t.header.frame_id, t.child_frame_id)
                    edges.setdefault(key, {})[stamp] = matrix(t.transform)
            elif c.topic == "/scanbot/pose":
                o = TYPESTORE.deserialize_cdr(raw, c.msgtype)
                p, q = o.pose.pose.position, o.pose.pose.orientation
                stamp = o.header.stamp.sec * 10**9 + o.header.stamp.nanosec
                poses[stamp] = tr.make_transform(tr.quat_to_matrix([q.x, q.y, q.z, q.w]),
                                                 [p.x, p.y, p.z])  # fmt: skip
    assert {("/tf", "map", "odom"), ("/tf", "odom", "base_link"),
            ("/tf_static", "base_link", "camera_depth_optical_frame")} <= set(edges), set(edges)  # fmt: skip
    m2o, o2b = edges[("/tf", "map", "odom")], edges[("/tf", "odom", "base_link")]
    common = sorted(set(m2o) & set(o2b) & set(poses))
    assert len(common) > 20, (len(m2o), len(o2b), len(poses))
    # exact (≤ 1e-14) at nearly every stamp; the rare frame whose odometry was interpolated
    # (the sample at its stamp arrived too late) is off by the interpolation's error: 1 of
    # 1,205 at 1.1e-4 m on an idle machine, 2 of 1,157 at 1.3 and 4.0 cm on a loaded one
    # (2026-12-20) — a wrong composition would be wrong at every stamp
    errors = np.array([np.abs(m2o[s] @ o2b[s] - poses[s]).max() for s in common])
    assert (errors > 1e-9).mean() <= 0.01, np.sort(errors)[-10:]
    assert errors.max() < 0.1, errors.max()
    assert np.median(errors) < 1e-9, np.median(errors)


def test_replay_of_the_bag_reproduces_the_live_metrics(graph_scan):
    # the same perception cores offline reproduce the live run's MC and SC within 0.05 (a
    # frame the best-effort sensor QoS dropped in one process but not the other, and the last
    # map cloud being up to 5 s old, make the two differ slightly)
    run, m, _, _ = graph_scan
    rep = subprocess.run([sys.executable, "-m", "scanbot_bringup.cli", "replay", str(run / "bag")],
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert rep.returncode == 0, rep.stderr[-3000:]
    r = json.loads((run / "replay_metrics.json").read_text())
    assert abs(r["mc"] - m["mc"]) <= 0.05, (r["mc"], m["mc"])
    assert abs(r["sc"]["0.05"] - m["sc"]["0.05"]) <= 0.05, (r["sc"], m["sc"])
    assert "oc" in r and "oq" in r


def test_in_process_and_graph_runs_of_one_scene_agree(graph_scan):
    from scanbot_bringup.core.episode import EpisodeConfig, run_episode

    run, m, _, _ = graph_scan
    res = run_episode(EpisodeConfig(split=SPLIT, seed=SEED, global_policy="frontier",
                                    local_policy="greedy", pose_mode="gt",
                                    max_distance_m=BUDGET_M))  # fmt: skip
    ip = res.final
    d_mc, d_sc = abs(ip["mc"] - m["mc"]), abs(ip["sc"]["0.05"] - m["sc"]["0.05"])
    # when they disagree, the graph run's last decisions and goal outcomes go with the failure
    # (the run directory is gone once pytest prunes its temporary directories)
    why = "" if max(d_mc, d_sc) <= AGREEMENT_TOL else _why(run)
    assert d_mc <= AGREEMENT_TOL, ("MC in-process vs graph", ip["mc"], m["mc"], why)
    sc = (ip["sc"]["0.05"], m["sc"]["0.05"])
    assert d_sc <= AGREEMENT_TOL, ("SC@5cm in-process vs graph", *sc, why)


def test_a_dead_node_is_reported_and_the_graph_shuts_down(ros_domain, tmp_path):
    """A node that is not marked respawn (the simulator: the recorder respawns since it can go
    on in a new bag) dies: the launcher names it and shuts the whole graph down."""
    graph = load_graph(
        find_pkg_share("scanbot_bringup") / "launch" / "sim.launch.yaml",
        {"run_dir": str(tmp_path / "run"), "max_distance_m": "100"},
    )
    assert not next(n for n in graph.nodes if n.name == "sim_bridge").respawn
    assert next(n for n in graph.nodes if n.name == "recorder").respawn
    out = io.StringIO()
    launcher = Launcher(graph, ros_domain, use_sim_time=True, grace_s=5.0, out=out)
    launcher.start()

    def kill_when_moving():
        end = time.monotonic() + 120
        while time.monotonic() < end and "travel_to_roi" not in out.getvalue():
            time.sleep(0.2)
        victim = next(p for p in launcher.procs if p.spec.name == "sim_bridge")
        os.killpg(victim.popen.pid, signal.SIGKILL)

    t = threading.Thread(target=kill_when_moving, daemon=True)
    t.start()
    res = launcher.wait(timeout_s=300)
    t.join(5)
    log = out.getvalue()
    assert not res.ok and res.failed_node == "sim_bridge", res.reason
    assert "died with exit code -9" in res.reason
    assert "[launcher] ERROR: node sim_bridge died" in log
    assert all(code is not None for code in res.exit_codes.values()), res.exit_codes
    for p in launcher.procs:
        assert p.popen.poll() is not None, f"{p.spec.name} still running"


def test_two_scans_in_one_graph_with_the_graph_reset_between_them(tmp_path):
    """`scanbot soak` with 2 short scans: the mission resets every node between them, the
    second scan starts from an empty map at the start pose and ends like the first (same
    house, same budget, the same planners), each scan's outputs are kept, and every node
    process is still the one started (no restart)."""
    out = tmp_path / "soak"
    cmd = [sys.executable, "-m", "scanbot_bringup.cli", "soak", "--out", str(out),
           "--split", SPLIT, "--seed", str(SEED), "--scans", "2", "--max-distance-m", "6",
           "--timeout-s", "900", "--console", "plain"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1000)
    log = proc.stdout[-4000:] + proc.stderr[-3000:]
    assert proc.returncode == 0, log
    res = json.loads((out / "soak.json").read_text())
    one, two = res["scans"]
    for r in (one, two):
        assert r["termination"] == "budget_spent" and 5.5 <= r["distance_m"] <= 8.0, r
    # both from an empty map at the start pose; the first ROI of a graph scan of this house
    # flips between two near-tied frontiers ((7.10, 1.95) or (8.30, 8.00): seen across the
    # session-14 kill tables), and 6 m later SC differed by 0.114 between two such scans
    assert abs(one["mc"] - two["mc"]) <= 0.1 and abs(one["sc"] - two["sc"]) <= 0.2, (one, two)
    assert len(res["samples"]) == 2 and all(res["samples"][1][n] for n in res["samples"][0])
    for name in ("/navigator/reset", "/sim/reset", "/slam_fusion/reset", "/quality_map/reset",
                 "/global_policy/reset", "/local_policy/reset"):  # fmt: skip
        assert f"[mission] {name}:" in proc.stdout, name
    assert "respawned" not in proc.stdout
    run = out / "soak"
    assert (run / "mesh_instances.ply").is_file() and (
        run / "scan_2" / "mesh_instances.ply"
    ).is_file()
    assert (run / "quality_map.png").is_file() and (run / "scan_2" / "quality_map.png").is_file()


@pytest.mark.skipif(
    os.environ.get("SCANBOT_RELIABILITY") != "1",
    reason="a second full graph scan (~6 min): `make reliability` runs it",
)
def test_slam_fusion_killed_mid_scan_is_respawned_and_the_scan_completes(graph_scan, tmp_path):
    """kill -9 of slam_fusion while the robot drives: the launcher restarts it, it resumes its
    checkpointed TSDF, object map and pose, and the scan ends normally within 5 % of the
    undisturbed run's SC (issue #17's kill -9 table, its first row)."""
    _, undisturbed, *_ = graph_scan
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "scanbot_bringup.cli", "scan", "--out", str(run),
           "--split", SPLIT, "--seed", str(SEED), "--max-distance-m", str(BUDGET_M),
           "--timeout-s", "1500", "--console", "plain"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, killed = [], []
    for line in proc.stdout:
        lines.append(line)
        # well into the scan (a checkpoint every 10 s of wall time has been written by then)
        if not killed and "distance 15." in line and "[progress]" in line:
            pid = pid_of("slam_fusion", proc.pid)
            assert pid is not None, "slam_fusion not found"
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
    proc.wait(timeout=60)
    log = "".join(lines)
    assert killed, "the scan never reached 15 m"
    assert proc.returncode == 0, log[-4000:]
    assert "slam_fusion died with exit code -9; restarting it" in log
    assert "restored the TSDF, object map and pose" in log
    m = json.loads((run / "metrics.json").read_text())
    assert m["mission"]["state"] == "finished", m
    sc, sc0 = m["sc"]["0.05"], undisturbed["sc"]["0.05"]
    assert sc >= 0.95 * sc0, (sc, sc0)


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v"]))
