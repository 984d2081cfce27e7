"""What the iteration manager's :class:`~ilc_ros.core.protocol.sequencer.Sequencer` is given and
asks for: its states, its clock and run store, and the actions the node carries out."""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum
from typing import Any, Protocol

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.protocol.events import Event
from ilc_ros.core.trajectory import Knots

__all__ = ["State", "Clock", "SystemClock", "RunStore", "Send", "PublishPhase", "ResendReference",
           "CallReset", "Log", "Finish", "Action"]


class State(Enum):
    IDLE = "idle"  # the next phase is to be prepared
    PREPARING = "preparing"  # 'prepare' sent; waiting for every 'ready'
    RESETTING = "resetting"  # the simulated plant's reset is under way
    RUNNING = "running"  # 'start' sent; collecting positions
    LEARNING = "learning"  # 'end' sent; waiting for the ILC node's update
    RECORDING = "recording"  # waiting for the recorder's 'recorded'
    CLOSING = "closing"  # 'shutdown' sent; the node finishes shortly
    DONE = "done"  # finished (or failed): nothing more happens


class Clock(Protocol):
    """The time sources: ``monotonic`` [s] for timeouts, ``perf`` [s] for a trial's wall
    time, ``wall_ns`` [ns] for a real-time trial's start."""

    def monotonic(self) -> float: ...
    def perf(self) -> float: ...
    def wall_ns(self) -> int: ...


class SystemClock:
    """The process's clocks, for :class:`Clock`."""

    monotonic = staticmethod(time.monotonic)
    perf = staticmethod(time.perf_counter)
    wall_ns = staticmethod(time.time_ns)


class RunStore(Protocol):
    """Where the run is written (``summary.json`` and ``memory/``)."""

    def save_memory(self, trial: int, memory: FloatArray) -> None: ...
    def add_trial(self, trial: int, rmse: FloatArray, status: str, **fields: Any) -> None: ...
    def write(self, **fields: Any) -> None: ...


@dataclass(frozen=True)
class Send:
    """Publish the trial event ``event``."""

    event: Event


@dataclass(frozen=True)
class PublishPhase:
    """Publish the phase's reference (``knots`` stamped ``start_ns``) and its memory."""

    start_ns: int
    knots: Knots
    memory: FloatArray


@dataclass(frozen=True)
class ResendReference:
    """Publish the current phase's reference again."""


@dataclass(frozen=True)
class CallReset:
    """Call the simulated plant's reset service; answer with :meth:`Sequencer.on_reset`."""


@dataclass(frozen=True)
class Log:
    level: str  #: info, warn (at most once a second), error or fatal
    text: str


@dataclass(frozen=True)
class Finish:
    code: int


Action = Send | PublishPhase | ResendReference | CallReset | Log | Finish
