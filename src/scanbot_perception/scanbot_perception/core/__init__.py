"""Pure algorithms of scanbot_perception: no rclpy, no ``*_msgs`` imports (checked by a test)."""
