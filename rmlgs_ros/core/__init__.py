"""The pure core of RMLGS: classifier system, world, reinforcement program (no rclpy)."""
