"""Pure algorithms of scanbot_global_planner: no rclpy, no ``*_msgs`` imports (checked by a test)."""
