"""JumpAwareTime with real rclpy and a /clock publisher: jumps of the clock are not elapsed
time, ordinary steps are; on_jump hears each jump with its size."""

import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from scanbot_common.conversions import ns_to_time
from scanbot_common.node_utils import JumpAwareTime

SEC = 1_000_000_000


def test_jumps_of_the_clock_are_not_elapsed_time(rclpy_context):
    node = rclpy.create_node("timed", context=rclpy_context,
                             parameter_overrides=[Parameter("use_sim_time", value=True)])  # fmt: skip
    src = rclpy.create_node("clock_source", context=rclpy_context)
    pub = src.create_publisher(Clock, "/clock", 10)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(src)
    heard = []
    t = JumpAwareTime(node, threshold_s=2.0, on_jump=heard.append)

    def tick(ns):
        pub.publish(Clock(clock=ns_to_time(ns)))
        end = time.monotonic() + 5.0
        while node.get_clock().now().nanoseconds != ns and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
        assert node.get_clock().now().nanoseconds == ns

    try:
        tick(10 * SEC)
        start = t.now_ns()
        for k in range(1, 11):  # 1 s in 0.1 s steps: elapsed
            tick(10 * SEC + k * SEC // 10)
        assert t.now_ns() - start == SEC and heard == []
        tick(41 * SEC)  # 30 s ahead: not elapsed
        assert t.now_ns() - start == SEC and heard == [30 * SEC]
        tick(41 * SEC + SEC // 2)
        assert t.now_ns() - start == SEC + SEC // 2
        tick(20 * SEC)  # back by 21.5 s: not elapsed either (and time does not go back)
        assert t.now_ns() - start == SEC + SEC // 2 and heard[-1] == -21 * SEC - SEC // 2
        tick(21 * SEC)
        assert t.now_ns() - start == 2 * SEC + SEC // 2 and t.jumps == 2
    finally:
        ex.shutdown()
        node.destroy_node()
        src.destroy_node()
