"""``trajectory_msgs/JointTrajectory`` <-> :class:`~ilc_ros.core.protocol.jtc_plan.Points`,
and the message's YAML form (what ``ros2 topic pub TOPIC TYPE YAML`` accepts).

The YAML conversion walks the message's own field list (``get_fields_and_field_types``),
as ``rosidl_runtime_py``'s ``message_to_yaml`` and ``set_message_fields`` do; that package
is not among the PyPI wheels, so this is its equivalent for plain messages.
"""

from __future__ import annotations

import array
from typing import Any

import numpy as np
import yaml
from builtin_interfaces.msg import Duration, Time
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.protocol.jtc_plan import Points

__all__ = ["points_msg", "points_from_msg", "msg_to_fields", "fields_to_msg", "to_yaml",
           "from_yaml"]

NS = 1_000_000_000


def _buf(x: np.ndarray) -> array.array[float]:
    return array.array("d", np.ascontiguousarray(x, dtype=np.float64).tobytes())


def points_msg(p: Points, joints: list[str]) -> JointTrajectory:
    """The message for ``p``; every value finite (a NaN is never published)."""
    for name, arr in (("q", p.q), ("qd", p.qd), ("qdd", p.qdd), ("effort", p.effort)):
        if arr is not None and not np.all(np.isfinite(arr)):
            raise IlcValueError(f"{p.kind} trajectory: non-finite {name}")
    msg = JointTrajectory()
    msg.header.stamp = Time(sec=p.start_ns // NS, nanosec=p.start_ns % NS)
    msg.joint_names = list(joints)
    pts = []
    for i, t in enumerate(p.t_ns.tolist()):
        pt = JointTrajectoryPoint()
        pt.positions = _buf(p.q[i])
        if p.qd is not None:
            pt.velocities = _buf(p.qd[i])
        if p.qdd is not None:
            pt.accelerations = _buf(p.qdd[i])
        if p.effort is not None:
            pt.effort = _buf(p.effort[i])
        pt.time_from_start = Duration(sec=t // NS, nanosec=t % NS)
        pts.append(pt)
    msg.points = pts
    return msg


def points_from_msg(msg: Any, joints: list[str]) -> Points:
    """Arrays of a JointTrajectory (rclpy's or a bag reader's), columns in ``joints`` order.

    Raises
    ------
    IlcValueError
        A joint missing, a field of the wrong length, times not increasing.
    """
    names = [str(j) for j in msg.joint_names]
    try:
        cols = [names.index(j) for j in joints]
    except ValueError:
        raise IlcValueError(f"trajectory joints {names}, expected {joints}") from None
    n = len(names)
    t = np.array([int(p.time_from_start.sec) * NS + int(p.time_from_start.nanosec)
                  for p in msg.points], dtype=np.int64)
    if len(t) == 0 or np.any(np.diff(t) <= 0):
        raise IlcValueError("trajectory: no points, or times not strictly increasing")

    def field(attr: str) -> np.ndarray | None:
        rows = [getattr(p, attr) for p in msg.points]
        lens = {len(r) for r in rows}
        if lens == {0}:
            return None
        if lens != {n}:
            raise IlcValueError(f"trajectory: a point's {attr} is not {n} long")
        return np.array(rows, dtype=np.float64)[:, cols]

    q = field("positions")
    if q is None:
        raise IlcValueError("trajectory: no positions")
    start = int(msg.header.stamp.sec) * NS + int(msg.header.stamp.nanosec)
    return Points(start, t, q, field("velocities"), field("accelerations"), field("effort"),
                  "received")


def msg_to_fields(msg: Any) -> Any:
    """A message as plain dicts, lists and numbers, field by field."""
    if not hasattr(msg, "get_fields_and_field_types"):
        if isinstance(msg, (list, tuple, array.array, np.ndarray)):
            return [msg_to_fields(x) for x in msg]
        return msg.item() if isinstance(msg, np.generic) else msg
    return {f: msg_to_fields(getattr(msg, f)) for f in msg.get_fields_and_field_types()}


def fields_to_msg(msg: Any, values: dict[str, Any]) -> Any:
    """Set ``msg``'s fields from ``values`` (nested), as ``set_message_fields`` does.

    Raises
    ------
    IlcValueError
        An unknown field name.
    """
    types = msg.get_fields_and_field_types()
    for name, value in values.items():
        if name not in types:
            raise IlcValueError(f"{type(msg).__name__} has no field {name!r}")
        current = getattr(msg, name)
        if hasattr(current, "get_fields_and_field_types"):
            fields_to_msg(current, value)
        elif types[name].startswith("sequence<") and "/" in types[name]:
            elem = _element_type(msg, name)  # a sequence of messages: build each element
            setattr(msg, name, [fields_to_msg(elem(), v) for v in value])
        elif isinstance(current, array.array):
            setattr(msg, name, array.array(current.typecode, [float(x) for x in value]))
        else:
            setattr(msg, name, type(current)(value) if current is not None else value)
    return msg


def _element_type(msg: Any, name: str) -> Any:
    """The message class of a sequence field's elements (``pkg/Type`` in its type string)."""
    import importlib

    ty = msg.get_fields_and_field_types()[name]
    inner = ty[len("sequence<"):-1]
    pkg, typ = inner.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), typ)


def to_yaml(msg: Any) -> str:
    """The message's YAML form, as ``ros2 topic pub`` takes it (flow style per point)."""
    return yaml.safe_dump(msg_to_fields(msg), sort_keys=False, default_flow_style=None,
                          width=100000)


def from_yaml(text: str) -> JointTrajectory:
    """A JointTrajectory from its YAML form (the inverse of :func:`to_yaml`)."""
    data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise IlcValueError("trajectory YAML: expected a mapping of fields")
    out: JointTrajectory = fields_to_msg(JointTrajectory(), data)
    return out
