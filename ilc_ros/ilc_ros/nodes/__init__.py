"""rclpy nodes: one class per file; they turn messages into arrays and call the core."""
