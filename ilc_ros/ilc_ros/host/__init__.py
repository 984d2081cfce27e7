"""The operating system's side: real-time scheduling, deadline sleeps and CPU quotas (no ROS)."""
