"""Graph files (ROS 2 YAML launch subset) and the launcher, with real child processes."""

import io
import stat
import sys
import textwrap
import time

import pytest

from scanbot_bringup.graph import load_graph, node_command, parse_graph
from scanbot_bringup.launcher import Launcher


@pytest.fixture
def prefix(tmp_path, monkeypatch):
    """A fake install prefix with package 'fakepkg' and executables written by the test."""
    (tmp_path / "share/ament_index/resource_index/packages").mkdir(parents=True)
    (tmp_path / "share/ament_index/resource_index/packages/fakepkg").write_text("")
    (tmp_path / "share/fakepkg").mkdir()
    (tmp_path / "lib/fakepkg").mkdir(parents=True)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))

    def add(name, body):
        path = tmp_path / "lib/fakepkg" / name
        path.write_text(f"#!{sys.executable}\n" + textwrap.dedent(body))
        path.chmod(path.stat().st_mode | stat.S_IEXEC)
        return path

    return tmp_path, add


WORKER = """
import signal, sys, time
print("worker up", sys.argv[1:], flush=True)
signal.signal(signal.SIGINT, lambda *a: (print("worker got SIGINT", flush=True), sys.exit(0)))
while True:
    time.sleep(0.05)
"""


def test_parse_graph_args_substitutions_and_command(prefix):
    root, _ = prefix
    (root / "share/fakepkg/p.yaml").write_text("x: {ros__parameters: {a: 1}}\n")
    g = parse_graph(
        textwrap.dedent(
            """
            launch:
            - arg: {name: robot, default: fetch}
            - node:
                pkg: fakepkg
                exec: worker
                name: $(var robot)_worker
                on_exit: shutdown
                param:
                - {from: "$(find-pkg-share fakepkg)/p.yaml"}
                - {name: rate_hz, value: 10}
                - {name: flag, value: true}
                remap:
                - {from: /odom, to: /$(var robot)/odom}
            """
        ),
        {"robot": "r2"},
    )
    (node,) = g.nodes
    assert node.name == "r2_worker" and node.on_exit_shutdown
    assert node.params_files == (str(root / "share/fakepkg/p.yaml"),)
    cmd = node_command(node, root / "lib/fakepkg/worker", {"use_sim_time": True})
    assert cmd[1:] == [
        "--ros-args", "-r", "__node:=r2_worker",
        "--params-file", str(root / "share/fakepkg/p.yaml"),
        "-p", "rate_hz:=10", "-p", "flag:=true", "-p", "use_sim_time:=true",
        "-r", "/odom:=/r2/odom",
    ]  # fmt: skip


@pytest.mark.parametrize(
    "text, match",
    [
        ("nodes: []", "top-level 'launch:'"),
        ("launch: [{node: {exec: x}}]", "'pkg' is required"),
        ("launch: [{node: {pkg: a, exec: b, colour: red}}]", "unsupported keys"),
        ("launch: [{node: {pkg: a, exec: b, name: $(var nope)}}]", "not a declared arg"),
        ("launch: [{node: {pkg: a, exec: b}}, {node: {pkg: a, exec: b}}]", "duplicate node"),
        ("launch: [{group: {}}]", "unsupported entry"),
        ("launch: [{node: {pkg: a, exec: b, on_exit: respawn}}]", "on_exit"),
        ("launch: [", "not valid YAML"),
    ],
)
def test_parse_graph_rejects_bad_files(text, match):
    with pytest.raises(ValueError, match=match):
        parse_graph(text)


def test_unknown_override_and_missing_executable(prefix):
    with pytest.raises(ValueError, match="unknown args"):
        parse_graph("launch: [{node: {pkg: a, exec: b}}]", {"x": "1"})
    g = parse_graph("launch: [{node: {pkg: fakepkg, exec: nothere}}]")
    with pytest.raises(ValueError, match="no executable"):
        Launcher(g, domain_id=1, out=io.StringIO()).start()


def _graph(*nodes):
    return parse_graph("launch:\n" + "".join(f"- node: {n}\n" for n in nodes))


def test_mission_end_shuts_the_graph_down_cleanly(prefix):
    _, add = prefix
    add("worker", WORKER)
    add("mission", 'import time\nprint("scanning", flush=True)\ntime.sleep(1.0)\nprint("done")\n')
    out = io.StringIO()
    g = _graph(
        "{pkg: fakepkg, exec: worker, name: w1}",
        "{pkg: fakepkg, exec: mission, on_exit: shutdown}",
    )
    res = Launcher(g, domain_id=3, out=out).run(timeout_s=60)
    log = out.getvalue()
    assert res.ok, log
    assert res.exit_codes == {"w1": 0, "mission": 0}
    assert "[w1] worker up" in log and "[mission] scanning" in log
    assert "[w1] worker got SIGINT" in log


def test_dead_node_is_reported_with_its_last_lines(prefix):
    _, add = prefix
    add("worker", WORKER)
    add(
        "crasher",
        'import sys, time\ntime.sleep(0.5)\nprint("about to fail", flush=True)\nsys.exit(3)\n',
    )
    out = io.StringIO()
    g = _graph("{pkg: fakepkg, exec: worker, on_exit: shutdown}", "{pkg: fakepkg, exec: crasher}")
    res = Launcher(g, domain_id=3, out=out).run(timeout_s=60)
    assert not res.ok and res.failed_node == "crasher"
    assert "exit code 3" in res.reason and "about to fail" in res.last_lines
    assert res.exit_codes["worker"] == 0  # shut down cleanly by SIGINT
    assert "[launcher]   | about to fail" in out.getvalue()


def test_stubborn_node_is_escalated_to_sigkill(prefix):
    _, add = prefix
    add("stubborn", "import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\nprint('up', flush=True)\n"
        "while True: time.sleep(0.05)\n")  # fmt: skip
    add("mission", "import time\ntime.sleep(1.0)\n")
    g = _graph(
        "{pkg: fakepkg, exec: stubborn}", "{pkg: fakepkg, exec: mission, on_exit: shutdown}"
    )
    res = Launcher(g, domain_id=3, grace_s=0.5, out=io.StringIO()).run(timeout_s=60)
    assert res.ok
    assert res.exit_codes["stubborn"] == -9


def test_environment_has_the_dds_profile(prefix):
    _, add = prefix
    add("envdump", "import os\nfor k in ('ROS_DOMAIN_ID', 'FASTRTPS_DEFAULT_PROFILES_FILE',"
        " 'ROS_AUTOMATIC_DISCOVERY_RANGE'):\n    print(k, os.environ.get(k), flush=True)\n")  # fmt: skip
    out = io.StringIO()
    g = _graph("{pkg: fakepkg, exec: envdump, on_exit: shutdown}")
    assert Launcher(g, domain_id=42, out=out).run(timeout_s=30).ok
    log = out.getvalue()
    assert "ROS_DOMAIN_ID 42" in log and "ROS_AUTOMATIC_DISCOVERY_RANGE LOCALHOST" in log
    assert "fastdds_profile.xml" in log


def test_load_graph_missing_file(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        load_graph(tmp_path / "none.yaml")


def test_shipped_graph_files_parse_and_resolve():
    from scanbot_bringup.graph import find_executable, find_pkg_share

    share = find_pkg_share("scanbot_bringup")
    for name in ("sim.launch.yaml", "robot.launch.yaml", "fetch_sim.launch.yaml"):
        g = load_graph(
            share / "launch" / name, {"run_dir": "/tmp/x"} if "fetch" not in name else {}
        )
        assert sum(n.on_exit_shutdown for n in g.nodes) == (0 if "fetch" in name else 1)
        for n in g.nodes:
            exe = find_executable(n.pkg, n.exec)
            node_command(n, exe)  # every params file exists


def test_every_node_log_is_kept_in_the_log_dir_and_named_on_failure(prefix, tmp_path):
    _, add = prefix
    add("worker", WORKER)
    add("crasher", 'import sys, time\nprint("line one", flush=True)\ntime.sleep(0.5)\n'
                   'print("about to fail", flush=True)\nsys.exit(3)\n')  # fmt: skip
    from scanbot_bringup.console import StatusConsole

    out = io.StringIO()
    logs = tmp_path / "run" / "logs"
    g = _graph("{pkg: fakepkg, exec: worker, on_exit: shutdown}", "{pkg: fakepkg, exec: crasher}")
    res = Launcher(g, domain_id=3, log_dir=logs, console=StatusConsole(out)).run(timeout_s=60)
    assert not res.ok and res.failed_node == "crasher"
    assert (logs / "crasher.log").read_text() == "line one\nabout to fail\n"
    assert "worker up" in (logs / "worker.log").read_text()
    assert "worker got SIGINT" in (logs / "worker.log").read_text()
    assert "died with exit code 3" in (logs / "launcher.log").read_text()
    shown = out.getvalue()
    assert "line one" not in shown.split("last log lines")[0], "info lines stay in the log files"
    assert "about to fail" in shown and str(logs / "crasher.log") in shown


FLAKY = """
import pathlib, sys, time
counter = pathlib.Path(sys.argv[1])  # the node's own argument, before --ros-args
n = int(counter.read_text()) if counter.exists() else 0
counter.write_text(str(n + 1))
import os
profile = os.path.basename(os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", ""))
print(f"flaky start {n} restore={'restore_checkpoint:=true' in sys.argv} {profile}", flush=True)
if n < 2:
    time.sleep(0.2)
    sys.exit(9)  # the first two runs die
while True:
    time.sleep(0.05)
"""


def test_a_respawn_node_is_restarted_with_back_off_and_the_run_goes_on(prefix, tmp_path):
    _, add = prefix
    add("flaky", FLAKY)
    add("mission", 'import time\ntime.sleep(4.0)\nprint("done", flush=True)\n')
    counter = tmp_path / "count"
    out = io.StringIO()
    g = _graph(
        f'{{pkg: fakepkg, exec: flaky, respawn: true, respawn_delay: 0.3, args: "{counter}"}}',
        "{pkg: fakepkg, exec: mission, on_exit: shutdown}",
    )
    t0 = time.monotonic()
    res = Launcher(g, domain_id=3, out=out).run(timeout_s=60)
    log = out.getvalue()
    assert res.ok, log
    assert counter.read_text() == "3", "died twice, the third run stayed up"
    assert "restarting it in 0.3 s (1/3)" in log and "restarting it in 0.6 s (2/3)" in log
    assert "respawned flaky" in log and "[flaky] flaky start 2" in log
    # the first start is plain; each restart asks the node to resume from its checkpoint
    assert "flaky start 0 restore=False" in log and "flaky start 2 restore=True" in log
    # ... and talks over UDP only (a killed process's shared-memory port can leave it deaf)
    assert "flaky start 0 restore=False fastdds_profile.xml" in log
    assert "flaky start 2 restore=True fastdds_profile_udp.xml" in log
    assert time.monotonic() - t0 >= 0.9  # the back-off was waited: 0.2 + 0.3 + 0.2 + 0.6


def test_a_respawn_node_that_keeps_dying_ends_the_run_after_its_limit(prefix, tmp_path):
    _, add = prefix
    add("worker", WORKER)
    add("crasher", 'import sys\nprint("bad config", flush=True)\nsys.exit(4)\n')
    out = io.StringIO()
    g = _graph("{pkg: fakepkg, exec: worker, on_exit: shutdown}",
               "{pkg: fakepkg, exec: crasher, respawn: true, respawn_delay: 0.05}")  # fmt: skip
    res = Launcher(g, domain_id=3, out=out, max_respawns=2).run(timeout_s=60)
    assert not res.ok and res.failed_node == "crasher"
    assert res.reason == "node crasher died with exit code 4 after 2 restarts", res.reason
    assert "bad config" in res.last_lines


@pytest.mark.parametrize(
    "node, match",
    [
        ("{pkg: fakepkg, exec: w, respawn: maybe}", "respawn"),
        ("{pkg: fakepkg, exec: w, respawn: true, respawn_delay: -1}", "respawn_delay"),
        ("{pkg: fakepkg, exec: w, respawn: true, on_exit: shutdown}", "cannot respawn"),
    ],
)
def test_bad_respawn_settings_are_refused(node, match):
    with pytest.raises(ValueError, match=match):
        _graph(node)


def test_sim_graph_passes_the_local_policy_choice_to_its_node():
    from scanbot_bringup.graph import find_pkg_share

    share = find_pkg_share("scanbot_bringup")
    g = load_graph(share / "launch" / "sim.launch.yaml",
                   {"run_dir": "/tmp/x", "local_policy": "learned", "local_model_path": "/m"})  # fmt: skip
    node = next(n for n in g.nodes if n.name == "local_policy")
    assert dict(node.params) == {"policy": "learned", "model_path": "/m", "output_dir": "/tmp/x"}
    planner = next(n for n in g.nodes if n.name == "global_policy")
    assert dict(planner.params)["output_dir"] == "/tmp/x"  # both planners checkpoint their memory
    default = load_graph(share / "launch" / "sim.launch.yaml", {"run_dir": "/tmp/x"})
    node = next(n for n in default.nodes if n.name == "local_policy")
    assert dict(node.params)["policy"] == "greedy"


def test_every_sensor_argument_of_a_scan_is_an_argument_of_the_sim_graph():
    """Regression: new NoiseConfig fields (slip_*, freeze_*) reached the scan's graph
    arguments but not sim.launch.yaml, and every graph scan failed on "unknown args"."""
    from scanbot_bringup.graph import find_pkg_share
    from scanbot_bringup.scan import EVAL_POSE_MODE, _sensor_args

    share = find_pkg_share("scanbot_bringup")
    for sensor in ("realistic", "ideal"):
        for pose in EVAL_POSE_MODE:
            args = _sensor_args("small", 100000, sensor, pose)
            g = load_graph(share / "launch" / "sim.launch.yaml", {"run_dir": "/tmp/x", **args})
            sim = next(n for n in g.nodes if n.name == "sim_bridge")
            params = dict(sim.params)
            for k, v in args.items():
                if not k.startswith("camera_"):
                    assert params[f"noise.{k}"] == v, k


def test_the_robot_graph_fed_by_the_simulator_under_the_fetchs_names(tmp_path):
    """scan --graph robot: robot.launch.yaml's nodes as they are, plus the simulator publishing
    the head camera at 640 x 480 under /head_camera/depth_registered/*, with the evaluation's
    sensor model, and the recorder also keeping the ground truth for the metrics."""
    import argparse

    from scanbot_bringup.scan import ROBOT_GRAPH_EVAL_TOPICS, add_scan_arguments, build_graph

    p = argparse.ArgumentParser()
    add_scan_arguments(p)
    a = p.parse_args(["--graph", "robot", "--pose-mode", "odometry_model"])
    g = build_graph(a, tmp_path, "", "")
    by = {n.name: n for n in g.nodes}
    sim, slam, rec = by["sim_bridge"], by["slam_fusion"], by["recorder"]
    params = dict(sim.params)
    assert (params["camera.width_px"], params["camera.height_px"]) == ("640", "480")
    assert dict(sim.remaps)["/camera/depth/image_raw"] == "/head_camera/depth_registered/image_raw"
    assert float(params["noise.depth_sigma_base_m"]) > 0  # the realistic sensor
    slam_p = dict(slam.params)
    assert slam_p["depth_topic"] == "/head_camera/depth_registered/image_raw"
    assert slam_p["depth_decimation"] == "5" and slam_p["pose.mode"] == "odometry_model"
    assert slam_p["odom_origin_xyyaw"] != "[0.0, 0.0, 0.0]", "anchored at the scene's start"
    # the perception's camera mount is the simulated head's, tilted 25 deg down
    import json

    import numpy as np

    from scanbot_perception.core.cloud import mount_transform
    from scanbot_sim_bridge.config import CameraConfig

    assert params["camera.tilt_deg"] == "25.0"
    mount = mount_transform(tuple(json.loads(slam_p["camera_xyz_m"])),
                            tuple(json.loads(slam_p["camera_rpy_rad"])))  # fmt: skip
    want = CameraConfig(hfov_deg=58.0, tilt_deg=25.0).T_base_camera()
    np.testing.assert_allclose(mount, want, atol=1e-5)
    assert dict(by["navigator"].params)["node.pose_source"] == "odometry_tf"
    topics = dict(rec.params)["topics"]
    assert all(t in topics for t in ROBOT_GRAPH_EVAL_TOPICS)
    assert "/head_camera/depth_registered/image_raw:sensor_msgs/msg/Image" in topics
