"""Trial events on ``/ilc/events`` (see :mod:`ilc_ros.topics`) as std_msgs/String JSON."""

from __future__ import annotations

import json
from typing import Any

from std_msgs.msg import String

__all__ = ["event_msg", "parse_event"]


def event_msg(event: str, trial: int, **fields: Any) -> String:
    """A trial event (see :mod:`ilc_ros.topics`) as std_msgs/String JSON."""
    return String(data=json.dumps({"event": event, "trial": trial, **fields}))


def parse_event(msg: String) -> dict[str, Any]:
    """The event dict of a std_msgs/String; ``{"event": "invalid"}`` if it is not one."""
    try:
        ev = json.loads(msg.data)
    except (ValueError, TypeError):
        return {"event": "invalid", "trial": -1}
    if not isinstance(ev, dict) or "event" not in ev:
        return {"event": "invalid", "trial": -1}
    ev.setdefault("trial", -1)
    return ev
