"""The installed `navigator` executable starts with the shipped YAML and shuts down cleanly."""

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from scanbot_common import dds

PKG = Path(__file__).resolve().parents[1]
EXE = (
    PKG.parents[1] / "install" / "scanbot_navigation" / "lib" / "scanbot_navigation" / "navigator"
)


@pytest.mark.skipif(not EXE.exists(), reason="workspace not built (colcon build)")
def test_executable_starts_with_yaml_and_exits_cleanly_on_sigint(ros_domain, rclpy_context):
    """... and, spinning in the shipped EventsExecutor, serves the lifecycle services: a
    lifecycle manager in another process sees it active and can deactivate it."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from scanbot_common.testing import lifecycle_state, lifecycle_transition, spinner

    env = dds.node_environment(domain_id=ros_domain)
    proc = subprocess.Popen(
        [str(EXE), "--ros-args", "--params-file", str(PKG / "config" / "navigator.yaml")],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stderr.readline, "")))
    reader.start()
    try:
        # wait for the node to be up (imports and numba caches take seconds on a busy machine)
        end = time.monotonic() + 120
        while not any("goals on /scanbot/roi_goal" in ln for ln in lines):
            assert proc.poll() is None, "navigator exited early:\n" + "".join(lines)
            assert time.monotonic() < end, "navigator did not start within 120 s"
            time.sleep(0.1)
        probe = rclpy.create_node("lifecycle_probe", context=rclpy_context)
        ex = SingleThreadedExecutor(context=rclpy_context)
        ex.add_node(probe)
        spin_until = spinner(ex)
        try:
            assert lifecycle_state(probe, "navigator", spin_until) == "active"
            assert lifecycle_transition(probe, "navigator", "deactivate", spin_until)
            assert lifecycle_state(probe, "navigator", spin_until) == "inactive"
        finally:
            ex.shutdown()
            probe.destroy_node()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        reader.join(10)
    err = "".join(lines)
    out = proc.stdout.read()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "Traceback" not in out, err
