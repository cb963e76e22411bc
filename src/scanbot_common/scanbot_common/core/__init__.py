"""Pure helpers shared by every package: no rclpy, no ``*_msgs`` imports (checked by a test)."""
