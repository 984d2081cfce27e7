"""Read a trial bag back into numpy arrays on the trial's time grid (no ROS needed).

Conventions (:mod:`ilc_ros.topics`, ARCHITECTURE §2):

- ``/ilc/reference`` (JointTrajectory) defines the grid: ``header.stamp`` = trial start
  ``start_ns``; point ``i`` has ``time_from_start = i * period_ns`` and holds q_d, q̇_d, q̈_d
  at sample ``i``; ``N`` = number of points; its ``joint_names`` fix the joint order.
- A stamped message (JointState) belongs to sample ``i = (stamp - start_ns) // period_ns``
  when the stamp lies exactly on the grid and ``0 <= i < N``; joints are matched by name.
- ``/ilc/feedforward`` and ``/ilc/feedforward_next`` (Float64MultiArray) hold an (N, n)
  row-major array with layout ``[samples N, joints n]`` in the reference's joint order.
- ``/ilc/trial_events`` (String) holds one JSON object per message.

Messages are decoded with rosbags' CDR deserializer and the bag's own message definitions
(whose RIHS01 hashes rosbags checks against ``metadata.yaml``), through
:func:`deserialize_cdr`, which accepts slack bytes after the message:
``rclpy.serialization.serialize_message`` (rmw_fastrtps' ``rmw_serialize``) returns the
*estimated* size, 8 bytes more than the data for a JointState with empty arrays and 12 per
trajectory point, and rosbags' ``Typestore.deserialize_cdr`` rejects more than 3.
"""

from __future__ import annotations

import json
import re
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from ilc_ros import topics as tp
from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcError
from ilc_ros.core.metrics import rmse
from ilc_ros.core.reference_ilc import resample
from ilc_ros.core.trajectory import Knots, ReferenceTable
from ilc_ros.recording.writer import (
    BAG_METADATA,
    CONFIG_ATTACHMENT,
    CONFIG_METADATA,
    BagError,
    _has_footer,
    _scan,
    bag_status,
    mcap_file,
)

__all__ = [
    "TrialRecord",
    "read_trial_bag",
    "rmse_from_bag",
    "list_trial_bags",
    "read_config_yaml",
    "trial_index_of",
    "RMSE_TOPICS",
    "TRUE_JOINT_STATES",
    "summary_rmse",
    "deserialize_cdr",
]

#: per-sample true plant state (sensor_msgs/JointState); older graphs published it, the
#: reader still takes q from it when a bag has no /sim/true_trajectory
TRUE_JOINT_STATES = "/sim/true_joint_states"
#: the topics :func:`rmse_from_bag` needs (besides the reference and events)
RMSE_TOPICS = (tp.TRUE_TRAJECTORY, TRUE_JOINT_STATES, tp.JOINT_STATES)
_TRIAL_DIR = re.compile(r"^trial_(\d+)$")


@dataclass
class TrialRecord:
    """One trial read back from its bag, on the trial's time grid.

    Arrays are float64; a sample with no message is NaN (see :attr:`missing`).

    Attributes
    ----------
    path : Path
        The bag directory.
    status : str
        :func:`~ilc_ros.recording.writer.bag_status` of the bag (``complete`` or
        ``incomplete``).
    trial : int or None
        Trial index (from the bag, else the start event, else the directory name).
    joints : list of str
        Joint names, in the reference's order (the column order of every (N, n) array).
    start_ns : int
        Trial start [ns] (the reference's ``header.stamp``).
    period_ns : int
        Control period [ns].
    t : (N,) ndarray [s]
        ``i * period_ns * 1e-9``.
    q_des, qd_des, qdd_des : (N, n) ndarray [rad, rad/s, rad/s²]
        The desired trajectory from ``/ilc/reference``.
    q : (N, n) ndarray [rad]
        The joint positions the RMSE is taken of, as the runner takes them: the plant's true
        positions, ``/sim/true_trajectory`` (the (N, n) matrix the plant publishes after the
        trial: the last one received after the start event) or else
        ``/sim/true_joint_states``; else the measured ``/joint_states`` (hardware).
        :attr:`q_source` says which.
    q_source : str
    q_meas, qd_meas : (N, n) ndarray [rad, rad/s]
        ``/joint_states`` position and velocity (the measurement the controllers saw).
    tau_id, tau_fb, tau_ilc : (N, n) ndarray [N·m]
        The ``/ilc/effort/*`` contributions per sample.
    tau_total : (N, n) ndarray [N·m] or None
        ``/ilc/effort/total`` (the mixer's saturated command); None if not in the bag.
    commands : (M, n) ndarray [N·m]
        ``/effort_controller/commands`` in receive order (unstamped, so not on the grid).
    commands_log_ns : (M,) ndarray of int64 [ns]
        Their receive times.
    feedforward_used : (N, n) ndarray [N·m] or None
        ``/ilc/feedforward``: the memory played in this trial (the last one received
        before the trial's start event, else the first one).
    feedforward_next : (N, n) ndarray [N·m] or None
        ``/ilc/feedforward_next``: the memory the law computed after this trial (the last
        one received after the start event).
    events : list of dict
        ``/ilc/trial_events`` in receive order.
    config : dict
        The experiment configuration stored in the bag ({} if none).
    config_yaml : str
    message_counts : dict of str to int
        Messages per topic in the bag.
    missing : dict of str to int
        Per grid topic (and the :attr:`q` source), samples ``0..N-1`` without a message.
    off_grid : dict of str to int
        Per grid topic, messages whose stamp is not on the grid or outside ``0..N-1``.
    duplicates : dict of str to int
        Per grid topic, messages for a sample that already had one (the first one
        wins: a foreign publisher copying a sample's stamp comes after it).
    malformed : dict of str to int
        Per topic, messages skipped as a node would reject them: a configured joint
        missing, a field's length unlike the names', a non-finite value (what a fuzzer
        or a foreign publisher on the topic leaves in a bag).
    """

    path: Path
    status: str
    trial: int | None
    joints: list[str]
    start_ns: int
    period_ns: int
    t: FloatArray
    q_des: FloatArray
    qd_des: FloatArray
    qdd_des: FloatArray
    q: FloatArray
    q_source: str
    q_meas: FloatArray
    qd_meas: FloatArray
    tau_id: FloatArray
    tau_fb: FloatArray
    tau_ilc: FloatArray
    tau_total: FloatArray | None
    commands: FloatArray
    commands_log_ns: np.ndarray
    feedforward_used: FloatArray | None
    feedforward_next: FloatArray | None
    events: list[dict[str, Any]]
    config: dict[str, Any]
    config_yaml: str
    message_counts: dict[str, int]
    missing: dict[str, int] = field(default_factory=dict)
    off_grid: dict[str, int] = field(default_factory=dict)
    duplicates: dict[str, int] = field(default_factory=dict)
    malformed: dict[str, int] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """N, the number of reference points."""
        return int(self.q_des.shape[0])

    @property
    def n_joints(self) -> int:
        """n, the number of joints."""
        return len(self.joints)

    def rmse(self) -> FloatArray:
        """Per-joint RMSE of :attr:`q` against :attr:`q_des`, (n,) [rad].

        :func:`ilc_ros.core.metrics.rmse` over samples 0..N-1, leaving out samples without
        a position (none in a complete trial), as the iteration manager does.
        """
        return _rmse_present(self.q_des, self.q)


# -- helpers -----------------------------------------------------------------------------------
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


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def trial_index_of(path: Path) -> int | None:
    """The index in a ``trial_XXXX`` directory name, or None."""
    m = _TRIAL_DIR.match(Path(path).name)
    return int(m.group(1)) if m else None


def list_trial_bags(run_dir: Path) -> list[Path]:
    """The trial bag directories of a run, ``RUN_DIR/bags/trial_XXXX``, by trial index.

    Parameters
    ----------
    run_dir : Path
        A run directory (as ``run_experiment.py --out`` writes it).

    Returns
    -------
    list of Path
        Every ``trial_XXXX`` directory, whatever its state (see
        :func:`~ilc_ros.recording.writer.bag_status`); empty if there is no ``bags/``.
    """
    bags = Path(run_dir) / "bags"
    if not bags.is_dir():
        return []
    found = [p for p in bags.iterdir() if p.is_dir() and _TRIAL_DIR.match(p.name)]
    return sorted(found, key=lambda p: (trial_index_of(p), p.name))


def _mcap_metadata(path: Path) -> dict[str, dict[str, str]]:
    """The MCAP metadata records of a bag by name; the config attachment as a fallback.

    Works on an interrupted file too (read front to back, up to where it is cut).
    """
    f = mcap_file(path)
    if _has_footer(f):
        with f.open("rb") as fh:
            reader = make_reader(fh)
            records = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
            attachments = [(a.name, bytes(a.data)) for a in reader.iter_attachments()]
    else:
        scan = _scan(f)
        records = [(m.name, dict(m.metadata)) for m in scan.metadata]
        attachments = [(a.name, bytes(a.data)) for a in scan.attachments]
    out = dict(records)
    if CONFIG_METADATA not in out:
        for name, data in attachments:
            if name == CONFIG_ATTACHMENT:
                out[CONFIG_METADATA] = {CONFIG_ATTACHMENT: data.decode()}
                break
    return out


def read_config_yaml(path: Path) -> str:
    """The experiment configuration text stored in a bag (metadata record or attachment).

    Raises
    ------
    BagError
        The bag holds no configuration.
    """
    meta = _mcap_metadata(Path(path))
    try:
        return meta[CONFIG_METADATA][CONFIG_ATTACHMENT]
    except KeyError:
        raise BagError(f"{path}: no {CONFIG_METADATA} record or {CONFIG_ATTACHMENT}") from None


class _Grid:
    """Maps stamped messages to samples and joint names to columns."""

    def __init__(self, start_ns: int, period_ns: int, n_samples: int, joints: list[str]) -> None:
        self.start_ns = start_ns
        self.period_ns = period_ns
        self.n_samples = n_samples
        self.joints = joints
        self._cols: dict[tuple[str, ...], np.ndarray] = {}

    def sample(self, stamp_ns: int) -> int | None:
        d = stamp_ns - self.start_ns
        i, r = divmod(d, self.period_ns)
        if r or not 0 <= i < self.n_samples:
            return None
        return i

    def columns(self, names: list[str], topic: str) -> np.ndarray:
        key = tuple(names)
        cols = self._cols.get(key)
        if cols is None:
            pos = {nm: k for k, nm in enumerate(names)}
            absent = [j for j in self.joints if j not in pos]
            if absent:
                raise BagError(f"{topic}: joints {absent} missing (message has {names})")
            cols = np.array([pos[j] for j in self.joints], dtype=np.intp)
            self._cols[key] = cols
        return cols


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
        i = grid.sample(_stamp_ns(msg.header.stamp))
        if i is None:
            out.off_grid += 1
            continue
        try:
            cols = grid.columns(list(msg.name), topic)
        except BagError:
            out.malformed += 1
            continue
        fields = [np.asarray(src, dtype=np.float64) for src in
                  (msg.position, msg.velocity, msg.effort)]
        if any(len(f) and (len(f) != len(msg.name) or not np.all(np.isfinite(f)))
               for f in fields):
            out.malformed += 1
            continue
        if out.seen[i]:
            out.duplicates += 1
            continue
        out.seen[i] = True
        for dst, f in zip((out.position, out.velocity, out.effort), fields, strict=True):
            if len(f):
                dst[i] = f[cols]
    return out


def _reference(msg: Any, grid: tuple[int, int] | None
               ) -> tuple[list[str], int, int, np.ndarray, np.ndarray, np.ndarray]:
    """Joints, start, period and the reference on the control grid.

    ``/ilc/reference`` carries knots; ``grid = (n_samples, period_ns)`` (from the bag's
    configuration) says where the control samples lie, and the table is built with the
    same :meth:`ReferenceTable.from_knots` the runner used, so it is bit-identical. Without
    a grid the points themselves must be the grid (uniform, from 0).
    """
    joints = [str(j) for j in msg.joint_names]
    pts = msg.points
    n_k, n = len(pts), len(joints)
    if n == 0 or n_k < 2:
        raise BagError(f"{tp.REFERENCE}: needs joints and >= 2 points, has {n} and {n_k}")
    t_ns = np.array([_stamp_ns(p.time_from_start) for p in pts], dtype=np.int64)
    if t_ns[0] != 0 or np.any(np.diff(t_ns) <= 0):
        raise BagError(f"{tp.REFERENCE}: point times must start at 0 and increase")
    q = np.empty((n_k, n))
    qd = np.empty((n_k, n))
    qdd = np.empty((n_k, n))
    for i, p in enumerate(pts):
        for dst, src, what in ((q, p.positions, "positions"), (qd, p.velocities, "velocities"),
                               (qdd, p.accelerations, "accelerations")):
            if len(src) != n:
                raise BagError(f"{tp.REFERENCE}: point {i} has {len(src)} {what} for {n} joints")
            dst[i] = src
    start = _stamp_ns(msg.header.stamp)
    uniform = bool(np.all(t_ns == np.arange(n_k) * t_ns[1]))
    if grid is None or (uniform and int(t_ns[1]) == grid[1]):  # points on the control grid
        period = int(t_ns[1])
        if not uniform:
            raise BagError(f"{tp.REFERENCE}: points are not a uniform grid and the bag has no "
                           "trial configuration to say where the samples lie")
        return joints, start, period, q, qd, qdd
    n_s, period = grid
    try:
        table = ReferenceTable.from_knots(Knots(t_ns, q, qd, qdd), n_s, period)
    except IlcError as exc:
        raise BagError(f"{tp.REFERENCE}: {exc}") from exc
    return joints, start, period, table.q, table.qd, table.qdd


def _grid_of(config: dict[str, Any]) -> tuple[int, int] | None:
    """``(n_samples, period_ns)`` of a trial from its configuration, as Experiment forms them."""
    try:
        rate = float(config["trial"]["rate"])
        duration = float(config["trial"]["duration"])
    except (KeyError, TypeError, ValueError):
        return None
    return round(duration * rate), round(1e9 / rate)


def _matrix(msg: Any, n_s: int, n: int, topic: str) -> np.ndarray:
    dims = list(msg.layout.dim)
    data = np.asarray(msg.data, dtype=np.float64)
    shape = tuple(int(d.size) for d in dims)
    labels = [str(d.label) for d in dims]
    if len(dims) != 2 or shape != (n_s, n) or data.size != n_s * n:
        raise BagError(f"{topic}: layout {labels} {shape} with {data.size} values, expected "
                       f"['samples', 'joints'] ({n_s}, {n})")
    if labels != ["samples", "joints"]:
        raise BagError(f"{topic}: layout labels {labels}, expected ['samples', 'joints']")
    off = int(msg.layout.data_offset)
    return np.ascontiguousarray(data[off:off + n_s * n].reshape(n_s, n))


def _rmse_present(q_des: FloatArray, q: FloatArray) -> FloatArray:
    """RMSE over the samples that have a position, as the iteration manager computes it."""
    got = ~np.isnan(q[:, 0])
    if got.all():
        return rmse(q_des, q)
    if not got.any():
        return np.full(q_des.shape[1], np.nan)
    return rmse(q_des[got], q[got])


# -- the reader --------------------------------------------------------------------------------
class _Bag:
    """One open trial bag: raw messages of the wanted topics, decoded on first use."""

    def __init__(self, path: Path, want: Collection[str] | None) -> None:
        self.path = Path(path)
        self.status = bag_status(self.path)
        if self.status == "interrupted":
            raise BagError(f"{self.path}: interrupted recording (no metadata.yaml or footer); "
                           "run recover_bag() first")
        if self.status in ("writing", "missing"):
            raise BagError(f"{self.path}: bag {self.status}")
        wanted = None if want is None else set(want) | {tp.REFERENCE, tp.EVENTS}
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
        self._decoded: dict[str, list[tuple[int, Any]]] = {}
        self._states: dict[str, _Stamped | None] = {}

        meta = _mcap_metadata(self.path)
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
        if self.trial is None:
            self.trial = next((int(e["trial"]) for e in self.events if e.get("event") == "start"
                               and isinstance(e.get("trial"), int)), trial_index_of(self.path))
        # the first start event of this trial (the manager repeats it until the plant is done)
        self.start_log: int | None = None
        start_ns_ev: int | None = None
        for e, ts in zip(self.events, self.event_log, strict=True):
            if e.get("event") == "start" and e.get("trial", self.trial) == self.trial:
                self.start_log = ts
                start_ns_ev = int(e["start_ns"]) if "start_ns" in e else None
                break

        refs = self.msgs(tp.REFERENCE)
        if not refs:
            raise BagError(f"{self.path}: no {tp.REFERENCE} message; the trial grid is unknown")
        ref_msg = refs[-1][1]
        if start_ns_ev is not None:
            match = [m for _, m in refs if _stamp_ns(m.header.stamp) == start_ns_ev]
            if not match:
                raise BagError(f"{self.path}: no {tp.REFERENCE} stamped with the start event's "
                               f"start_ns {start_ns_ev}")
            ref_msg = match[-1]
        (self.joints, self.start_ns, self.period_ns, self.q_des, self.qd_des,
         self.qdd_des) = _reference(ref_msg, _grid_of(self.config))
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

    def resampled(self, topic: str) -> FloatArray:
        """Positions of a JointState topic stamped off the grid (a real arm's clock),
        interpolated onto it as the trajectory trials score them
        (:func:`ilc_ros.core.reference_ilc.resample`)."""
        rows: dict[int, np.ndarray] = {}
        for _, msg in self.msgs(topic):
            try:
                cols = self.grid.columns(list(msg.name), topic)
            except BagError:
                continue
            pos = np.asarray(msg.position, dtype=np.float64)
            if len(pos) == len(msg.name) and np.all(np.isfinite(pos)):
                rows.setdefault(_stamp_ns(msg.header.stamp), pos[cols])
        stamps = np.array(sorted(rows), dtype=np.int64)
        gap = float(self.config.get("safety", {}).get("watchdog_timeout", 0.1))
        return resample(stamps, np.array([rows[t] for t in stamps.tolist()]).reshape(
            len(stamps), self.n), self.start_ns, self.period_ns, self.n_samples,
            round(gap * 1e9))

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


def _jazzy() -> Any:
    return get_typestore(Stores.ROS2_JAZZY)


def read_trial_bag(path: Path, topics: Collection[str] | None = None) -> TrialRecord:
    """Read one trial bag into a :class:`TrialRecord`.

    Parameters
    ----------
    path : Path
        A bag directory whose status is ``complete`` or ``incomplete`` (recovered).
    topics : Collection[str] or None
        Decode only these topics (the reference and the events always); the arrays of the
        others are NaN (``None`` for the optional ones). ``None`` decodes all.

    Returns
    -------
    TrialRecord

    Raises
    ------
    BagError
        The bag is interrupted (run :func:`~ilc_ros.recording.writer.recover_bag`), being
        written, missing, has no reference, or breaks the topic conventions.
    """
    bag = _Bag(Path(path), topics)
    n_s, n = bag.n_samples, bag.n
    missing: dict[str, int] = {}
    off_grid: dict[str, int] = {}
    dups: dict[str, int] = {}
    malformed: dict[str, int] = {}

    def field_of(topic: str, attr: str) -> FloatArray:
        st = bag.states(topic)
        if st is None:
            missing[topic] = n_s
            return np.full((n_s, n), np.nan)
        missing[topic] = int(n_s - st.seen.sum())
        off_grid[topic] = st.off_grid
        dups[topic] = st.duplicates
        malformed[topic] = st.malformed
        return np.asarray(getattr(st, attr))

    q, q_source = bag.q()
    if q_source != tp.TRUE_TRAJECTORY:
        field_of(q_source, "position")  # its counts
    else:
        missing[q_source] = int(np.isnan(q[:, 0]).sum())
    cmd_msgs = [(ts, m) for ts, m in bag.msgs(tp.COMMANDS)
                if len(m.data) == n and np.all(np.isfinite(np.asarray(m.data)))]
    malformed[tp.COMMANDS] = len(bag.msgs(tp.COMMANDS)) - len(cmd_msgs)
    commands = np.full((len(cmd_msgs), n), np.nan)
    for k, (_, m) in enumerate(cmd_msgs):
        commands[k] = m.data
    has_total = bag.counts.get(tp.EFFORT_TOTAL, 0) > 0 and bag.states(tp.EFFORT_TOTAL) is not None
    return TrialRecord(
        path=bag.path, status=bag.status, trial=bag.trial, joints=bag.joints,
        start_ns=bag.start_ns, period_ns=bag.period_ns,
        t=np.asarray(np.arange(n_s, dtype=np.int64) * bag.period_ns * 1e-9, dtype=np.float64),
        q_des=bag.q_des, qd_des=bag.qd_des, qdd_des=bag.qdd_des, q=q, q_source=q_source,
        q_meas=field_of(tp.JOINT_STATES, "position"),
        qd_meas=field_of(tp.JOINT_STATES, "velocity"),
        tau_id=field_of(tp.EFFORT_ID, "effort"), tau_fb=field_of(tp.EFFORT_FB, "effort"),
        tau_ilc=field_of(tp.EFFORT_ILC, "effort"),
        tau_total=field_of(tp.EFFORT_TOTAL, "effort") if has_total else None,
        commands=commands,
        commands_log_ns=np.array([ts for ts, _ in cmd_msgs], dtype=np.int64),
        feedforward_used=bag.matrix(tp.FEEDFORWARD, after_start=False, last=True),
        feedforward_next=bag.matrix(tp.FEEDFORWARD_NEXT, after_start=True, last=True),
        events=bag.events, config=bag.config, config_yaml=bag.config_yaml,
        message_counts=dict(bag.counts), missing=missing, off_grid=off_grid, duplicates=dups,
        malformed=malformed,
    )


def rmse_from_bag(path: Path) -> FloatArray:
    """Per-joint RMSE of a trial recomputed from its bag alone, as the runner computes it.

    ``ilc_ros.core.metrics.rmse(q_des, q)`` over samples 0..N-1 (N = reference points),
    with q_des from ``/ilc/reference`` and q the plant's true positions
    (``/sim/true_trajectory``, else ``/sim/true_joint_states``), else the measured
    ``/joint_states`` (hardware); the float64 values of the messages, unchanged. Samples
    without a position are left out, as the iteration manager does.

    Parameters
    ----------
    path : Path
        A trial bag directory.

    Returns
    -------
    (n,) ndarray [rad]
        In the reference's joint order; NaN if no sample has a position.
    """
    bag = _Bag(Path(path), (tp.TRUE_TRAJECTORY,))  # sim runs: one message holds all of q
    q, source = bag.q()
    if source != tp.TRUE_TRAJECTORY:
        bag = _Bag(Path(path), RMSE_TOPICS)
        q, _ = bag.q()
    return _rmse_present(bag.q_des, q)


def summary_rmse(run_dir: Path) -> Mapping[int, FloatArray]:
    """Per-trial RMSE stored in ``RUN_DIR/summary.json`` (for cross-checks), {} if none."""
    f = Path(run_dir) / "summary.json"
    if not f.is_file():
        return {}
    try:
        doc = json.loads(f.read_text())
        return {int(t["index"]): np.asarray(t["rmse"], dtype=np.float64)
                for t in doc.get("trials", [])}
    except (json.JSONDecodeError, KeyError, TypeError, ValueError):
        return {}
