"""The trial protocol's rules: events, actions, the time grid, the sequencer, homing and the
JointTrajectoryController trial, with no transport."""
