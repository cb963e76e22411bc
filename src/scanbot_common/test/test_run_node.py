"""run_node in each executor (``SCANBOT_EXECUTOR``): a node spins, takes messages and timers, and a SIGINT — the
launcher's stop — ends it with ``close()`` called (the EventsExecutor's own ``spin()`` never
returned on SIGINT: the reason for the spin_once loop)."""

import contextlib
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


@contextlib.contextmanager
def _child(code: str, args: list[str], executor: str):
    """``code`` running in a child with ``SCANBOT_EXECUTOR=executor``: (process, its lines so
    far); killed and reaped on exit."""
    env = {**os.environ, "SCANBOT_EXECUTOR": executor}
    proc = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")))
    reader.start()
    try:
        yield proc, lines
    finally:
        if proc.poll() is None:
            proc.kill()
        reader.join(timeout=5)


def _signal_child(code: str, args: list[str], executor: str, ready: str, sig, wait_s: float,
                  settle_s: float) -> list[str]:  # fmt: skip
    """Once the child prints ``ready`` (and ``settle_s`` later) send ``sig`` and wait up to
    ``wait_s`` for "CLOSED"; its lines."""
    with _child(code, args, executor) as (proc, lines):
        assert _wait_for(lines, ready, 30), f"the node did not start ({executor}): {lines}"
        time.sleep(settle_s)
        proc.send_signal(sig)
        # a node that ignores the signal fails here
        assert _wait_for(lines, "CLOSED", wait_s), f"{sig!r} did not end the node: {lines}"
        proc.wait(timeout=5)
    return lines


@pytest.mark.parametrize("executor", EXECUTORS)
def test_a_node_spins_and_a_sigint_ends_it_with_close_called(executor):
    # settle: let it take a few of its own messages
    lines = _signal_child(CHILD, [executor], executor, "SPINNING", signal.SIGINT, 5, 0.3)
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


BUSY_CHILD = textwrap.dedent(
    """
    import time
    from rclpy.node import Node
    from scanbot_common.node_utils import run_node

    class Busy(Node):
        def __init__(self):
            super().__init__("busy")
            self.done = False
            self.create_timer(0.05, self.on_tick)

        def on_tick(self):
            if self.done:
                return
            print("IN_CALLBACK", flush=True)
            deadline = time.monotonic() + 1.5
            n = 0
            while time.monotonic() < deadline:  # Python bytecode all along: interruptible
                n += 1
            self.done = True
            print("CALLBACK_DONE", flush=True)

        def close(self):
            print(f"CLOSED done={self.done}", flush=True)

    run_node(Busy)
    """
)


@pytest.mark.parametrize("executor", EXECUTORS)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_lets_the_running_callback_finish_before_close(executor, sig):
    """The launcher's SIGINT arrives while a callback runs: the callback finishes, then the
    node closes. Python's default handler raised KeyboardInterrupt inside it (the recorder lost
    an MCAP chunk so: its data taken from the chunk builder, never written)."""
    lines = _signal_child(BUSY_CHILD, [], executor, "IN_CALLBACK", sig, 10, 0.2)
    assert any("CALLBACK_DONE" in ln for ln in lines), f"callback interrupted: {lines}"
    assert any("CLOSED done=True" in ln for ln in lines), lines


STUCK_CHILD = textwrap.dedent(
    """
    import time
    from rclpy.node import Node
    from scanbot_common.node_utils import run_node

    class Stuck(Node):
        def __init__(self):
            super().__init__("stuck")
            self.create_timer(0.05, self.on_tick)

        def on_tick(self):
            print("IN_CALLBACK", flush=True)
            while True:  # never returns by itself
                time.sleep(0.01)

        def close(self):
            print("CLOSED", flush=True)

    run_node(Stuck)
    """
)


@pytest.mark.parametrize("executor", EXECUTORS)
def test_a_second_signal_interrupts_a_callback_that_never_returns(executor):
    """The launcher escalates SIGINT → SIGTERM: the first waits for the callback, the second
    interrupts it, and the node still closes."""
    with _child(STUCK_CHILD, [], executor) as (proc, lines):
        assert _wait_for(lines, "IN_CALLBACK", 30), f"the node did not start: {lines}"
        proc.send_signal(signal.SIGINT)
        assert not _wait_for(lines, "CLOSED", 1.0), "the first signal cut the callback short"
        proc.send_signal(signal.SIGTERM)
        assert _wait_for(lines, "CLOSED", 10), f"the second signal did not end it: {lines}"
        proc.wait(timeout=5)
