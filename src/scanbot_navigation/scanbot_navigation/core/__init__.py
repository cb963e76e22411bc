"""Pure algorithms of scanbot_navigation: no rclpy, no ``*_msgs`` imports (checked by a test)."""
