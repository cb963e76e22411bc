"""Fuzzing the running navigator over DDS (issue #17, item 1): malformed occupancy grids,
odometry, map→odom transforms, SLAM poses and ROI / NBV goals on every input topic; each is
refused and counted (/diagnostics ``rejected.*``), the costmap, pose and goal are what they
were, and the node still drives to a good goal afterwards (``make fuzz``: 1,000 per topic)."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.parameter import Parameter
from tf2_msgs.msg import TFMessage

from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.grid import GridMap
from scanbot_common.core.transforms import se2_to_matrix
from scanbot_common.fuzzing import (
    Harness,
    bad_goals,
    bad_grids,
    bad_odometry,
    fuzz_topic,
)
from scanbot_navigation.navigator_node import NavigatorNode


@pytest.fixture
def nav(rclpy_context):
    node = NavigatorNode(context=rclpy_context, parameter_overrides=[
        Parameter("recovery.map_wait_s", value=0.0),
        Parameter("node.pose_source", value="odometry_tf"),  # /odom and /tf: the most inputs
    ])  # fmt: skip
    h = Harness(rclpy_context, node)
    yield h
    h.close()


def _bad_tf(odom_msg):
    """A map→odom edge carrying the malformed odometry's pose and stamp."""
    from geometry_msgs.msg import TransformStamped

    e = TransformStamped()
    e.header.frame_id, e.child_frame_id = "map", "odom"
    e.header.stamp = odom_msg.header.stamp
    p, q = odom_msg.pose.pose.position, odom_msg.pose.pose.orientation
    e.transform.translation.x, e.transform.translation.y = p.x, p.y
    e.transform.translation.z = p.z
    e.transform.rotation = q
    return TFMessage(transforms=[e])


def _drives_a_goal(nav, goal_pub, tf_pub, odom_pub, cmds, first_stamp: int) -> None:
    """A good NBV goal is taken and, with a fresh map→odom and odometry (stamps from
    ``first_stamp`` s on), driven to."""
    goal = cv.transform_to_pose_stamped(se2_to_matrix(3.0, 1.0, 0.0), "map")
    assert nav.deliver(goal_pub, goal, "/scanbot/nbv_goal")
    assert nav.node.nav.goal is not None
    # a fresh map→odom (an earlier one may be older than map_odom_timeout_s by now)
    assert nav.deliver(tf_pub, cv.tf_message(cv.transform_to_tf(np.eye(4), "map", "odom")),
                       "/tf")  # fmt: skip
    for k in range(10):
        odom = cv.transform_to_odometry(se2_to_matrix(1.0, 1.0, 0.0), "odom", "base_link",
                                        first_stamp + k)  # fmt: skip
        assert nav.deliver(odom_pub, odom, "/odom")
        nav.settle(0.05)
    assert any(c.linear.x > 0 or abs(c.angular.z) > 0 for c in cmds), "it drives"


def test_navigator_survives_malformed_input_on_every_topic(nav):
    node = nav.node
    grid_pub = nav.driver.create_publisher(OccupancyGrid, "/scanbot/occupancy", qos.LATCHED)
    odom_pub = nav.driver.create_publisher(Odometry, "/odom", qos.COMMAND)
    tf_pub = nav.driver.create_publisher(TFMessage, "/tf", qos.TF)
    goal_pubs = {t: nav.driver.create_publisher(PoseStamped, t, qos.COMMAND)
                 for t in ("/scanbot/roi_goal", "/scanbot/nbv_goal")}  # fmt: skip
    cmds = []
    nav.driver.create_subscription(Twist, "/cmd_vel", cmds.append, qos.COMMAND)
    # a good map and pose first
    for pub in (grid_pub, odom_pub, tf_pub, *goal_pubs.values()):
        nav.wait_matched(pub)
    grid = GridMap(np.zeros((80, 80), np.int8), 0.05, (0.0, 0.0))
    assert nav.deliver(grid_pub, cv.grid_to_occupancy(grid), "/scanbot/occupancy")
    assert nav.deliver(tf_pub, cv.tf_message(cv.transform_to_tf(np.eye(4), "map", "odom")),
                       "/tf")  # fmt: skip
    odom = cv.transform_to_odometry(se2_to_matrix(1.0, 1.0, 0.0), "odom", "base_link", 1)
    assert nav.deliver(odom_pub, odom, "/odom")
    assert node._pose is not None

    def rejects():
        return node.rejects.counts

    def state():
        cm = node.nav.costmap
        return (None if cm is None else cm.grid.data.tobytes(), node._pose,
                None if node._T_map_odom is None else node._T_map_odom.tobytes(),
                node.nav.goal)  # fmt: skip

    fuzz_topic(nav, grid_pub, "/scanbot/occupancy", bad_grids(), state, rejects)
    fuzz_topic(nav, odom_pub, "/odom", bad_odometry("odom"), state, rejects)
    fuzz_topic(nav, tf_pub, "/tf", bad_odometry("map").map(_bad_tf), state, rejects)
    for topic, pub in goal_pubs.items():
        fuzz_topic(nav, pub, topic, bad_goals(), state, rejects)
    # still working: a good goal is taken and driven to
    _drives_a_goal(nav, goal_pubs["/scanbot/nbv_goal"], tf_pub, odom_pub, cmds, first_stamp=2)


def test_navigator_survives_arbitrary_lifecycle_requests_and_still_drives(nav):
    """Any transition id and label on ``~/change_state`` (a lifecycle manager's, a typo's):
    answered, the node in a primary state; active again, it still takes and drives a goal."""
    from scanbot_common.fuzzing import EXAMPLES, fuzz_lifecycle

    assert fuzz_lifecycle(nav, "navigator") >= min(EXAMPLES, 25)
    grid_pub = nav.driver.create_publisher(OccupancyGrid, "/scanbot/occupancy", qos.LATCHED)
    odom_pub = nav.driver.create_publisher(Odometry, "/odom", qos.COMMAND)
    tf_pub = nav.driver.create_publisher(TFMessage, "/tf", qos.TF)
    goal_pub = nav.driver.create_publisher(PoseStamped, "/scanbot/nbv_goal", qos.COMMAND)
    cmds = []
    nav.driver.create_subscription(Twist, "/cmd_vel", cmds.append, qos.COMMAND)
    for pub in (grid_pub, odom_pub, tf_pub, goal_pub):
        nav.wait_matched(pub)
    grid = GridMap(np.zeros((80, 80), np.int8), 0.05, (0.0, 0.0))
    assert nav.deliver(grid_pub, cv.grid_to_occupancy(grid), "/scanbot/occupancy")
    _drives_a_goal(nav, goal_pub, tf_pub, odom_pub, cmds, first_stamp=1)
