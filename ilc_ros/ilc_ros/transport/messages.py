"""ROS messages <-> arrays: stamps, the reference, memories. No control math here.

Numeric sequences are moved as ``array.array('d')`` buffers, which rclpy stores without
a per-element copy. The readers only use the messages' fields, so they read rclpy
messages and a bag's deserialised ones (``recording.reader``) alike.
"""

from __future__ import annotations

import array
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration, Time
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.control.joints import JointMap
from ilc_ros.core.errors import IlcShapeError, IlcValueError
from ilc_ros.core.trajectory import Knots, ReferenceTable
from ilc_ros.transport.cdr import NS, RawJointState

__all__ = [
    "stamp_ns", "ns_time", "raw_joint_state", "reference_msg", "reference_from_msg",
    "reference_table", "feedforward_msg", "feedforward_from_msg",
]


def stamp_ns(t: Any) -> int:
    """``builtin_interfaces/Time`` (or ``Duration``) as integer nanoseconds."""
    return int(t.sec) * NS + int(t.nanosec)


def ns_time(ns: int) -> Time:
    """Integer nanoseconds as ``builtin_interfaces/Time``."""
    return Time(sec=ns // NS, nanosec=ns % NS)


def raw_joint_state(msg: Any) -> RawJointState:
    """A deserialised ``sensor_msgs/JointState``'s fields, as the CDR reader gives them."""
    return RawJointState(stamp_ns(msg.header.stamp), tuple(msg.name), msg.position,
                         msg.velocity, msg.effort)


def _buf(x: FloatArray) -> array.array[float]:
    return array.array("d", np.ascontiguousarray(x, dtype=np.float64).tobytes())


def reference_msg(knots: Knots, joints: list[str], start_ns: int) -> JointTrajectory:
    """The trial's desired trajectory as knots; ``header.stamp`` = trial start."""
    msg = JointTrajectory()
    msg.header.stamp = ns_time(start_ns)
    msg.joint_names = joints
    pts = []
    for i in range(knots.q.shape[0]):
        p = JointTrajectoryPoint()
        p.positions = _buf(knots.q[i])
        p.velocities = _buf(knots.qd[i])
        p.accelerations = _buf(knots.qdd[i])
        t = int(knots.t_ns[i])
        p.time_from_start = Duration(sec=t // NS, nanosec=t % NS)
        pts.append(p)
    msg.points = pts
    return msg


def reference_from_msg(msg: Any, joints: list[str]) -> tuple[int, Knots]:
    """``(start_ns, knots)`` from a reference message, in configured joint order.

    Build the control-rate table with :meth:`ReferenceTable.from_knots`.

    Raises
    ------
    IlcShapeError, IlcValueError
        Too few points, times not increasing from 0, missing joints or non-finite values.
    """
    jm = JointMap(joints)
    n_pts = len(msg.points)
    if n_pts < 2:
        raise IlcShapeError(f"reference has {n_pts} points; needs at least 2")
    tfs = np.array([stamp_ns(p.time_from_start) for p in msg.points], dtype=np.int64)
    if tfs[0] != 0 or np.any(np.diff(tfs) <= 0):
        raise IlcValueError("reference point times must start at 0 and increase")
    names = list(msg.joint_names)
    q = np.array([jm.take(names, p.positions, "positions") for p in msg.points])
    qd = np.array([jm.take(names, p.velocities, "velocities") for p in msg.points])
    qdd = np.array([jm.take(names, p.accelerations, "accelerations") for p in msg.points])
    return stamp_ns(msg.header.stamp), Knots(tfs, q, qd, qdd)


def reference_table(msg: Any, joints: list[str], n_samples: int,
                    period_ns: int) -> tuple[int, ReferenceTable]:
    """``(start_ns, table)``: the reference on the control grid announced by ``prepare``."""
    start, knots = reference_from_msg(msg, joints)
    return start, ReferenceTable.from_knots(knots, n_samples, period_ns)


def feedforward_msg(tau: FloatArray) -> Float64MultiArray:
    """An (N, n) memory [N·m] as a row-major Float64MultiArray."""
    arr = np.ascontiguousarray(tau, dtype=np.float64)
    n_s, n = arr.shape
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="samples", size=n_s, stride=n_s * n),
                      MultiArrayDimension(label="joints", size=n, stride=n)]
    msg.data = _buf(arr)
    return msg


def feedforward_from_msg(msg: Any, shape: tuple[int, int] | None = None) -> FloatArray:
    """Inverse of :func:`feedforward_msg`: the (N, n) array a Float64MultiArray holds.

    Parameters
    ----------
    msg : Float64MultiArray (an rclpy or a bag's deserialised one)
        Layout ``[samples, joints]``; ``data_offset`` is honoured.
    shape : (int, int), optional
        The (N, n) expected.

    Raises
    ------
    IlcShapeError
        The layout is not ``[samples, joints]``, is not ``shape``, or does not match the
        data's length.
    """
    dims = list(msg.layout.dim)
    labels = [str(d.label) for d in dims]
    got = tuple(int(d.size) for d in dims)
    data = np.frombuffer(msg.data, dtype=np.float64) if isinstance(msg.data, array.array) \
        else np.asarray(msg.data, dtype=np.float64)
    off = int(msg.layout.data_offset)
    expect = "" if shape is None else f" {shape}"
    if len(dims) != 2 or (shape is not None and got != shape) \
            or data.shape[0] != off + got[0] * got[1]:
        raise IlcShapeError(f"layout {labels} {got} with {data.shape[0]} values, expected "
                            f"['samples', 'joints']{expect}")
    if labels != ["samples", "joints"]:
        raise IlcShapeError(f"layout labels {labels}, expected ['samples', 'joints']")
    return data[off:off + got[0] * got[1]].reshape(got).copy()
