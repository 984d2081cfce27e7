"""ilc_ros: iterative learning control for robot arms on ROS 2 Jazzy."""

__version__ = "0.1.0"
