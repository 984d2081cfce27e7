"""What the Foxglove view shows, made from the graph's messages as they travel (CDR).

:class:`LiveFeed` takes ``(topic, cdr, log_ns)`` in time order, from the live-view node
or from a run's bags, and emits on the channels of :data:`OUTPUTS`:

* the samples, the three efforts, the command and the trial events, unchanged;
* ``/ilc/desired`` (q_d, q̇_d at each sample's stamp: position, velocity) and
  ``/ilc/tracking_error`` (q_d - q, q̇_d - q̇ at that stamp), sensor_msgs/JointState;
* ``/ilc/trial_rmse``: per trial, RMSE per joint [rad], status (the monitor's decision),
  abort reason, as JSON;
* ``/tf`` (movable joints, every :data:`TF_PERIOD` of trial time), ``/tf_static`` and
  ``/robot_description`` for the 3D panel, as robot_state_publisher publishes them.

Only what some client subscribed to is made (:meth:`LiveFeed.wanted`); the rest costs a
dictionary look-up.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ilc_ros.core.control.joints import JointMap
from ilc_ros.core.errors import IlcError
from ilc_ros.core.trajectory import ReferenceTable
from ilc_ros.live.arm import ArmKinematics, Quat, display_urdf
from ilc_ros.transport import topics
from ilc_ros.transport.cdr import parse_joint_state
from ilc_ros.transport.messages import reference_from_msg

__all__ = ["LiveFeed", "OUTPUTS", "DESIRED", "ERROR", "TRIAL_RMSE", "TF", "TF_STATIC",
           "ROBOT_DESCRIPTION", "RMSE_SCHEMA", "rmse_message", "cdr_string", "cdr_tf",
           "cdr_joint_state"]

DESIRED = "/ilc/desired"
ERROR = "/ilc/tracking_error"
TRIAL_RMSE = "/ilc/trial_rmse"
TF = "/tf"
TF_STATIC = "/tf_static"
ROBOT_DESCRIPTION = "/robot_description"
#: Trial time between two /tf messages [s]: the 3D panel redraws at a screen's rate.
TF_PERIOD = 0.02
_FORWARDED = (topics.JOINT_STATES, topics.EFFORT_ID, topics.EFFORT_FB, topics.EFFORT_ILC,
              topics.COMMANDS, topics.EVENTS)
#: output channel -> ROS type (None: JSON); the source topic of each is in _SOURCE
OUTPUTS: dict[str, str | None] = {
    **{t: topics.TOPIC_TYPES[t] for t in _FORWARDED},
    DESIRED: "sensor_msgs/msg/JointState", ERROR: "sensor_msgs/msg/JointState",
    TF: "tf2_msgs/msg/TFMessage", TF_STATIC: "tf2_msgs/msg/TFMessage",
    ROBOT_DESCRIPTION: "std_msgs/msg/String", TRIAL_RMSE: None,
}
_SOURCE = {**{t: t for t in _FORWARDED}, DESIRED: topics.JOINT_STATES,
           ERROR: topics.JOINT_STATES, TF: topics.JOINT_STATES, TRIAL_RMSE: topics.EVENTS}
RMSE_SCHEMA: dict[str, Any] = {
    "title": "ilc_ros.TrialRmse", "type": "object", "properties": {
        "trial": {"type": "integer"}, "status": {"type": "string"},
        "joints": {"type": "array", "items": {"type": "string"}},
        "rmse": {"type": "array", "items": {"type": "number"}, "description": "rad"},
        "log10_rmse": {"type": "array", "items": {"type": "number"}},
        "samples": {"type": "integer"}, "abort_reason": {"type": "string"}}}
Emit = Callable[[str, bytes, int], None]
Transform = tuple[str, str, tuple[float, float, float], Quat]


def _cdr_str(buf: bytearray, text: str) -> None:
    buf.extend(bytes(-(len(buf) - 4) % 4))
    raw = text.encode() + b"\x00"
    buf += struct.pack("<I", len(raw)) + raw


def cdr_string(text: str) -> bytes:
    """``std_msgs/String`` as CDR (little endian)."""
    buf = bytearray(b"\x00\x01\x00\x00")
    _cdr_str(buf, text)
    return bytes(buf)


def cdr_tf(transforms: list[Transform], ns: int) -> bytes:
    """``tf2_msgs/TFMessage`` of ``(parent, child, xyz [m], quat xyzw)`` stamped ``ns``."""
    buf = bytearray(b"\x00\x01\x00\x00") + struct.pack("<I", len(transforms))
    for parent, child, xyz, quat in transforms:
        buf.extend(bytes(-(len(buf) - 4) % 4))
        buf += struct.pack("<iI", *divmod(ns, 1_000_000_000))
        _cdr_str(buf, parent)
        _cdr_str(buf, child)
        buf.extend(bytes(-(len(buf) - 4) % 8))
        buf += struct.pack("<7d", *xyz, *quat)
    return bytes(buf)


def cdr_joint_state(names: list[str], ns: int, position: np.ndarray,
                    velocity: np.ndarray) -> bytes:
    """``sensor_msgs/JointState`` stamped ``ns`` with position and velocity, no effort."""
    return _JointStateTemplate(names).fill(ns, position, velocity)


class _JointStateTemplate:
    """The CDR of a JointState with fixed names written once; a message fills in the
    stamp and the two double blocks (about 1.5 µs, against 40 for building it)."""

    def __init__(self, names: list[str]) -> None:
        n = len(names)
        buf = bytearray(b"\x00\x01\x00\x00") + bytes(8)
        _cdr_str(buf, "")
        buf.extend(bytes(-(len(buf) - 4) % 4))
        buf += struct.pack("<I", n)
        for name in names:
            _cdr_str(buf, name)
        self.offsets = []
        for _ in range(2):
            buf.extend(bytes(-(len(buf) - 4) % 4))
            buf += struct.pack("<I", n)
            if n:  # a sequence is aligned to 8 only when it has elements
                buf.extend(bytes(-(len(buf) - 4) % 8))
            self.offsets.append(len(buf))
            buf.extend(bytes(8 * n))
        buf.extend(bytes(-(len(buf) - 4) % 4))
        self.buf = buf + struct.pack("<I", 0)
        self.size = 8 * n

    def fill(self, ns: int, position: np.ndarray, velocity: np.ndarray) -> bytes:
        buf = self.buf
        struct.pack_into("<iI", buf, 4, *divmod(ns, 1_000_000_000))
        p, v = self.offsets
        buf[p:p + self.size] = np.ascontiguousarray(position, dtype="<f8").tobytes()
        buf[v:v + self.size] = np.ascontiguousarray(velocity, dtype="<f8").tobytes()
        return bytes(buf)


def rmse_message(k: int, status: str, joints: list[str], rmse: list[float], samples: int,
                 abort_reason: str | None = None) -> bytes:
    """The ``/ilc/trial_rmse`` JSON of trial ``k`` (RMSE per joint [rad], its status)."""
    r = [float(x) for x in rmse]
    doc: dict[str, Any] = {"trial": k, "status": status, "joints": joints, "rmse": r,
                           "log10_rmse": [float(np.log10(max(x, 1e-300))) for x in r],
                           "samples": samples}
    if abort_reason:
        doc["abort_reason"] = abort_reason
    return json.dumps(doc).encode()


class LiveFeed:
    """Turns the graph's messages into the view's channels.

    Parameters
    ----------
    joints : list of str
        ``robot.joints``.
    urdf : Path
        The robot's URDF (for the 3D panel).
    emit : callable
        ``emit(channel, cdr_or_json_bytes, log_ns)``: where every output goes.
    wanted : callable or None
        ``wanted(channel) -> bool``: whether some client takes that channel (default:
        every one, as playback needs).
    """

    def __init__(self, joints: list[str], urdf: Path, emit: Emit,
                 wanted: Callable[[str], bool] | None = None, period_ns: int = 0,
                 scored_from: int = 0) -> None:
        self.joints = list(joints)
        self.emit = emit
        self.wanted_out = wanted or (lambda _c: True)
        self.arm = ArmKinematics(urdf, self.joints)
        self.description = cdr_string(display_urdf(urdf))
        self.map = JointMap(self.joints)
        self.js = _JointStateTemplate(self.joints)
        self.table: ReferenceTable | None = None
        self.reference: bytes | None = None
        self.trial, self.start_ns, self.n_samples, self.period_ns = -1, 0, 0, 1
        self.default_period = period_ns  #: the control grid when no event announced it
        self.scored_from = scored_from  #: the run-up's samples (trial.run_up) are not scored
        self.now_ns = 0  #: the latest sample stamp (the experiment's clock)
        self.next_tf = 0
        self.sum_sq = np.zeros(len(self.joints))
        self.count = self.index = 0
        self.rmse: dict[int, bytes] = {}  #: trial -> its /ilc/trial_rmse message
        self.abort_reason: str | None = None

    def sources(self) -> set[str]:
        """The graph topics some subscribed channel needs now (events: always)."""
        return {src for out, src in _SOURCE.items() if self.wanted_out(out)} | {topics.EVENTS}

    def statics(self, log_ns: int | None = None) -> None:
        """Emit ``/robot_description`` and ``/tf_static`` (no latching on the wire: resent)."""
        ns = self.now_ns if log_ns is None else log_ns
        if self.wanted_out(ROBOT_DESCRIPTION):
            self.emit(ROBOT_DESCRIPTION, self.description, ns)
        if self.wanted_out(TF_STATIC):
            self.emit(TF_STATIC, cdr_tf(self.arm.static(), ns), ns)

    def history(self) -> None:
        """Emit every finished trial's figures again (for a client that just subscribed)."""
        for k in sorted(self.rmse):
            self.emit(TRIAL_RMSE, self.rmse[k], self.now_ns)

    def on_message(self, topic: str, data: bytes, log_ns: int) -> None:
        """Take one message of the graph (CDR) logged at ``log_ns`` [ns]."""
        if topic == topics.REFERENCE:
            self.reference, self.table = data, None
        elif topic == topics.EVENTS:
            self.on_event(data, log_ns)
        elif topic == topics.JOINT_STATES:
            self.on_sample(data, log_ns)
        elif topic in OUTPUTS and self.wanted_out(topic):
            self.emit(topic, data, log_ns)

    def on_event(self, data: bytes, log_ns: int) -> None:
        if self.wanted_out(topics.EVENTS):
            self.emit(topics.EVENTS, data, log_ns)
        try:
            n = struct.unpack_from("<I", data, 4)[0]
            ev = json.loads(data[8:8 + n - 1])
            kind, k = ev["event"], int(ev["trial"])
        except (ValueError, KeyError, TypeError, struct.error):
            return
        if kind in ("prepare", "start") and not ev.get("homing") and "n_samples" in ev:
            start = int(ev.get("start_ns", 0))
            if (k, start) != (self.trial, self.start_ns):  # a new trial (or, on an arm,
                self.sum_sq[:] = 0.0  # the trial after its homing move, same index)
                self.count = self.index = 0
                self.abort_reason = None
            self.trial, self.start_ns = k, start
            self.n_samples, self.period_ns = int(ev["n_samples"]), int(ev["period_ns"])
            self.table, self.next_tf = None, 0
        elif kind == "abort" and k == self.trial:
            self.abort_reason = str(ev.get("reason"))
        elif kind == "end" and "rmse" in ev and not ev.get("resend"):
            self.rmse[k] = rmse_message(k, str(ev.get("status", "")), self.joints, ev["rmse"],
                                        int(ev.get("samples", 0)), self.abort_reason)
            if self.wanted_out(TRIAL_RMSE):
                self.emit(TRIAL_RMSE, self.rmse[k], log_ns)

    def _table(self) -> ReferenceTable | None:
        if self.table is None and self.reference is not None and \
                (self.n_samples or self.default_period):
            from rclpy.serialization import deserialize_message
            from trajectory_msgs.msg import JointTrajectory

            try:
                msg = deserialize_message(self.reference, JointTrajectory)
                start, knots = reference_from_msg(msg, self.joints)
                if start != self.start_ns and self.default_period:
                    # Its trial's 'prepare' and 'start' were missed (a view that joined
                    # late): the grid from the reference itself and the control rate.
                    self.start_ns, self.period_ns = start, self.default_period
                    self.n_samples = int(knots.t_ns[-1]) // self.period_ns + 1
                if start == self.start_ns:
                    self.table = ReferenceTable.from_knots(knots, self.n_samples,
                                                           self.period_ns)
            except (IlcError, ValueError):
                self.reference = None
                return None
        return self.table

    def on_sample(self, data: bytes, log_ns: int) -> None:
        if self.wanted_out(topics.JOINT_STATES):
            self.emit(topics.JOINT_STATES, data, log_ns)
        self.now_ns = log_ns
        need_tf = self.wanted_out(TF) and log_ns >= self.next_tf
        table = self._table()
        if table is None and not need_tf:
            return
        try:
            js = parse_joint_state(data)
            q = self.map.take(js.name, js.position, "position")
        except IlcError:
            return
        if need_tf:
            self.next_tf = log_ns + round(TF_PERIOD * 1e9)
            self.emit(TF, cdr_tf(self.arm.moving(q), js.ns), log_ns)
        if table is None:
            return
        i = round((js.ns - self.start_ns) / self.period_ns)
        if not 0 <= i < self.n_samples:
            return
        qd, vd = table.q[i], table.qd[i]
        err = qd - q
        if i >= self.index:  # a resent sample is counted once
            if i >= self.scored_from:
                self.sum_sq += err * err
                self.count += 1
            self.index = i + 1
        if self.wanted_out(DESIRED):
            self.emit(DESIRED, self.js.fill(js.ns, qd, vd), log_ns)
        if self.wanted_out(ERROR) and len(js.velocity) == len(self.joints):
            v = self.map.take(js.name, js.velocity, "velocity")
            self.emit(ERROR, self.js.fill(js.ns, err, vd - v), log_ns)

    def progress(self) -> dict[str, Any]:
        """``trial``, ``sample`` (1-based), ``of``, ``rmse`` so far [rad] of the trial running."""
        rmse = np.sqrt(self.sum_sq / self.count) if self.count else self.sum_sq
        return {"trial": self.trial, "sample": self.index, "of": self.n_samples,
                "rmse": [round(float(x), 6) for x in rmse]}
