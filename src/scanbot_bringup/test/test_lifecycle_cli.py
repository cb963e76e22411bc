"""``scanbot lifecycle``: a managed node's state read and changed from another process."""

from __future__ import annotations

import subprocess
import sys
import threading

from rclpy.executors import SingleThreadedExecutor

from scanbot_common import dds
from scanbot_navigation.navigator_node import NavigatorNode


def _cli(domain, *args, timeout=60, wait_s=20):
    env = dds.node_environment(domain_id=domain)
    return subprocess.run(
        [sys.executable, "-m", "scanbot_bringup.cli", "lifecycle", *args,
         "--domain-id", str(domain), "--timeout-s", str(wait_s)],
        env=env, capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


def test_lifecycle_command_reads_and_changes_a_running_nodes_state(ros_domain, rclpy_context):
    node = NavigatorNode(context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        got = _cli(ros_domain, "navigator")
        assert got.returncode == 0 and got.stdout.strip() == "navigator: active", got.stderr
        got = _cli(ros_domain, "navigator", "deactivate")
        assert got.returncode == 0 and got.stdout.strip() == "navigator: inactive", got.stderr
        assert not node.active
        got = _cli(ros_domain, "navigator", "deactivate")  # not a transition of inactive
        assert got.returncode == 1 and "refused in state inactive" in got.stderr
        got = _cli(ros_domain, "navigator", "activate")
        assert got.returncode == 0 and node.active
        got = _cli(ros_domain, "no_such_node", wait_s=2)
        assert got.returncode == 1 and "no /no_such_node/get_state" in got.stderr
    finally:
        stop.set()
        spinner.join(10)
        ex.shutdown()
        node.destroy_node()
