"""The installed `navigator` executable starts with the shipped YAML and shuts down cleanly."""

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from scanbot_common import dds

PKG = Path(__file__).resolve().parents[1]
EXE = (
    PKG.parents[1] / "install" / "scanbot_navigation" / "lib" / "scanbot_navigation" / "navigator"
)


@pytest.mark.skipif(not EXE.exists(), reason="workspace not built (colcon build)")
def test_executable_starts_with_yaml_and_exits_cleanly_on_sigint(ros_domain):
    env = dds.node_environment(domain_id=ros_domain)
    proc = subprocess.Popen(
        [str(EXE), "--ros-args", "--params-file", str(PKG / "config" / "navigator.yaml")],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        time.sleep(3.0)
        assert proc.poll() is None, f"navigator exited early:\n{proc.communicate()[1]}"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "Traceback" not in out, err
    assert "goals on /scanbot/roi_goal" in out + err
