"""The trial protocol's vocabulary: one frozen dataclass per event kind, and its JSON form.

The core's rules (the sequencer, the actions, the trial machines) speak these types;
:mod:`ilc_ros.transport.protocol` only carries them on ``/ilc/trial_events``. On the wire
an event is a ``std_msgs/String`` holding one JSON object (:func:`encode`),
``{"event": <kind>, "trial": <k>, ...}``; a field left at None is not written, so the
JSON is what the graph has always exchanged (and what bags hold). Kinds:

``prepare``    trial k is coming: the control grid and the CRC-32 of the memory to play
``ready``      a node has the reference (and feedforward) of trial k
``start``      the manager starts trial k
``started``    the simulated plant began trial k (the manager stops repeating ``start``)
``plant_done`` the simulated plant ran trial k's last sample; real-time timing fields
``end``        trial k is over: status, RMSE [rad], samples
``learned``    the ILC node published the law's update after trial k
``fault``      the mixer's watchdog dropped a contributor, or the recorder stopped
               (``source`` ``bag_recorder``: the disk refused its bag)
``recorded``   the recorder closed trial k's bag
``abort``      trial k is aborted
``shutdown``   the experiment is over; every node exits

No ROS here: :func:`ilc_ros.transport.protocol.to_msg` and ``parse_event`` build and
read the ROS message.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

__all__ = [
    "Event", "Prepare", "Ready", "Start", "Started", "PlantDone", "End", "Learned", "Fault",
    "Recorded", "Abort", "Shutdown", "Invalid", "decode", "encode", "event_from_dict",
]


@dataclass(frozen=True)
class Event:
    """Base of every trial event: its kind (``KIND``) and trial index."""

    KIND: ClassVar[str] = ""
    trial: int = -1

    def to_dict(self) -> dict[str, Any]:
        """The JSON object on the wire (None fields left out)."""
        out: dict[str, Any] = {"event": self.KIND, "trial": self.trial}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name != "trial" and v is not None:
                out[f.name] = v
        return out


@dataclass(frozen=True)
class Prepare(Event):
    """Trial ``trial`` is coming on the grid ``start_ns + i * period_ns``, i < n_samples."""

    KIND: ClassVar[str] = "prepare"
    start_ns: int = 0
    n_samples: int = 0
    period_ns: int = 0
    feedforward_crc: int = 0  #: CRC-32 of the memory to play (messages.array_crc)
    homing: bool = False  #: a hardware move to the first pose, no trial


@dataclass(frozen=True)
class Ready(Event):
    """A node is ready for trial ``trial`` (the plant, the recorder ...)."""

    KIND: ClassVar[str] = "ready"
    node: str = ""


@dataclass(frozen=True)
class Start(Event):
    """Trial ``trial`` runs on the grid ``start_ns + i * period_ns``, i < n_samples."""

    KIND: ClassVar[str] = "start"
    start_ns: int = 0
    n_samples: int = 0
    period_ns: int = 0

    @property
    def window(self) -> tuple[int, int]:
        """``[first, last + 1)`` stamps [ns] of the trial's grid samples."""
        return self.start_ns, self.start_ns + (self.n_samples - 1) * self.period_ns + 1


@dataclass(frozen=True)
class Started(Event):
    """The plant took the start: its first sample is out."""

    KIND: ClassVar[str] = "started"


@dataclass(frozen=True)
class PlantDone(Event):
    """The plant's last sample ran; ``stats`` are its real-time figures (flat on the wire)."""

    KIND: ClassVar[str] = "plant_done"
    status: str | None = None
    stats: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object on the wire, the figures flat beside the kind."""
        out: dict[str, Any] = {"event": self.KIND, "trial": self.trial}
        if self.status is not None:
            out["status"] = self.status
        return {**self.stats, **out}


@dataclass(frozen=True)
class End(Event):
    """Trial over: ``status`` is the monitor's verdict, ``learning`` (a resend while
    waiting for the update), ``homing`` (with ``settled``) or ``aborted``."""

    KIND: ClassVar[str] = "end"
    status: str | None = None
    rmse: list[float] | None = None  #: [rad] per joint
    samples: int | None = None
    settled: bool | None = None
    resend: bool | None = None


@dataclass(frozen=True)
class Learned(Event):
    """The ILC node computed trial ``trial``'s update (``crc`` of it)."""

    KIND: ClassVar[str] = "learned"
    crc: int = 0
    missing: int = 0


@dataclass(frozen=True)
class Fault(Event):
    """A contributor fell silent (the mixer's watchdog), or the recorder's writing stopped
    (``source="bag_recorder"``, sent in place of trial k's ``ready`` or ``recorded``)."""

    KIND: ClassVar[str] = "fault"
    source: str | None = None
    reason: str | None = None
    silent_ms: float = 0.0
    wall_ns: int | None = None


@dataclass(frozen=True)
class Recorded(Event):
    """The recorder closed trial ``trial``'s bag at ``path``."""

    KIND: ClassVar[str] = "recorded"
    path: str = ""
    counts: str = "{}"  #: JSON of the per-topic message counts


@dataclass(frozen=True)
class Abort(Event):
    """Trial aborted: by a node (``source``, the safety envelope, an ILC update) or the
    manager (no ``source``)."""

    KIND: ClassVar[str] = "abort"
    reason: str | None = None
    source: str | None = None
    homing: bool | None = None


@dataclass(frozen=True)
class Shutdown(Event):
    """The run is over: every node exits."""

    KIND: ClassVar[str] = "shutdown"


@dataclass(frozen=True)
class Invalid(Event):
    """What a message that holds no event parses to."""

    KIND: ClassVar[str] = "invalid"
    raw: str | None = None


_KINDS: dict[str, type[Event]] = {c.KIND: c for c in (
    Prepare, Ready, Start, Started, PlantDone, End, Learned, Fault, Recorded, Abort, Shutdown)}


def event_from_dict(doc: Any) -> Event:
    """The event of a decoded JSON object; :class:`Invalid` when it is none.

    Fields a kind does not know are kept only by ``plant_done`` (its stats); a field
    of the wrong type makes the whole event invalid rather than half-read.
    """
    if not isinstance(doc, dict) or doc.get("event") not in _KINDS:
        return Invalid(raw=json.dumps(doc) if isinstance(doc, dict) else str(doc))
    cls = _KINDS[doc["event"]]
    known = {f.name: f for f in fields(cls)}
    kw: dict[str, Any] = {}
    try:
        for name, value in doc.items():
            if name == "event":
                continue
            f = known.get(name)
            if f is None:
                continue
            kw[name] = _coerce(str(f.type), value)
        if cls is PlantDone:
            kw["stats"] = {k: v for k, v in doc.items() if k not in ("event", "trial", "status")}
        return cls(**kw)
    except (TypeError, ValueError):
        return Invalid(raw=json.dumps(doc))


def _coerce(kind: str, value: Any) -> Any:
    """``value`` as the field type named ``kind`` (None kept where the type allows it)."""
    if value is None and "None" in kind:
        return None
    if kind.startswith("int"):
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or int(value) != value:
            raise ValueError(f"not an integer: {value!r}")
        return int(value)
    if kind.startswith("float"):
        return float(value)
    if kind.startswith("bool"):
        return bool(value)
    if kind.startswith("str"):
        return str(value)
    if kind.startswith("list"):
        return [float(x) for x in value]
    return value


def encode(event: Event) -> str:
    """``event`` as its JSON text on the wire."""
    return json.dumps(event.to_dict())


def decode(data: Any) -> Event:
    """The event of a JSON text; :class:`Invalid` if it holds none."""
    try:
        doc = json.loads(data)
    except (ValueError, TypeError):
        return Invalid(raw=str(data))
    return event_from_dict(doc)
