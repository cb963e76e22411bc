"""Pure algorithms of scanbot_sim_bridge: no rclpy, no ``*_msgs`` imports (checked by a test)."""
