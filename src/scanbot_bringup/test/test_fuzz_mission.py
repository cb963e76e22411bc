"""Fuzzing the running mission node over DDS (issue #17, item 1): malformed pose, occupancy and
navigation results are refused and counted (``rejected_inputs``), what the node holds is
unchanged; and the navigation-result parser as a property test. Before the parser, any JSON
that was not an object (``[1]``, ``5``) was appended to the results and crashed the mission's
``wait_result`` with an AttributeError."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from nav_msgs.msg import OccupancyGrid, Odometry
from std_msgs.msg import String

from scanbot_bringup.core.mission import NAV_STATUSES, parse_navigation_result
from scanbot_bringup.mission_node import MissionNode
from scanbot_common import qos
from scanbot_common.fuzzing import (
    FUZZ,
    Harness,
    attributes_state,
    bad_grids,
    bad_odometry,
    fuzz_topic,
)

JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=8), c, max_size=3),
    max_leaves=8,
)


@st.composite
def bad_results(draw):
    """Navigation results the mission must refuse: not JSON, not an object, or a field of the
    wrong type or value."""
    kind = draw(st.sampled_from(["text", "json", "field"]))
    if kind == "text":
        text = draw(st.text(max_size=40))
        try:
            json.loads(text)
            text = "{" + text  # by chance JSON: break it
        except ValueError:
            pass
        return String(data=text)
    if kind == "json":
        v = draw(JSON.filter(lambda v: not isinstance(v, dict)))
        return String(data=json.dumps(v))
    d = {"source": "roi", "status": "succeeded", "reason": "", "goal_xy": [1.0, 2.0]}
    key = draw(st.sampled_from(sorted(d)))
    bad = {"source": st.integers() | st.none(),
           "status": st.text(max_size=8).filter(lambda s: s not in NAV_STATUSES),
           "reason": st.integers() | st.lists(st.integers(), max_size=2),
           "goal_xy": st.sampled_from([[1.0], [1.0, 2.0, 3.0], ["a", 1.0], [True, 1.0], "xy",
                                       [1e400, 0.0]])}  # fmt: skip
    d[key] = draw(bad[key])
    return String(data=json.dumps(d))


@given(bad_results())
@FUZZ
def test_parser_refuses_every_malformed_result(msg):
    with pytest.raises(ValueError, match="navigation result"):
        parse_navigation_result(msg.data)


@given(st.sampled_from(["roi", "nbv"]), st.sampled_from(NAV_STATUSES),
       st.floats(-1e6, 1e6), st.floats(-1e6, 1e6))  # fmt: skip
@FUZZ
def test_parser_keeps_every_valid_result(source, status, x, y):
    d = {"goal_id": 3, "source": source, "status": status, "reason": "r", "goal_xy": [x, y],
         "distance_m": 1.5}  # fmt: skip
    assert parse_navigation_result(json.dumps(d)) == d
    assert math.isfinite(parse_navigation_result(json.dumps(d))["goal_xy"][0])


def test_mission_survives_malformed_input_on_every_topic(rclpy_context):
    h = Harness(rclpy_context, MissionNode(context=rclpy_context))
    node = h.node
    try:

        def rejects():
            return {"rejected": node.rejected}

        def state():
            return attributes_state(node, "pose", "explored_m2", "distance_m") + (
                json.dumps(node.results),)  # fmt: skip

        topics = {
            "/scanbot/pose": (Odometry, qos.COMMAND, bad_odometry("map")),
            "/scanbot/occupancy": (OccupancyGrid, qos.LATCHED, bad_grids()),
            "/scanbot/navigation_result": (String, qos.COMMAND, bad_results()),
        }
        for topic, (kind, profile, strategy) in topics.items():
            pub = h.driver.create_publisher(kind, topic, profile)
            fuzz_topic(h, pub, topic, strategy, state, rejects)
        assert node.state()["rejected_inputs"] == node.rejected > 0
    finally:
        h.close()
