"""Fuzzing the running global policy over DDS (issue #17, item 1): malformed messages on every
input topic; each is refused and counted (``rejected_inputs`` in /diagnostics), what the node
holds is unchanged, and it still answers its select service (``make fuzz``: 1,000 per topic)."""

from __future__ import annotations

import json

import pytest
from nav_msgs.msg import OccupancyGrid, Odometry
from std_msgs.msg import String, UInt8MultiArray

from scanbot_common import qos
from scanbot_common.fuzzing import (
    BAD_RESULTS,
    Harness,
    attributes_state,
    bad_grids,
    bad_multiarrays,
    bad_odometry,
    fuzz_topic,
)
from scanbot_global_planner.global_policy_node import GlobalPolicyNode


@pytest.fixture
def glob(rclpy_context):
    h = Harness(rclpy_context, GlobalPolicyNode(context=rclpy_context))
    yield h
    h.close()


def test_global_policy_survives_malformed_input_on_every_topic(glob):
    node = glob.node

    def rejects():
        return {"rejected": node.rejected}

    def state():
        return attributes_state(node, "grid", "quality", "channel_names", "pose", "failed")

    topics = {
        "/scanbot/occupancy": (OccupancyGrid, qos.LATCHED, bad_grids()),
        "/scanbot/quality_map": (UInt8MultiArray, qos.LATCHED, bad_multiarrays()),
        "/scanbot/pose": (Odometry, qos.COMMAND, bad_odometry("map")),
        "/scanbot/navigation_result": (
            String,
            qos.COMMAND,
            BAD_RESULTS.map(lambda t: String(data=t)),
        ),  # fmt: skip
    }
    for topic, (kind, profile, strategy) in topics.items():
        pub = glob.driver.create_publisher(kind, topic, profile)
        fuzz_topic(glob, pub, topic, strategy, state, rejects)
    assert glob.answers("/global_policy/select")
    # a good failed-ROI result is still taken
    pub = glob.driver.create_publisher(String, "/scanbot/navigation_result", qos.COMMAND)
    ok = json.dumps({"source": "roi", "status": "unreachable", "goal_xy": [1.0, 2.0]})
    assert glob.deliver(pub, String(data=ok), "/scanbot/navigation_result")
    assert node.failed[-1] == (1.0, 2.0)


@pytest.mark.parametrize("text", ["null", "[1, 2]", "3", '"roi"', "{",
                                  '{"source": "roi", "status": "aborted"}',
                                  '{"source": "roi", "status": "aborted", "goal_xy": [NaN, 1]}',
                                  '{"source": "roi", "status": "aborted", "goal_xy": [true, 1]}'])  # fmt: skip
def test_a_result_that_is_no_usable_result_is_refused_not_a_crash(text):
    """'null' on /scanbot/navigation_result used to raise AttributeError out of the callback
    and kill the global policy node (found by the fuzzer above)."""
    from scanbot_global_planner.global_policy_node import parse_failed_roi

    with pytest.raises(ValueError):
        parse_failed_roi(text)


def test_usable_results_parse():
    from scanbot_global_planner.global_policy_node import parse_failed_roi

    assert parse_failed_roi('{"source": "roi", "status": "unreachable", "goal_xy": [1, 2.5]}') == (
        1.0, 2.5)  # fmt: skip
    assert parse_failed_roi('{"source": "roi", "status": "succeeded"}') is None
    assert parse_failed_roi('{"source": "nbv", "status": "aborted"}') is None
