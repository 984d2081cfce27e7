"""The protocol's vocabulary of actions: what the iteration manager's
:class:`~ilc_ros.core.protocol.sequencer.Sequencer` and the JointTrajectoryController trial
(:class:`~ilc_ros.core.protocol.jtc_trial.TrajectoryTrials`) ask their node to do, and the
sequencer's states, clock and run store. One vocabulary: a node carries out each kind the
same way whichever machine returned it."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Protocol

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.protocol.events import Event
from ilc_ros.core.protocol.jtc_plan import Points
from ilc_ros.core.trajectory import Knots

__all__ = ["State", "Clock", "SystemClock", "RunStore", "Send", "PublishPhase", "ResendReference",
           "CallReset", "Log", "Finish", "Action", "SendPoints", "BuildTrial", "SendTrial",
           "TrialResult", "TrialDone", "JtcAction"]


class State(Enum):
    """The sequencer's state between two of its calls."""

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

    def monotonic(self) -> float:
        """Seconds on a clock that never jumps [s]."""
        ...

    def perf(self) -> float:
        """Seconds on the finest clock [s]."""
        ...

    def wall_ns(self) -> int:
        """The wall clock [ns since the epoch]."""
        ...


class SystemClock:
    """The process's clocks, for :class:`Clock`."""

    monotonic = staticmethod(time.monotonic)
    perf = staticmethod(time.perf_counter)
    wall_ns = staticmethod(time.time_ns)


class RunStore(Protocol):
    """Where the run is written (``summary.json`` and ``memory/``)."""

    def save_memory(self, trial: int, memory: FloatArray) -> None:
        """Store the memory (N, n) that trial ``trial`` plays."""
        ...

    def add_trial(self, index: int, rmse: FloatArray, status: str, **fields: Any) -> None:
        """Record trial ``index``: its RMSE (n,) [rad], status and other fields."""
        ...

    def write(self, **fields: Any) -> None:
        """Rewrite the run's summary, setting top-level ``fields``."""
        ...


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
    """Log ``text`` at ``level``."""

    level: str  #: info, warn (at most once a second), error or fatal
    text: str


@dataclass(frozen=True)
class Finish:
    """The run is over: exit ``code`` (0, or 1 with ``reason``)."""

    code: int
    reason: str = ""


Action = Send | PublishPhase | ResendReference | CallReset | Log | Finish


# -- the JointTrajectoryController trial's own (core.protocol.jtc_trial) -------------------
@dataclass(frozen=True)
class SendPoints:
    """Send ``points`` to the controller now (a homing move, or a hold)."""

    points: Points


@dataclass(frozen=True)
class BuildTrial:
    """Build the trial's message from ``points`` now; :class:`SendTrial` sends it."""

    points: Points


@dataclass(frozen=True)
class SendTrial:
    """Send the built trial with ``header.stamp`` = ``stamp_ns`` [ns]."""

    stamp_ns: int


@dataclass(frozen=True)
class TrialDone:
    """A trial is over: store ``result`` and publish its next memory."""

    result: TrialResult


@dataclass
class TrialResult:
    """One finished trial: what the summary stores and the next memory."""

    index: int
    rmse: FloatArray
    max_error: FloatArray
    samples: int
    status: str
    memory_next: FloatArray
    extra: dict[str, Any] = field(default_factory=dict)


#: What :class:`~ilc_ros.core.protocol.jtc_trial.TrajectoryTrials` returns: the shared
#: actions above and its own.
JtcAction = Send | Log | PublishPhase | Finish | SendPoints | BuildTrial | SendTrial | TrialDone

