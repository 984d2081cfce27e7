"""ilc_ros: iterative learning control for robot arms on ROS 2 Jazzy."""

import os as _os

# One BLAS thread, set before numpy loads: the arm's matrices are a few rows wide, so a
# BLAS pool only adds threads, and in real time they did harm. A helper process started
# by a SCHED_FIFO node (the bag writer) created its pool while still under that policy,
# and those threads then competed as equals with the real-time loop: the plant woke up
# to 0.5 ms late (p90) at 1 kHz.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
