"""Messages <-> arrays. The only place that knows field layouts; no control math here.

The per-sample messages (JointState, the Float64MultiArray command) are read from and
written as their CDR bytes (``raw=True`` subscriptions, ``publish(bytes)``); elsewhere
numeric sequences are moved as ``array.array('d')`` buffers, which rclpy stores without
a per-element copy.
"""

from __future__ import annotations

import array
import json
import math
import struct
import zlib
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from builtin_interfaces.msg import Duration, Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcShapeError, IlcValueError
from ilc_ros.core.trajectory import Knots, ReferenceTable

__all__ = [
    "NS", "stamp_ns", "ns_time", "RawJointState", "cdr_stamp_ns", "parse_joint_state",
    "parse_float64_array",
    "JointMap", "StateGuard", "JointStateWriter", "CommandWriter",
    "reference_msg", "reference_from_msg", "reference_table", "feedforward_msg",
    "feedforward_from_msg",
    "array_crc", "event_msg", "parse_event",
]

NS = 1_000_000_000


def stamp_ns(t: Time) -> int:
    """``builtin_interfaces/Time`` as integer nanoseconds."""
    return int(t.sec) * NS + int(t.nanosec)


class RawJointState(NamedTuple):
    """The fields of a CDR-serialized ``sensor_msgs/JointState`` (:func:`parse_joint_state`)."""

    ns: int  #: header stamp [ns]
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


_U32 = {"<": struct.Struct("<I"), ">": struct.Struct(">I")}
_STAMP = {"<": struct.Struct("<iI"), ">": struct.Struct(">iI")}
_HEAD = {"<": struct.Struct("<iII"), ">": struct.Struct(">iII")}  # stamp, frame_id length
#: per byte order: the last name block's bytes (count included) and its names
_LAST: dict[str, tuple[bytes, tuple[str, ...]]] = {"<": (b"", ()), ">": (b"", ())}


def cdr_stamp_ns(data: bytes) -> int:
    """Header stamp [ns] of a CDR-serialized message that starts with one (JointState,
    Clock): int32 sec and uint32 nanosec after the 4-byte encapsulation header, whose
    second byte gives the byte order."""
    if len(data) < 12:
        raise IlcValueError(f"a {len(data)}-byte message has no stamp")
    sec, nsec = _STAMP["<" if data[1] == 1 else ">"].unpack_from(data, 4)
    return int(sec) * NS + int(nsec)


def parse_joint_state(data: bytes) -> RawJointState:
    """The fields of a ``raw=True`` JointState, without building the rclpy message.

    rclpy's deserialisation of a 4-joint JointState costs about 13 µs; this, a few
    (a name block equal to the last one seen is not decoded again). The layout is
    plain CDR (XCDR1, what rmw_fastrtps writes): alignment counts from the end of the
    4-byte encapsulation header; a double sequence is aligned to 8 only when it has
    elements.

    Raises
    ------
    IlcValueError
        The bytes are not a JointState (truncated, or lengths beyond the buffer).
    """
    try:
        e = "<" if data[1] == 1 else ">"
        sec, nsec, flen = _HEAD[e].unpack_from(data, 4)
        p = 16 + flen
        p += -p % 4  # (p - 4) % 4 == p % 4
        last = _LAST[e]
        block = last[0]
        if block and data[p:p + len(block)] == block:
            names, p = last[1], p + len(block)
        else:
            names, p = _names(data, p, e)
        u32 = _U32[e].unpack_from
        size = len(data)
        fields = []
        for _ in range(3):
            p += -p % 4
            n = u32(data, p)[0]
            p += 4
            if n:
                p += -(p - 4) % 8
                if p + 8 * n > size:
                    raise IlcValueError(f"{n} values run past the {size}-byte message")
                fields.append(struct.unpack_from(f"{e}{n}d", data, p))
                p += 8 * n
            else:
                fields.append(())
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise IlcValueError(f"not a JointState: {exc}") from exc
    return RawJointState(int(sec) * NS + int(nsec), names, *fields)


def parse_float64_array(data: bytes) -> tuple[float, ...]:
    """``data`` of a CDR-serialized ``std_msgs/Float64MultiArray`` (the layout is skipped).

    About 2 µs against rclpy's 7 µs; same layout rules as :func:`parse_joint_state`.

    Raises
    ------
    IlcValueError
        The bytes are not a Float64MultiArray.
    """
    try:
        e = "<" if data[1] == 1 else ">"
        u32 = _U32[e].unpack_from
        p = 4
        for _ in range(u32(data, p)[0]):  # layout.dim: label, size, stride
            p += 4
            p += -p % 4
            p += 4 + u32(data, p)[0]
            p += -p % 4
            p += 4
        p += 8  # the dim count (or the last stride) and data_offset
        p += -p % 4
        n = u32(data, p)[0]
        p += 4
        if not n:
            return ()
        p += -(p - 4) % 8
        if p + 8 * n > len(data):
            raise IlcValueError(f"{n} values run past the {len(data)}-byte message")
        return struct.unpack_from(f"{e}{n}d", data, p)
    except (struct.error, IndexError) as exc:
        raise IlcValueError(f"not a Float64MultiArray: {exc}") from exc


def _names(data: bytes, p: int, e: str) -> tuple[tuple[str, ...], int]:
    """Decode the name sequence at ``p``; remember its bytes for the next message."""
    u32 = _U32[e].unpack_from
    start = p
    count = u32(data, p)[0]
    p += 4
    names = []
    for _ in range(count):
        p += -p % 4
        n = u32(data, p)[0]
        if p + 4 + n > len(data):
            raise IlcValueError(f"names run past the {len(data)}-byte message")
        names.append(bytes(data[p + 4:p + 3 + n]).decode())
        p += 4 + n
    _LAST[e] = (bytes(data[start:p]), tuple(names))
    return tuple(names), p


def ns_time(ns: int) -> Time:
    """Integer nanoseconds as ``builtin_interfaces/Time``."""
    return Time(sec=ns // NS, nanosec=ns % NS)


def _buf(x: FloatArray) -> array.array[float]:
    return array.array("d", np.ascontiguousarray(x, dtype=np.float64).tobytes())


class JointMap:
    """Reorders a message's per-joint values into the configured joint order.

    Parameters
    ----------
    joints : sequence of str
        Configured order.

    Notes
    -----
    The permutation is cached per name list, so a publisher that always sends the same
    names (every ros2_control broadcaster) costs one list comparison per message.
    """

    def __init__(self, joints: Sequence[str]) -> None:
        self.joints = list(joints)
        self._names: list[str] | None = None
        self._idx: np.ndarray | None = None
        self._identity = False

    def _update(self, names: Sequence[str]) -> None:
        names = list(names)
        missing = [j for j in self.joints if j not in names]
        if missing:
            raise IlcShapeError(f"joints {missing} missing from message names {names}")
        self._names = names
        self._idx = np.asarray([names.index(j) for j in self.joints], dtype=np.intp)
        self._identity = names == self.joints

    def take(self, names: Sequence[str], values: Sequence[float], field: str) -> FloatArray:
        """``values`` (len(names),) as an (n,) array in configured order.

        Raises
        ------
        IlcShapeError
            A configured joint is missing, or ``values`` and ``names`` differ in length.
        IlcValueError
            A value is NaN or inf.
        """
        if self._names is None or list(names) != self._names:
            self._update(names)
        if len(values) != len(names):
            raise IlcShapeError(f"{field}: {len(values)} values for {len(names)} names")
        # One float sum catches NaN and inf (and absurd magnitudes that overflow it).
        if not math.isfinite(sum(values)):
            raise IlcValueError(f"{field}: non-finite value {list(values)}")
        arr = np.frombuffer(values, dtype=np.float64) if isinstance(values, array.array) \
            else np.asarray(values, dtype=np.float64)
        return arr.copy() if self._identity else arr[self._idx]


class StateGuard:
    """Admits a ``/joint_states`` sample only when a controller may act on it.

    Parameters
    ----------
    joints : sequence of str
        Configured order; names are matched, so a broadcaster's own order is fine.
    lower, upper : (n,) ndarray [rad]
        Joint limits. A position beyond them by more than ``margin`` is not a reading a
        real arm can give, so it is rejected (an absurd value would otherwise wind up the
        PD's velocity filter for many samples).
    speed : (n,) ndarray [rad/s]
        Largest plausible ``|velocity|``; zeros or non-finite entries mean no bound.
    margin : float [rad]

    Notes
    -----
    Stamps may repeat (the simulated plant resends an unanswered sample) but never go
    backwards: a stamp older than the last admitted one is rejected, across trials too,
    since every trial's grid starts after the previous one ends.
    """

    def __init__(self, joints: Sequence[str], lower: FloatArray, upper: FloatArray,
                 speed: FloatArray, margin: float = 0.5) -> None:
        self.jmap = JointMap(joints)
        self.lo = np.asarray(lower, dtype=np.float64) - margin
        self.hi = np.asarray(upper, dtype=np.float64) + margin
        sp = np.asarray(speed, dtype=np.float64)
        self.speed = np.where(np.isfinite(sp) & (sp > 0), sp, np.inf)
        self.last_ns = -1

    def take(self, msg: JointState | RawJointState, velocity: bool = True
             ) -> tuple[int, FloatArray, FloatArray | None]:
        """``(stamp [ns], q (n,) [rad], v (n,) [rad/s] or None)`` of an admissible sample.

        Raises
        ------
        IlcShapeError
            A configured joint is missing, or a field's length differs from the names'.
        IlcValueError
            Non-finite or implausible values, or a stamp older than the last admitted one.
        """
        ns = msg.ns if isinstance(msg, RawJointState) else stamp_ns(msg.header.stamp)
        if ns < self.last_ns:
            raise IlcValueError(f"stamp {ns} ns is older than the last sample's "
                                f"{self.last_ns} ns")
        q = self.jmap.take(msg.name, msg.position, "position")
        if np.any(q < self.lo) or np.any(q > self.hi):
            raise IlcValueError(f"position {np.array2string(q, precision=3)} rad outside "
                                f"the joint limits by more than the margin")
        # Every field present is checked, used or not: a message with inf in a field
        # this node ignores is still a malformed message.
        v = None
        if velocity or len(msg.velocity):
            v = self.jmap.take(msg.name, msg.velocity, "velocity")
            if np.any(np.abs(v) > self.speed):
                raise IlcValueError(f"velocity {np.array2string(v, precision=3)} rad/s "
                                    f"beyond the plausible {self.speed}")
        if len(msg.effort):
            self.jmap.take(msg.name, msg.effort, "effort")
        self.last_ns = ns
        return ns, q, v if velocity else None


_NONE = np.zeros(0)


class _CdrTemplate:
    """A CDR message (XCDR1, little endian) whose fixed part is written once.

    Built field by field with the layout rules :func:`parse_joint_state` reads by;
    :meth:`fill` then writes the variable numbers in place, at offsets fixed by the
    element counts. What rmw_fastrtps would write, checked against rclpy's
    deserialisation in ``test_cdr.py``.
    """

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")  # encapsulation: CDR, little endian
        self.doubles: list[tuple[int, int]] = []  # (offset, count) of each double block

    def align(self, a: int) -> None:
        self.buf.extend(bytes(-(len(self.buf) - 4) % a))

    def u32(self, x: int) -> None:
        self.align(4)
        self.buf += struct.pack("<I", x)

    def string(self, text: str) -> None:
        raw = text.encode() + b"\x00"
        self.u32(len(raw))
        self.buf += raw

    def double_seq(self, n: int) -> None:
        self.u32(n)
        if n:  # aligned to 8 only when it has elements
            self.align(8)
        self.doubles.append((len(self.buf), n))
        self.buf.extend(bytes(8 * n))

    def fill(self, *blocks: FloatArray) -> bytes:
        """The message with each double sequence's values replaced, in order (an empty
        sequence takes an empty array; every length must match the template's)."""
        view = memoryview(self.buf)
        for (off, n), x in zip(self.doubles, blocks, strict=True):
            raw = np.ascontiguousarray(x, dtype="<f8").tobytes()
            if len(raw) != 8 * n:
                raise IlcShapeError(f"expected {n} values, got {len(raw) // 8}")
            view[off:off + 8 * n] = raw
        return bytes(self.buf)


class JointStateWriter:
    """Serialised JointStates for one publisher: ``publish`` takes the bytes as they are.

    rclpy's conversion and serialisation of a 4-joint JointState cost about 5-7 µs of a
    publish, writing the CDR here about 2 µs (measured); names and frame_id are
    written once.

    Parameters
    ----------
    names : list of str
        Joint names, in the order of every array given.
    """

    def __init__(self, names: list[str]) -> None:
        n = len(names)
        self._effort = self._template(names, (0, 0, n))
        self._state = self._template(names, (n, n, n))
        self.last = b""  #: the bytes of the last message written

    @staticmethod
    def _template(names: list[str], counts: tuple[int, int, int]) -> _CdrTemplate:
        t = _CdrTemplate()
        t.buf += struct.pack("<iI", 0, 0)  # header.stamp, written per message
        t.string("")  # header.frame_id
        t.u32(len(names))
        for name in names:
            t.string(name)
        for n in counts:  # position, velocity, effort
            t.double_seq(n)
        return t

    @staticmethod
    def _stamp(t: _CdrTemplate, ns: int) -> None:
        try:
            struct.pack_into("<iI", t.buf, 4, *divmod(ns, NS))
        except struct.error as exc:
            raise IlcValueError(f"stamp {ns} ns does not fit builtin_interfaces/Time") from exc

    def effort(self, ns: int, effort: FloatArray) -> bytes:
        """The message stamped ``ns`` with ``effort`` (n,) [N·m] only.

        Raises
        ------
        IlcShapeError
            ``effort`` does not have one value per joint.
        IlcValueError
            ``ns`` does not fit ``builtin_interfaces/Time`` (int32 seconds).
        """
        self._stamp(self._effort, ns)
        self.last = self._effort.fill(_NONE, _NONE, effort)
        return self.last

    def state(self, ns: int, q: FloatArray, v: FloatArray, effort: FloatArray) -> bytes:
        """The message stamped ``ns`` with position [rad], velocity [rad/s], effort [N·m].

        Each array is (n,); raises as :meth:`effort` does.
        """
        self._stamp(self._state, ns)
        self.last = self._state.fill(q, v, effort)
        return self.last


class CommandWriter:
    """Serialised ``std_msgs/Float64MultiArray`` commands of ``n`` values, empty layout."""

    def __init__(self, n: int) -> None:
        self._t = _CdrTemplate()
        self._t.u32(0)  # layout.dim: none
        self._t.u32(0)  # layout.data_offset
        self._t.double_seq(n)

    def command(self, tau: FloatArray) -> bytes:
        """The message carrying ``tau`` (n,) [N·m]."""
        return self._t.fill(tau)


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


def reference_from_msg(msg: JointTrajectory, joints: list[str]) -> tuple[int, Knots]:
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
    tfs = np.array([p.time_from_start.sec * NS + p.time_from_start.nanosec for p in msg.points],
                   dtype=np.int64)
    if tfs[0] != 0 or np.any(np.diff(tfs) <= 0):
        raise IlcValueError("reference point times must start at 0 and increase")
    names = list(msg.joint_names)
    q = np.array([jm.take(names, p.positions, "positions") for p in msg.points])
    qd = np.array([jm.take(names, p.velocities, "velocities") for p in msg.points])
    qdd = np.array([jm.take(names, p.accelerations, "accelerations") for p in msg.points])
    return stamp_ns(msg.header.stamp), Knots(tfs, q, qd, qdd)


def reference_table(msg: JointTrajectory, joints: list[str], n_samples: int,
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


def feedforward_from_msg(msg: Float64MultiArray) -> FloatArray:
    """Inverse of :func:`feedforward_msg`; raises :class:`IlcShapeError` on a bad layout."""
    dims = msg.layout.dim
    if len(dims) != 2:
        raise IlcShapeError(f"feedforward layout needs 2 dims, got {len(dims)}")
    n_s, n = int(dims[0].size), int(dims[1].size)
    data = np.frombuffer(msg.data, dtype=np.float64) if isinstance(msg.data, array.array) \
        else np.asarray(msg.data, dtype=np.float64)
    if data.shape[0] != n_s * n:
        raise IlcShapeError(f"feedforward holds {data.shape[0]} values, layout {n_s}x{n}")
    return data.reshape(n_s, n).copy()


def array_crc(tau: FloatArray) -> int:
    """CRC-32 of an array's float64 bytes: names a memory in trial events."""
    return zlib.crc32(np.ascontiguousarray(tau, dtype=np.float64).tobytes())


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
