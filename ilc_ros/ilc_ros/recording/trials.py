"""The recorder's policy: which trial's bag is open, what goes in it, when it closes.

One bag per trial, ``<bags>/trial_XXXX``, opened on the trial's ``prepare`` (a hardware
homing move belongs to no trial) and closed once the trial has ended and all of it is in:
the ILC node's update (``/ilc/feedforward_next``) and every per-sample topic's
``n_samples`` messages, or :data:`GRACE` after the end at the latest (at once for an
aborted trial). Its ``recorded`` event follows. Log time is the receive time on the
experiment's clock (the latest ``/clock`` in lockstep, the wall clock otherwise);
publish time is the message's header stamp where it has one.

A bag that cannot be opened, written or finished (a full disk, mostly) stops the
recording, not the graph: the policy says so in one line (:class:`BagFailed`: the cause,
the bag, the trial), opens no more bags and answers no more ``prepare``. In place of the
answer the manager waits for, trial k's ``ready`` or its ``recorded`` (so never while k
runs), it sends a ``fault`` event from the recorder carrying that line, if the manager
waits for the recorder at all; the trial itself runs to its end and is scored and stored,
so ``--resume`` continues the run unchanged.

No ROS here: :class:`TrialBags` takes the typed events (:mod:`ilc_ros.transport.protocol`)
and the CDR bytes the recorder node takes off its subscriptions, writes through any
:class:`TrialBag` (the node's is :class:`~ilc_ros.recording.offload.OffloadedBag`), and
returns what the node publishes. Times are passed in: ``now`` [s] on a monotonic clock,
``wall_ns`` [ns] on the wall clock.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from operator import itemgetter
from pathlib import Path
from typing import Protocol

from ilc_ros.core.errors import IlcError
from ilc_ros.transport import topics
from ilc_ros.transport.cdr import cdr_stamp_ns
from ilc_ros.transport.protocol import (
    Abort,
    End,
    Event,
    Fault,
    Prepare,
    Ready,
    Recorded,
    Shutdown,
)

__all__ = ["GRACE", "PER_SAMPLE", "STAMPED", "BagFailed", "Outcome", "TrialBag", "TrialBags",
           "recorded_topics"]

#: After a trial's end, wait at most this long [s] for its update and for samples still
#: queued (the recorder may lag the graph); it closes as soon as all of them are in.
GRACE = 10.0
#: Topics with one message per sample: a trial's bag is whole with n_samples of each.
PER_SAMPLE = (topics.JOINT_STATES, topics.COMMANDS, topics.EFFORT_ID, topics.EFFORT_FB,
              topics.EFFORT_ILC, topics.CLOCK)
#: Types whose CDR starts with a stamp (Header or Clock): publish time = that stamp.
STAMPED = frozenset({"sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock",
                     "trajectory_msgs/msg/JointTrajectory"})


def recorded_topics(mode: str) -> dict[str, str]:
    """Topic -> type of what a trial bag holds in ``mode``: ``/clock`` in lockstep only,
    the simulated truth in simulation only."""
    return {t: topics.TOPIC_TYPES[t] for t in topics.RECORDED_TOPICS
            if not (t == topics.CLOCK and mode != "lockstep")
            and not (t == topics.TRUE_TRAJECTORY and mode == "hardware")}


class TrialBag(Protocol):
    """What :class:`TrialBags` needs of an open bag (``OffloadedBag``, ``TrialBagWriter``)."""

    path: Path
    counts: dict[str, int]  #: messages written per topic

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Queue one serialized message."""

    def flush(self) -> None:
        """Hand what is queued on (raises IlcError)."""

    def close(self) -> Path:
        """Finish the bag (raises IlcError)."""


@dataclass(frozen=True)
class BagFailed:
    """A bag could not be opened, written or finished: the recording stopped.

    ``why`` is the one line to log, e.g. ``recording stopped: no space left on device
    writing /run/bags/trial_0003 (trial 3); earlier trials' bags are intact``.
    """

    why: str


#: What the node does after an input: publish the event (``ready``, ``recorded``, the
#: ``fault`` that tells the manager the recording stopped) or log the failure.
Outcome = Ready | Recorded | Fault | BagFailed


class TrialBags:
    """The bags of one run, one trial at a time.

    Parameters
    ----------
    bags : Path
        Directory of the trial bags.
    recorded : mapping of str to str
        Topic -> type of what a bag holds (:func:`recorded_topics`).
    lockstep : bool
        Log times from ``/clock`` (lockstep) or the receive times.
    open_bag : callable (path, trial) -> TrialBag
        Opens a trial's bag (raises IlcError).
    node : str
        The recorder's name, for its ``ready``.
    waited : bool
        The manager waits for this recorder (``manager.wait_recorder``). Only then is its
        ``fault`` sent: to a manager that does not, a fault is a dead contributor's, and
        aborts the trial running then.
    """

    def __init__(self, bags: Path, recorded: Mapping[str, str], lockstep: bool,
                 open_bag: Callable[[Path, int], TrialBag], node: str,
                 waited: bool = True) -> None:
        self.bags, self.recorded, self.lockstep = bags, dict(recorded), lockstep
        self.open_bag, self.node, self.waited = open_bag, node, waited
        self.writer: TrialBag | None = None
        self.trial = -1  #: the trial prepared last
        self.n_samples = 0
        self.closing_at: float | None = None  #: when [s] the open bag closes, if decided
        self.ended = self.next_seen = False
        self.sim_now = 0  #: the latest /clock [ns]
        self.latest: dict[str, tuple[bytes, int, int]] = {}  #: latched topic -> last message
        self.dropped = 0  #: per-sample messages with no bag open
        self.failed: str | None = None  #: why the recording stopped (BagFailed's line)
        self.fault_sent = False

    @property
    def awaited(self) -> list[str]:
        """Topics whose publishers must be known before ``ready``: no first sample lost
        (the truth and the events are published after the trial's start)."""
        return [t for t in self.recorded if t not in (topics.TRUE_TRAJECTORY, topics.EVENTS)]

    def take(self, got: Iterable[tuple[int, str, bytes]], wall_ns: int,
             now: float) -> list[Outcome]:
        """Messages taken in bulk, ``(received [ns] or 0, topic, CDR)``: written in the
        order received (0: ``wall_ns``), then handed on."""
        if self.failed is not None:
            return []  # the recording stopped
        for received, topic, data in sorted(got, key=itemgetter(0)):
            self.message(topic, data, received or wall_ns, now)
        if self.writer is None:
            return []
        try:
            self.writer.flush()
        except IlcError as exc:  # the manager is told once the trial has ended
            return self._fail(str(exc), told_now=self.ended)
        return []

    def message(self, topic: str, data: bytes, received_ns: int, now: float) -> None:
        """One recorded message, received at ``received_ns`` [ns]."""
        stamp = cdr_stamp_ns(data) if self.recorded[topic] in STAMPED else None
        if topic == topics.CLOCK and stamp is not None:
            self.sim_now = stamp
        log = self.sim_now if self.lockstep else received_ns
        pub = log if stamp is None else stamp
        if topic in topics.LATCHED_TOPICS:
            self.latest[topic] = (data, log, pub)
        if self.writer is not None:
            self.writer.write(topic, data, log, pub)
            if topic == topics.FEEDFORWARD_NEXT:
                self.next_seen = True
            self._close_if_whole(now)
        elif topic not in topics.LATCHED_TOPICS:
            self.dropped += 1

    def event(self, ev: Event, now: float) -> list[Outcome]:
        """A trial event at ``now`` [s] (what came before it is :meth:`take` n already)."""
        out: list[Outcome] = []
        if isinstance(ev, Prepare) and not ev.homing and self.failed is None:
            if ev.trial != self.trial:
                out += self.close()
                if self.failed is None:  # (the last bag may have failed to close)
                    out += self._open(ev.trial)
                    self.n_samples = ev.n_samples
            if self.failed is None:
                out.append(Ready(self.trial, node=self.node))
        elif isinstance(ev, End) and ev.trial == self.trial and self.failed is not None:
            out += self._fault()  # the trial the recording stopped in is over
        elif isinstance(ev, End) and ev.trial == self.trial and self.writer is not None:
            # The update and the last samples may come before or after this event (no
            # order across topics): close when all are in, or after GRACE at the latest.
            self.ended = True
            if self.closing_at is None:
                self.closing_at = now + GRACE
            if ev.status == "aborted":
                self.closing_at = now
            self._close_if_whole(now)
        elif isinstance(ev, Abort) and self.writer is not None:
            self.closing_at = now
        elif isinstance(ev, Shutdown):
            out += self.close()
        return out

    def due(self, now: float) -> list[Outcome]:
        """The bag's closing time has come by ``now`` [s]: close it."""
        if self.writer is not None and self.closing_at is not None and now >= self.closing_at:
            return self.close()
        return []

    def close(self) -> list[Outcome]:
        """Finish the open bag, if any: its ``recorded``."""
        if self.writer is None:
            return []
        w, self.writer = self.writer, None
        try:
            w.close()
        except IlcError as exc:
            return self._fail(str(exc))
        return [Recorded(self.trial, path=str(w.path), counts=json.dumps(w.counts))]

    def _open(self, k: int) -> list[Outcome]:
        self.trial, self.ended, self.closing_at, self.next_seen = k, False, None, False
        try:
            self.writer = self.open_bag(self.bags / f"trial_{k:04d}", k)
        except IlcError as exc:
            return self._fail(str(exc))
        # The trial's latched inputs usually arrived before its prepare event.
        for topic in (topics.REFERENCE, topics.FEEDFORWARD):
            if topic in self.latest:
                self.writer.write(topic, *self.latest[topic])
        return []

    def _close_if_whole(self, now: float) -> None:
        if self.ended and self.next_seen and self._all_samples_in():
            self.closing_at = now

    def _all_samples_in(self) -> bool:
        counts = self.writer.counts if self.writer is not None else {}
        return all(counts.get(t, 0) >= self.n_samples for t in PER_SAMPLE if t in self.recorded)

    def stop(self, why: str) -> list[Outcome]:
        """Stop the recording after an error from outside the policy (``why``: its cause)."""
        return self._fail(why, told_now=self.ended)

    def _fail(self, why: str, told_now: bool = True) -> list[Outcome]:
        """The recording stops: its one line, and the manager's ``fault`` if it waits for
        an answer now (``told_now``; else at the trial's end)."""
        self.writer = None
        if self.failed is not None:
            return []
        where = f" (trial {self.trial})" if self.trial >= 0 else ""
        earlier = "; earlier trials' bags are intact" if self.trial > 0 else ""
        self.failed = f"recording stopped: {why}{where}{earlier}"
        return [BagFailed(self.failed), *(self._fault() if told_now else [])]

    def _fault(self) -> list[Outcome]:
        if self.failed is None or self.fault_sent or not self.waited:
            return []
        self.fault_sent = True
        return [Fault(self.trial, source=self.node, reason=self.failed)]
