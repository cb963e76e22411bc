"""The lifecycle client over DDS: a managed node's state asked and changed from another node.

CI once timed out waiting 10 s for ``/slam_fusion/get_state`` while colcon tested packages in
parallel: each call made a new client, and each new client waited for DDS discovery anew. The
client is now made once per (asking node, service) and reused."""

import pytest
from rclpy.executors import SingleThreadedExecutor

from scanbot_common.lifecycle_client import lifecycle_state, lifecycle_transition
from scanbot_common.node_utils import ManagedNode


class _Managed(ManagedNode):
    def __init__(self, context):
        super().__init__("managed_under_test", context=context)
        self.start_lifecycle()


def test_calls_reuse_one_client_per_service_and_change_the_state(rclpy_context):
    import rclpy

    node = _Managed(rclpy_context)
    asker = rclpy.create_node("asker", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(asker)

    def spin_until(cond, timeout):
        import time

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
            if cond():
                return True
        return False

    try:
        n_clients = len(list(asker.clients))
        assert lifecycle_state(asker, "managed_under_test", spin_until) == "active"
        assert lifecycle_state(asker, "managed_under_test", spin_until) == "active"
        assert lifecycle_transition(asker, "managed_under_test", "deactivate", spin_until)
        assert lifecycle_state(asker, "managed_under_test", spin_until) == "inactive"
        assert not node.active
        # one get_state and one change_state client, however many calls
        assert len(list(asker.clients)) == n_clients + 2
        assert not lifecycle_transition(asker, "managed_under_test", "deactivate", spin_until)
        with pytest.raises(ValueError, match="transition"):
            lifecycle_transition(asker, "managed_under_test", "pause", spin_until)
        with pytest.raises(TimeoutError, match="/nobody/get_state"):
            lifecycle_state(asker, "nobody", spin_until, timeout=0.5)
    finally:
        ex.shutdown()
        asker.destroy_node()
        node.destroy_node()


class _LossyLifecycle:
    """A fake managed node's get_state / change_state whose first answers come too late (as
    a reply lost to an unmatched DDS reader): each callback sleeps ``delay_s`` on its first
    request. change_state applies the transition at once and answers late."""

    def __init__(self, context, delay_s: float):
        import rclpy
        from lifecycle_msgs.srv import ChangeState, GetState
        from rclpy.callback_groups import ReentrantCallbackGroup
        from rclpy.executors import MultiThreadedExecutor

        self.node = rclpy.create_node("lossy", context=context)
        self.state, self.delay_s = "active", delay_s
        self.requests = {"get": 0, "change": 0}
        self.busy = 0  # callbacks still sleeping (close waits for them)
        group = ReentrantCallbackGroup()
        self.node.create_service(GetState, "/lossy/get_state", self._get, callback_group=group)
        self.node.create_service(ChangeState, "/lossy/change_state", self._change,
                                 callback_group=group)  # fmt: skip
        self.ex = MultiThreadedExecutor(num_threads=4, context=context)
        self.ex.add_node(self.node)
        import threading

        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()

    def _get(self, req, res):
        import time

        self.requests["get"] += 1
        if self.requests["get"] == 1:
            self.busy += 1
            time.sleep(self.delay_s)
            self.busy -= 1
        res.current_state.label = self.state
        return res

    def _change(self, req, res):
        import time

        self.requests["change"] += 1
        self.state = "inactive"  # (a deactivate)
        if self.requests["change"] == 1:
            self.busy += 1
            time.sleep(self.delay_s)
            self.busy -= 1
        res.success = True
        return res

    def close(self):
        import time

        end = time.monotonic() + 10
        while self.busy and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.2)  # (the late answers sent)
        self.ex.shutdown()
        self.thread.join(5)
        self.node.destroy_node()


def test_an_unanswered_request_is_sent_again_and_a_transition_is_not_repeated(rclpy_context,
                                                                              monkeypatch):  # fmt: skip
    import time

    import rclpy

    from scanbot_common import lifecycle_client
    from scanbot_common.testing import spinner

    monkeypatch.setattr(lifecycle_client, "RESEND_S", 0.5)
    monkeypatch.setattr(lifecycle_client, "TRANSITION_WAIT_S", 0.5)
    lossy = _LossyLifecycle(rclpy_context, delay_s=3.0)
    asker = rclpy.create_node("asker", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(asker)
    spin_until = spinner(ex)
    try:
        t0 = time.monotonic()
        assert lifecycle_state(asker, "lossy", spin_until) == "active"
        assert time.monotonic() - t0 < 2.5  # the resent request's answer, not the late one
        assert lossy.requests["get"] >= 2
        # change_state's answer is late: the state is asked; it changed, so no second request
        assert lifecycle_transition(asker, "lossy", "deactivate", spin_until)
        assert lossy.requests["change"] == 1 and lossy.state == "inactive"
    finally:
        ex.shutdown()
        asker.destroy_node()
        lossy.close()


class _Refusing(ManagedNode):
    def __init__(self, context):
        super().__init__("refusing_under_test", context=context)
        raise ValueError("a refused parameter")


def test_destroyed_managed_nodes_leave_the_graph(ros_domain):
    """rclpy's LifecycleNode kept its state machine — and with it the rcl node and the DDS
    participant — alive after destroy_node(): a later context on the domain saw the stale
    lifecycle services, and rmw_fastrtps reported the live node's get_state not ready (the
    perception node test failed about once in seven runs). Also a node whose constructor
    raised stayed until garbage-collected."""
    import time

    import rclpy
    from rclpy.context import Context

    first = Context()
    rclpy.init(context=first, domain_id=ros_domain)
    node = _Managed(first)
    with pytest.raises(ValueError, match="refused"):
        _Refusing(first)
    node.destroy_node()
    node.destroy_node()  # idempotent
    first.try_shutdown()

    second = Context()
    rclpy.init(context=second, domain_id=ros_domain)
    try:
        probe = rclpy.create_node("probe", context=second)
        ex = SingleThreadedExecutor(context=second)
        ex.add_node(probe)
        deadline = time.monotonic() + 3.0  # discovery of a live participant takes < 1 s here
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
        names = {n for n, _ in probe.get_node_names_and_namespaces()}
        assert "probe" in names
        assert not names & {"managed_under_test", "refusing_under_test"}, names
        ex.shutdown()
        probe.destroy_node()
    finally:
        second.try_shutdown()
