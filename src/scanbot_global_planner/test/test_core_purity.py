"""The pure core of scanbot_global_planner must not import rclpy or any *_msgs package."""

from scanbot_common.testing import assert_core_is_pure


def test_core_imports_no_ros():
    assert_core_is_pure("scanbot_global_planner.core")
