"""Shared fixtures: a private ROS domain per test (see scanbot_common.testing)."""

from scanbot_common.testing import rclpy_context, ros_domain  # noqa: F401
