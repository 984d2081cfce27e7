"""The CDR codec of the per-sample messages: read and written without rclpy's conversion.

The per-sample messages (JointState, the Float64MultiArray command) are read from and
written as their CDR bytes (``raw=True`` subscriptions, ``publish(bytes)``). The layout
is plain CDR (XCDR1, what rmw_fastrtps writes); the writers are checked against rclpy's
deserialisation in ``test/transport/test_cdr.py``. No ROS import here.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcShapeError, IlcValueError

__all__ = [
    "NS", "RawJointState", "JointStateReader", "cdr_stamp_ns", "parse_joint_state",
    "parse_float64_array", "JointStateWriter", "CommandWriter",
]

NS = 1_000_000_000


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


def cdr_stamp_ns(data: bytes) -> int:
    """Header stamp [ns] of a CDR-serialized message that starts with one (JointState,
    Clock): int32 sec and uint32 nanosec after the 4-byte encapsulation header, whose
    second byte gives the byte order."""
    if len(data) < 12:
        raise IlcValueError(f"a {len(data)}-byte message has no stamp")
    sec, nsec = _STAMP["<" if data[1] == 1 else ">"].unpack_from(data, 4)
    return int(sec) * NS + int(nsec)


class JointStateReader:
    """Parses ``raw=True`` JointStates for one node, remembering the last name block.

    rclpy's deserialisation of a 4-joint JointState costs about 13 µs; this, a few: a
    name block equal to the last one seen is compared, not decoded again. The memory is
    this object's, so nodes sharing a process (composed) do not share it.
    """

    def __init__(self) -> None:
        #: per byte order: the last name block's bytes (count included) and its names
        self._last: dict[str, tuple[bytes, tuple[str, ...]]] = {"<": (b"", ()), ">": (b"", ())}

    def parse(self, data: bytes) -> RawJointState:
        """The fields of a ``raw=True`` JointState, without building the rclpy message.

        Alignment counts from the end of the 4-byte encapsulation header; a double
        sequence is aligned to 8 only when it has elements.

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
            block, known = self._last[e]
            if block and data[p:p + len(block)] == block:
                names, p = known, p + len(block)
            else:
                start = p
                names, p = _names(data, p, e)
                self._last[e] = (bytes(data[start:p]), names)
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


def parse_joint_state(data: bytes) -> RawJointState:
    """One JointState's fields (:meth:`JointStateReader.parse` with no memory)."""
    return JointStateReader().parse(data)


def parse_float64_array(data: bytes) -> tuple[float, ...]:
    """``data`` of a CDR-serialized ``std_msgs/Float64MultiArray`` (the layout is skipped).

    About 2 µs against rclpy's 7 µs; same layout rules as :meth:`JointStateReader.parse`.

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
    """Decode the name sequence at ``p``: the names and the offset after them."""
    u32 = _U32[e].unpack_from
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
    return tuple(names), p


_NONE = np.zeros(0)


class _CdrTemplate:
    """A CDR message (XCDR1, little endian) whose fixed part is written once.

    Built field by field with the layout rules :meth:`JointStateReader.parse` reads by;
    :meth:`fill` then writes the variable numbers in place, at offsets fixed by the
    element counts. What rmw_fastrtps would write, checked against rclpy's
    deserialisation in ``test/transport/test_cdr.py``.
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
