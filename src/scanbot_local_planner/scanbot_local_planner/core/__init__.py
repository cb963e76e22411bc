"""Pure algorithms of scanbot_local_planner: no rclpy, no ``*_msgs`` imports (checked by a test)."""
