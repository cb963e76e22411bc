"""Pure algorithms of scanbot_bringup: no rclpy, no ``*_msgs`` imports (checked by a test)."""
