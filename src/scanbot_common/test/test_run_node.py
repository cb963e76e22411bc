"""run_node in each executor (``SCANBOT_EXECUTOR``): a node spins, takes messages and timers, and a SIGINT — the
launcher's stop — ends it with ``close()`` called (the EventsExecutor's own ``spin()`` never
returned on SIGINT: the reason for the spin_once loop)."""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from scanbot_common.node_utils import EXECUTORS

CHILD = textwrap.dedent(
    """
    import sys
    from rclpy.node import Node
    from std_msgs.msg import String
    from scanbot_common.node_utils import run_node

    class Echo(Node):
        def __init__(self):
            super().__init__("echo_" + sys.argv[1])
            self.ticks = 0
            self.got = 0
            self.create_subscription(String, "/run_node_test", self.on_msg, 10)
            self.pub = self.create_publisher(String, "/run_node_test", 10)
            self.create_timer(0.02, self.on_tick)

        def on_tick(self):
            self.ticks += 1
            self.pub.publish(String(data="x"))
            if self.ticks == 10:
                print("SPINNING", flush=True)

        def on_msg(self, msg):
            self.got += 1

        def close(self):
            print(f"CLOSED ticks>0={self.ticks > 0} got>0={self.got > 0}", flush=True)

    run_node(Echo, ["x"])
    """
)


def _wait_for(lines: list[str], text: str, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(text in ln for ln in lines):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("executor", EXECUTORS)
def test_a_node_spins_and_a_sigint_ends_it_with_close_called(executor):
    env = {**os.environ, "SCANBOT_EXECUTOR": executor}
    proc = subprocess.Popen([sys.executable, "-c", CHILD, executor], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")))
    reader.start()
    try:
        assert _wait_for(lines, "SPINNING", 30), f"the node did not spin ({executor}): {lines}"
        time.sleep(0.3)  # let it take a few of its own messages
        proc.send_signal(signal.SIGINT)
        # a node that ignores SIGINT fails here
        assert _wait_for(lines, "CLOSED", 5), f"SIGINT did not end the node: {lines}"
        proc.wait(timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
        reader.join(timeout=5)
    assert any("CLOSED ticks>0=True got>0=True" in ln for ln in lines), lines


def test_an_unknown_executor_is_refused(monkeypatch):
    from scanbot_common.node_utils import executor_kind, make_executor

    with pytest.raises(ValueError, match="executor"):
        make_executor("multi")
    monkeypatch.setenv("SCANBOT_EXECUTOR", "multi")
    with pytest.raises(ValueError, match="SCANBOT_EXECUTOR"):
        executor_kind()
    monkeypatch.delenv("SCANBOT_EXECUTOR")
    assert executor_kind() == "events"
