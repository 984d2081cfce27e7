"""The trial protocol's timing constants and attempt counts, one definition each.

The sequencer (effort and simulated arms) and the JointTrajectoryController trial follow
the same rules, so they read them here.
"""

from __future__ import annotations

__all__ = ["RESEND", "RECORD_TIMEOUT", "HOMING_ATTEMPTS"]

#: [s] between repeats of an unanswered prepare, start or end (events are volatile: a
#: subscriber that joined late, or a message lost, is covered by the repeat)
RESEND = 1.0
#: [s] for the recorder to close a trial's bag (it waits 10 s at most itself)
RECORD_TIMEOUT = 30.0
#: homing moves to a trial's first pose before the run stops
HOMING_ATTEMPTS = 3
