"""Messages <-> arrays for the ROS side of ilc_ros."""
