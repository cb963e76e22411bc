"""System tests: fixtures for private ROS domains come from scanbot_common.testing."""

from scanbot_common.testing import rclpy_context, ros_domain  # noqa: F401
