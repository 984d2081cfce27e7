"""One open trial bag: raw messages decoded on first use and laid on the trial's grid,
with the same joint map, knot interpolation and matrix reading as the nodes."""

from __future__ import annotations

import json
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.control.joints import JointMap
from ilc_ros.core.errors import IlcError
from ilc_ros.core.laws.reference_ilc import resample
from ilc_ros.core.trajectory import ReferenceTable
from ilc_ros.core.trial import grid_index
from ilc_ros.recording.catalog import mcap_metadata, trial_index_of
from ilc_ros.recording.layout import BAG_METADATA, CONFIG_ATTACHMENT, CONFIG_METADATA, BagError
from ilc_ros.recording.recovery import bag_status
from ilc_ros.transport import topics as tp
from ilc_ros.transport.messages import feedforward_from_msg, reference_from_msg, stamp_ns
from ilc_ros.transport.protocol import Start, event_from_dict

__all__ = ["OpenBag", "deserialize_cdr", "TRUE_JOINT_STATES", "RMSE_TOPICS"]

#: per-sample true plant state (sensor_msgs/JointState); older graphs published it, the
#: reader still takes q from it when a bag has no /sim/true_trajectory
TRUE_JOINT_STATES = "/sim/true_joint_states"
#: the topics :func:`rmse_from_bag` needs (besides the reference and events)
RMSE_TOPICS = (tp.TRUE_TRAJECTORY, TRUE_JOINT_STATES, tp.JOINT_STATES)


def deserialize_cdr(typestore: Any, rawdata: bytes | memoryview, typename: str) -> Any:
    """Decode one CDR message with a rosbags type store, ignoring bytes after its end.

    Parameters
    ----------
    typestore : rosbags.typesys.store.Typestore
        E.g. ``AnyReader.typestore`` (built from the bag's definitions).
    rawdata : bytes
        Encapsulation header + CDR body, as recorded.
    typename : str
        ``pkg/msg/Type``.

    Raises
    ------
    BagError
        Bad encapsulation, or the data end before the message does.
    """
    if len(rawdata) < 4 or bytes(rawdata[:2]) not in (b"\x00\x00", b"\x00\x01"):
        raise BagError(f"{typename}: invalid or unsupported CDR encapsulation")
    msgdef = typestore.get_msgdef(typename)
    func = msgdef.deserialize_cdr_le if rawdata[1] else msgdef.deserialize_cdr_be
    try:
        message, _ = func(memoryview(rawdata)[4:], 0, msgdef.cls, typestore)
    except (ValueError, IndexError, UnicodeDecodeError) as exc:  # struct.error is a ValueError
        raise BagError(f"cannot decode {typename}: {exc}") from exc
    return message



class _Grid:
    """A trial's grid and joint order: where a stamped message's values go."""

    def __init__(self, start_ns: int, period_ns: int, n_samples: int, joints: list[str]) -> None:
        self.start_ns = start_ns
        self.period_ns = period_ns
        self.n_samples = n_samples
        self.joints = joints
        self.jmap = JointMap(joints)  # the nodes' joint map

    def sample(self, ns: int) -> int | None:
        """The grid sample stamped ``ns`` [ns] (see ``core.protocol.trial.grid_index``)."""
        i = grid_index(ns, self.start_ns, self.period_ns, self.n_samples)
        return None if i < 0 else i


@dataclass
class _Stamped:
    """The per-sample arrays of one JointState topic."""

    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    seen: np.ndarray
    off_grid: int = 0
    duplicates: int = 0
    malformed: int = 0


def _read_joint_states(grid: _Grid, topic: str, msgs: list[Any]) -> _Stamped:
    shape = (grid.n_samples, len(grid.joints))
    out = _Stamped(np.full(shape, np.nan), np.full(shape, np.nan), np.full(shape, np.nan),
                   np.zeros(grid.n_samples, dtype=bool))
    for msg in msgs:
        i = grid.sample(stamp_ns(msg.header.stamp))
        if i is None:
            out.off_grid += 1
            continue
        try:  # a field may be empty; one present must name every joint, finitely
            fields = [grid.jmap.take(list(msg.name), src, what) if len(src) else None
                      for src, what in ((msg.position, "position"),
                                        (msg.velocity, "velocity"), (msg.effort, "effort"))]
        except IlcError:
            out.malformed += 1
            continue
        if out.seen[i]:
            out.duplicates += 1
            continue
        out.seen[i] = True
        for dst, f in zip((out.position, out.velocity, out.effort), fields, strict=True):
            if f is not None:
                dst[i] = f
    return out


def _reference(msg: Any, grid: tuple[int, int, int] | None
               ) -> tuple[list[str], int, int, np.ndarray, np.ndarray, np.ndarray]:
    """Joints, start, period and the reference on the control grid.

    ``/ilc/reference`` carries knots; ``grid = (n_samples, period_ns, scored_from)`` (from the
    bag's configuration) says where the control samples lie, and the table is built with the
    same :meth:`ReferenceTable.from_knots` the runner used, so it is bit-identical. Without
    a grid the points themselves must be the grid (uniform, from 0).
    """
    joints = [str(j) for j in msg.joint_names]
    n_k, n = len(msg.points), len(joints)
    if n == 0 or n_k < 2:
        raise BagError(f"{tp.REFERENCE}: needs joints and >= 2 points, has {n} and {n_k}")
    try:
        start, knots = reference_from_msg(msg, joints)  # what the nodes read it with
    except IlcError as exc:
        raise BagError(f"{tp.REFERENCE}: {exc}") from exc
    t_ns, q, qd, qdd = knots.t_ns, knots.q, knots.qd, knots.qdd
    uniform = bool(np.all(t_ns == np.arange(n_k) * t_ns[1]))
    if grid is None or (uniform and int(t_ns[1]) == grid[1]):  # points on the control grid
        period = int(t_ns[1])
        if not uniform:
            raise BagError(f"{tp.REFERENCE}: points are not a uniform grid and the bag has no "
                           "trial configuration to say where the samples lie")
        return joints, start, period, q, qd, qdd
    n_s, period, _ = grid
    try:
        table = ReferenceTable.from_knots(knots, n_s, period)
    except IlcError as exc:
        raise BagError(f"{tp.REFERENCE}: {exc}") from exc
    return joints, start, period, table.q, table.qd, table.qdd


def _grid_of(config: dict[str, Any]) -> tuple[int, int, int] | None:
    """``(n_samples, period_ns, scored_from)`` of a trial from its configuration, as
    ``Config.samples`` forms them (a record of any version, so read leniently)."""
    try:
        tr = config["trial"]
        rate, run_up = float(tr["rate"]), float(tr.get("run_up", 0.0))
        n_s, first = round((run_up + float(tr["duration"])) * rate), round(run_up * rate)
        return n_s, round(1e9 / rate), first
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return None


def _matrix(msg: Any, n_s: int, n: int, topic: str) -> np.ndarray:
    """The (n_s, n) array of a Float64MultiArray, read as the nodes read it."""
    try:
        return feedforward_from_msg(msg, (n_s, n))
    except IlcError as exc:
        raise BagError(f"{topic}: {exc}") from exc



class OpenBag:
    """One open trial bag: raw messages of the wanted topics, decoded on first use."""

    def __init__(self, path: Path, want: Collection[str] | None) -> None:
        self.path = Path(path)
        self.status = bag_status(self.path)
        if self.status == "interrupted":
            raise BagError(f"{self.path}: interrupted recording (no metadata.yaml or footer); "
                           "run recover_bag() first")
        if self.status in ("writing", "missing"):
            raise BagError(f"{self.path}: bag {self.status}")
        self._read_raw(None if want is None else set(want) | {tp.REFERENCE, tp.EVENTS})
        self._decoded: dict[str, list[tuple[int, Any]]] = {}
        self._states: dict[str, _Stamped | None] = {}
        self._read_metadata()
        self._read_reference(self._read_events())

    def _read_raw(self, wanted: set[str] | None) -> None:
        """The raw messages of the ``wanted`` topics (None: all); counts and types of all."""
        self.raw: dict[str, list[tuple[int, bytes]]] = {}
        try:
            with AnyReader([self.path], default_typestore=_jazzy()) as reader:
                self.typestore = reader.typestore
                self.counts = {c.topic: 0 for c in reader.connections}
                for c in reader.connections:
                    self.counts[c.topic] += c.msgcount
                self.msgtypes = {c.topic: c.msgtype for c in reader.connections}
                conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
                for c in conns:
                    self.raw.setdefault(c.topic, [])
                if conns:
                    for conn, log_ns, data in reader.messages(connections=conns):
                        self.raw[conn.topic].append((log_ns, data))
        except BagError:
            raise
        except Exception as exc:  # rosbags' AnyReaderError, ReaderError
            raise BagError(f"{self.path}: cannot read bag: {exc}") from exc

    def _read_metadata(self) -> None:
        """The configuration and the trial index the recorder stored in the bag's metadata."""
        meta = mcap_metadata(self.path)
        self.config_yaml = meta.get(CONFIG_METADATA, {}).get(CONFIG_ATTACHMENT, "")
        try:
            config = yaml.safe_load(self.config_yaml) if self.config_yaml else {}
        except yaml.YAMLError as exc:
            raise BagError(f"{self.path}: stored configuration is not YAML: {exc}") from exc
        self.config: dict[str, Any] = config if isinstance(config, dict) else {}
        self.trial: int | None = None
        bag_trial = meta.get(BAG_METADATA, {}).get("trial")
        if bag_trial not in (None, "null"):
            self.trial = int(json.loads(bag_trial))

    def _read_events(self) -> int | None:
        """The events, the trial (if the metadata did not say) and its first start event:
        its log time kept, its ``start_ns`` returned (None without one)."""
        self.events: list[dict[str, Any]] = []
        self.event_log: list[int] = []
        for log_ns, msg in self.msgs(tp.EVENTS):
            try:
                ev = json.loads(msg.data)
            except json.JSONDecodeError:
                ev = None
            self.events.append(ev if isinstance(ev, dict)
                               else {"event": "invalid", "raw": str(msg.data)})
            self.event_log.append(log_ns)
        starts = [(e, ts) for e, ts in zip(map(event_from_dict, self.events), self.event_log,
                                           strict=True) if isinstance(e, Start)]
        if self.trial is None:
            self.trial = starts[0][0].trial if starts else trial_index_of(self.path)
        # the first start event of this trial (the manager repeats it until the plant is done)
        self.start_log: int | None = None
        for e, ts in starts:
            if e.trial == self.trial:
                self.start_log = ts
                return e.start_ns
        return None

    def _read_reference(self, start_ns_ev: int | None) -> None:
        """The trial's reference and grid: the reference stamped ``start_ns_ev`` (the start
        event's), or the last one without a start event."""
        refs = self.msgs(tp.REFERENCE)
        if not refs:
            raise BagError(f"{self.path}: no {tp.REFERENCE} message; the trial grid is unknown")
        ref_msg = refs[-1][1]
        if start_ns_ev is not None:
            match = [m for _, m in refs if stamp_ns(m.header.stamp) == start_ns_ev]
            if not match:
                raise BagError(f"{self.path}: no {tp.REFERENCE} stamped with the start event's "
                               f"start_ns {start_ns_ev}")
            ref_msg = match[-1]
        grid = _grid_of(self.config)
        (self.joints, self.start_ns, self.period_ns, self.q_des, self.qd_des,
         self.qdd_des) = _reference(ref_msg, grid)
        #: first sample of the trial's figures: after its run-up (``trial.run_up``)
        self.scored_from = grid[2] if grid is not None else 0
        self.n_samples, self.n = self.q_des.shape
        self.grid = _Grid(self.start_ns, self.period_ns, self.n_samples, self.joints)

    def msgs(self, topic: str) -> list[tuple[int, Any]]:
        """(log time, decoded message) of ``topic``, in log-time order ([] if not read)."""
        if topic not in self._decoded:
            ty = self.msgtypes.get(topic, "")
            self._decoded[topic] = [(ts, deserialize_cdr(self.typestore, d, ty))
                                    for ts, d in self.raw.get(topic, [])]
        return self._decoded[topic]

    def states(self, topic: str) -> _Stamped | None:
        """The per-sample arrays of a JointState topic, None if it was not read."""
        if topic not in self._states:
            ok = topic in self.raw and self.msgtypes.get(topic) == "sensor_msgs/msg/JointState"
            self._states[topic] = _read_joint_states(
                self.grid, topic, [m for _, m in self.msgs(topic)]) if ok else None
        return self._states[topic]

    def matrix(self, topic: str, *, after_start: bool, last: bool) -> FloatArray | None:
        """An (N, n) Float64MultiArray of ``topic``: the last received before the start
        event (``after_start=False``; else the first) or the last received after it."""
        items = self.msgs(topic)
        if not items:
            return None
        if self.start_log is not None:
            if after_start:
                items = [x for x in items if x[0] >= self.start_log]
            else:
                before = [x for x in items if x[0] <= self.start_log]
                items = before or items[:1]
        if not items:
            return None
        return _matrix(items[-1 if last else 0][1], self.n_samples, self.n, topic)

    def q(self) -> tuple[FloatArray, str]:
        """The positions the RMSE is of, and their topic (see :class:`TrialRecord`)."""
        traj = self.matrix(tp.TRUE_TRAJECTORY, after_start=True, last=True)
        if traj is not None:
            return traj, tp.TRUE_TRAJECTORY
        for topic in (TRUE_JOINT_STATES, tp.JOINT_STATES):
            st = self.states(topic)
            if st is not None and self.counts.get(topic, 0) > 0:
                if st.off_grid > int(st.seen.sum()):  # an arm's own stamps: onto the grid
                    return self.resampled(topic), topic
                return st.position, topic
        return np.full((self.n_samples, self.n), np.nan), tp.JOINT_STATES

    def resampled(self, topic: str, field: str = "position") -> FloatArray:
        """``field`` of a JointState topic stamped off the grid (a real arm's clock),
        interpolated onto it as the trajectory trials score them
        (:func:`ilc_ros.core.laws.reference_ilc.resample`)."""
        rows: dict[int, np.ndarray] = {}
        for _, msg in self.msgs(topic):
            try:
                pos = self.grid.jmap.take(list(msg.name), getattr(msg, field), field)
            except IlcError:
                continue
            rows.setdefault(stamp_ns(msg.header.stamp), np.asarray(pos, dtype=np.float64))
        stamps = np.array(sorted(rows), dtype=np.int64)
        gap = float(self.config.get("safety", {}).get("watchdog_timeout", 0.1))
        values = np.array([rows[t] for t in stamps.tolist()]).reshape(len(stamps), self.n)
        return resample(stamps, values, self.start_ns, self.period_ns, self.n_samples,
                        round(gap * 1e9))


def _jazzy() -> Any:
    return get_typestore(Stores.ROS2_JAZZY)
