"""The DDS boundary by default (docs/security.md): a graph started the way `scan` starts it —
a private domain, localhost-only discovery — is heard by a participant on the same machine and
domain, and by nobody else: not a participant on another domain, not one on a different
network interface (a network namespace this test creates, joined to the host by a veth pair,
searching its whole subnet)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap

import pytest

from scanbot_common import dds

PUB = textwrap.dedent(
    """
    import time, rclpy
    from std_msgs.msg import String
    rclpy.init()
    n = rclpy.create_node("secret_publisher")
    p = n.create_publisher(String, "/scanbot/mission", 10)
    end = time.monotonic() + float(__import__("sys").argv[1])
    while time.monotonic() < end:
        p.publish(String(data="the map of this house"))
        rclpy.spin_once(n, timeout_sec=0.1)
    """
)
SUB = textwrap.dedent(
    """
    import time, rclpy
    from std_msgs.msg import String
    rclpy.init()
    n = rclpy.create_node("listener")
    got = []
    n.create_subscription(String, "/scanbot/mission", lambda m: got.append(m.data), 10)
    end = time.monotonic() + float(__import__("sys").argv[1])
    while time.monotonic() < end:
        rclpy.spin_once(n, timeout_sec=0.1)
    print(len(got), flush=True)
    """
)
LISTEN_S = 12.0


def _start(code: str, env: dict, seconds: float, prefix: tuple[str, ...] = ()):
    return subprocess.Popen([*prefix, sys.executable, "-c", code, str(seconds)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip


def _received(proc) -> int:
    out, err = proc.communicate(timeout=LISTEN_S + 60)
    assert proc.returncode == 0, err[-2000:]
    return int(out.strip().splitlines()[-1])


def _netns_available() -> bool:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    probe = f"scanbot_probe_{os.getpid()}"
    ok = subprocess.run(["ip", "netns", "add", probe], capture_output=True).returncode == 0
    if ok:
        subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return ok


@pytest.fixture
def netns():
    """A network namespace joined to the host by a veth pair (10.213.0.1 ↔ 10.213.0.2)."""
    if not _netns_available():
        pytest.skip("needs root and iproute2 network namespaces")
    ns, host_if, ns_if = f"scanbot_sec_{os.getpid()}", f"sbh{os.getpid() % 10000}", "sbn0"
    cmds = [
        ["ip", "netns", "add", ns],
        ["ip", "link", "add", host_if, "type", "veth", "peer", "name", ns_if, "netns", ns],
        ["ip", "addr", "add", "10.213.0.1/24", "dev", host_if],
        ["ip", "link", "set", host_if, "up", "multicast", "on"],
        ["ip", "netns", "exec", ns, "ip", "addr", "add", "10.213.0.2/24", "dev", ns_if],
        ["ip", "netns", "exec", ns, "ip", "link", "set", ns_if, "up", "multicast", "on"],
        ["ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up"],
        ["ip", "netns", "exec", ns, "ip", "route", "add", "224.0.0.0/4", "dev", ns_if],
    ]
    try:
        for c in cmds:
            subprocess.run(c, check=True, capture_output=True)
        # the veth works: the namespace reaches the host's address
        ping = subprocess.run(["ip", "netns", "exec", ns, "ping", "-c", "1", "-W", "2",
                               "10.213.0.1"], capture_output=True)  # fmt: skip
        if shutil.which("ping") and ping.returncode != 0:
            pytest.fail(f"veth pair not working: {ping.stderr!r}")
        yield ns
    finally:
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        subprocess.run(["ip", "link", "del", host_if], capture_output=True)


def test_another_domain_hears_nothing_the_same_domain_does():
    domain, other = 77, 78
    pub = _start(PUB, dds.node_environment(domain_id=domain), LISTEN_S + 4)
    same = _start(SUB, dds.node_environment(domain_id=domain), LISTEN_S)
    elsewhere = _start(SUB, dds.node_environment(domain_id=other), LISTEN_S)
    try:
        assert _received(same) > 5, "the control: the same domain hears the publisher"
        assert _received(elsewhere) == 0, "another domain heard the graph"
    finally:
        pub.kill()
        pub.wait()


def test_another_network_interface_hears_nothing(netns):
    outsider_env = {}
    for domain, host_range in ((79, "SUBNET"), (80, "LOCALHOST")):
        pub = _start(PUB, dds.node_environment(domain_id=domain, discovery_range=host_range),
                     LISTEN_S + 4)  # fmt: skip
        # the outsider searches its whole subnet (the most it can do without the host's help)
        outsider_env = dds.node_environment(domain_id=domain, discovery_range="SUBNET")
        outsider = _start(SUB, outsider_env, LISTEN_S, prefix=("ip", "netns", "exec", netns))
        local = _start(SUB, dds.node_environment(domain_id=domain), LISTEN_S)
        try:
            heard, local_heard = _received(outsider), _received(local)
        finally:
            pub.kill()
            pub.wait()
        assert local_heard > 5, "the control: a local participant hears the publisher"
        if host_range == "SUBNET":  # the control: the veth carries DDS when the host allows it
            assert heard > 5, "the namespace cannot reach the host at all: the test proves nothing"
        else:  # the default: localhost-only discovery
            assert heard == 0, "a participant on another interface heard the graph"
