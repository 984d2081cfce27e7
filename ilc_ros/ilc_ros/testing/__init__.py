"""Stand-in arms, a message fuzzer and a CPU cap for tests and benchmarks, like numpy.testing.

Shipped with the package so that users can test their own setup against them, and run
as modules (``python -m ilc_ros.testing.standin_hardware --help``):

- ``standin_hardware``: a ros2_control OpenManipulator-X on the two hardware topics, with
  its own plant (:data:`~ilc_ros.testing.standin_hardware.VARIANTS`), hard stops and a
  record of what the arm went through (its stops: ``hard_stops``);
- ``standin_jtc``: a JointTrajectoryController-like arm (position servos, the bus), and
  :class:`~ilc_ros.testing.standin_jtc.JtcArm` without ROS;
- ``fuzzer``: malformed ``/joint_states`` and ``/effort_controller/commands`` during a
  trial, and a check that what the graph publishes stays finite;
- ``cpucap``: a process tree under a cgroup CPU cap, or stalled (SIGSTOP/SIGCONT);
- ``synth``: synthetic, realistic trial bags (no ROS node started);
- ``machine``: the offline core's speed here, the control of timing figures.

Nothing else in the package imports this room; only tests and benchmarks do.
"""
