"""Trial events on ``/ilc/trial_events``: the core's event types as ``std_msgs/String``.

The types and their JSON are :mod:`ilc_ros.core.protocol.events` (re-exported here, so a node
names ``protocol.Start``); this module only builds and reads the ROS message.
"""

from __future__ import annotations

from typing import Any

from ilc_ros.core.protocol.events import (
    Abort,
    End,
    Event,
    Fault,
    Invalid,
    Learned,
    PlantDone,
    Prepare,
    Ready,
    Recorded,
    Shutdown,
    Start,
    Started,
    decode,
    encode,
    event_from_dict,
)

__all__ = [
    "Event", "Prepare", "Ready", "Start", "Started", "PlantDone", "End", "Learned", "Fault",
    "Recorded", "Abort", "Shutdown", "Invalid", "parse_event", "event_from_dict", "to_msg",
]


def to_msg(event: Event) -> Any:
    """``event`` as a ``std_msgs/String``."""
    from std_msgs.msg import String  # imported here: the core's tests run without ROS

    return String(data=encode(event))


def parse_event(msg: Any) -> Event:
    """The event of a ``std_msgs/String`` (anything with ``data``); :class:`Invalid` if none."""
    return decode(getattr(msg, "data", ""))
