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
