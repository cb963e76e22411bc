"""Fuzzing the running local policy over DDS (issue #17, item 1): malformed messages on every
input topic; each is refused and counted (``rejected_inputs`` in /diagnostics), what the node
holds is unchanged, and it still answers its select service (``make fuzz``: 1,000 per topic)."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2

from scanbot_common import qos
from scanbot_common.fuzzing import (
    Harness,
    attributes_state,
    bad_clouds,
    bad_goals,
    bad_grids,
    bad_odometry,
    fuzz_topic,
)
from scanbot_local_planner.local_policy_node import LocalPolicyNode


def test_local_policy_survives_malformed_input_on_every_topic(rclpy_context):
    h = Harness(rclpy_context, LocalPolicyNode(context=rclpy_context))
    node = h.node
    try:

        def rejects():
            return {"rejected": node.rejected}

        def state():
            o = node.objects
            return attributes_state(node, "grid", "pose", "roi") + (
                np.asarray(o.centres_m).tobytes(), np.asarray(o.instance).tobytes())  # fmt: skip

        topics = {
            "/scanbot/occupancy": (OccupancyGrid, qos.LATCHED, bad_grids()),
            "/scanbot/object_map": (PointCloud2, qos.LATCHED, bad_clouds()),
            "/scanbot/pose": (Odometry, qos.COMMAND, bad_odometry("map")),
            "/scanbot/roi_goal": (PoseStamped, qos.COMMAND, bad_goals()),
        }
        for topic, (kind, profile, strategy) in topics.items():
            pub = h.driver.create_publisher(kind, topic, profile)
            fuzz_topic(h, pub, topic, strategy, state, rejects)
        assert h.answers("/local_policy/select")
    finally:
        h.close()
