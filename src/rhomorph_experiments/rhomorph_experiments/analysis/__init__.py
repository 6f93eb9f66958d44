"""Pure analyses of recorded bags (no rclpy): the paper's Section V experiments and cable figure."""
