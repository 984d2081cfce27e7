"""A trial's time grid: the one stamp -> sample mapping, the feedforward pacer, the handshake.

Every place that turns a stamp [ns] into a sample index calls :func:`locate` (or
:func:`grid_index`, its on-grid form): the controller nodes, the plant's timing records,
the hardware scoring and the bag reader. A trial's grid is ``start_ns + i * period_ns``
for ``0 <= i < n_samples``; a stamp between grid points (hardware at another rate) lies
``frac`` of a period past sample ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.trajectory import Knots, ReferenceTable

__all__ = [
    "locate", "grid_index", "nearest_index", "interpolate", "TrialClock", "FeedforwardPacer",
    "Announcement", "Handshake", "unmatched",
]


def locate(ns: int, start_ns: int, period_ns: int, n_samples: int) -> tuple[int, float] | None:
    """``(i, frac)``: the stamp ``ns`` lies ``frac`` of a period past grid sample ``i``.

    Parameters
    ----------
    ns, start_ns, period_ns : int [ns]
        The stamp, sample 0's stamp, the grid spacing.
    n_samples : int
        Samples on the grid, N.

    Returns
    -------
    (int, float) or None
        None outside ``[start_ns, start_ns + (N - 1) period_ns]``. On the grid ``frac``
        is exactly 0.0, so tables are used row by row, bit-identically to the offline loop.
    """
    dt = ns - start_ns
    if dt < 0:
        return None
    i, rem = divmod(dt, period_ns)
    if i >= n_samples or (i == n_samples - 1 and rem):
        return None
    return int(i), rem / period_ns


def grid_index(ns: int, start_ns: int, period_ns: int, n_samples: int) -> int:
    """Index of the grid sample stamped exactly ``ns`` [ns]; -1 when no sample is."""
    loc = locate(ns, start_ns, period_ns, n_samples)
    return loc[0] if loc is not None and loc[1] == 0.0 else -1


def nearest_index(loc: tuple[int, float], n_samples: int) -> int:
    """The grid sample nearest a located stamp (an off-grid rate's sample -> a row)."""
    i, frac = loc
    return min(i + (1 if frac >= 0.5 else 0), n_samples - 1)


def interpolate(table: FloatArray, i: int, frac: float) -> FloatArray:
    """Row ``i`` of ``table`` (N, n), linearly interpolated ``frac`` towards row ``i + 1``."""
    if frac == 0.0:
        return np.asarray(table[i])
    return np.asarray(table[i] + frac * (table[i + 1] - table[i]))


@dataclass
class TrialClock:
    """One trial's grid and reference.

    Attributes
    ----------
    trial : int
    start_ns : int
        Stamp of sample 0 [ns].
    period_ns : int
        Grid spacing [ns].
    ref : ReferenceTable
        Desired trajectory on the grid (N, n).
    """

    trial: int
    start_ns: int
    period_ns: int
    ref: ReferenceTable

    @property
    def n_samples(self) -> int:
        """Samples on the grid, N."""
        return int(self.ref.q.shape[0])

    def locate(self, ns: int) -> tuple[int, float] | None:
        """:func:`locate` on this trial's grid."""
        return locate(ns, self.start_ns, self.period_ns, self.n_samples)

    def row(self, table: FloatArray, i: int, frac: float) -> FloatArray:
        """:func:`interpolate`: row ``i`` of ``table`` (N, n), ``frac`` towards ``i + 1``."""
        return interpolate(table, i, frac)

    def matches(self, trial: int, start_ns: int) -> bool:
        """Whether a ``prepare`` for ``trial`` starting at ``start_ns`` announces this one."""
        return trial == self.trial and start_ns == self.start_ns

    def time(self, ns: int) -> float:
        """Trial time of a stamp [s], as the offline loop forms it."""
        return (ns - self.start_ns) * 1e-9


class FeedforwardPacer:
    """Which grid stamps a feedforward node (ID, ILC) answers for one ``/joint_states``.

    Feedforward depends on trial time only, so on the simulated grid (``ahead``) a node
    answers the *next* sample as soon as one arrives: only PD and the mixer then stand
    between a sample and its command. Sample 0 is answered at ``start``, and again only
    when the plant resends it (its first answer went out before the mixer had matched).
    A sample further ahead than the one answered (the real-time plant skips the samples
    a stall made it miss, or a trial's first samples were lost) is answered itself as
    well. A stamp not newer than the last one seen (a repeat, a stamp going backwards, a
    malformed message's) asks for nothing: a bad stream cannot make it publish more than
    two answers a message.

    Parameters
    ----------
    ahead : bool
        Answer one period ahead (the simulated grid) or the sample itself (hardware,
        whose stamps are not on a known grid).
    """

    def __init__(self, ahead: bool) -> None:
        self.ahead = ahead
        self.last_ns = -1
        self.first_seen = 0

    def started(self, start_ns: int) -> None:
        """A trial's ``start`` (sample 0 stamped ``start_ns`` [ns]): sample 0 is answered.

        Events and samples come from different writers, in no set order: sample 0 can
        arrive before ``start`` (seen in a loaded separate-layout run). What was answered
        for it then may have gone out before the mixer matched this node, so it is
        forgotten: the next sample is answered itself as well, and a resent sample 0
        counts as resent.
        """
        self.first_seen = 1 if self.last_ns >= start_ns else 0
        self.last_ns = -1

    def targets(self, tr: TrialClock, ns: int) -> list[int]:
        """Stamps [ns] to answer for a sample stamped ``ns``, each inside the trial."""
        out: list[int] = []
        resent = False
        if self.ahead and ns == tr.start_ns:
            self.first_seen += 1
            resent = self.first_seen > 1
            if resent:
                out.append(ns)
        if ns <= self.last_ns and not resent:
            return out
        if self.ahead:
            # Answered already: one past the last sample seen this trial, else sample 0 (at
            # 'start'). Anything beyond was skipped to (or the first samples were lost).
            covered = self.last_ns + tr.period_ns if self.last_ns >= tr.start_ns \
                else tr.start_ns
            if ns > covered and tr.locate(ns) is not None:
                out.append(ns)
        self.last_ns = max(self.last_ns, ns)
        t = ns + (tr.period_ns if self.ahead else 0)
        if tr.locate(t) is not None:
            out.append(t)
        return out


def unmatched(links: list[tuple[str, int, int]]) -> list[str]:
    """The per-sample links not connected yet: ``(name, matched, needed)`` -> descriptions.

    ``ready`` says the node heard the ``prepare``: the events topic is connected. The
    per-sample topics are matched endpoint by endpoint, each in its own time (seconds
    apart on a loaded machine, measured), and a volatile writer delivers nothing to a
    reader it has not matched: a sample, contribution or command lost at a trial's start
    is never sent again (only sample 0 is, and the mixer does not repeat a command). So
    a node is ready only when each of its per-sample publishers has matched its readers
    and each per-sample subscription its writers.
    """
    return [f"{name} ({have} of {need})" for name, have, need in links if have < need]


class Announcement(Protocol):
    """What a ``prepare`` announces (``transport.protocol.Prepare`` is one)."""

    @property
    def trial(self) -> int:
        """Trial index."""

    @property
    def start_ns(self) -> int:
        """Stamp of sample 0 [ns]."""

    @property
    def n_samples(self) -> int:
        """Samples on the grid."""

    @property
    def period_ns(self) -> int:
        """Grid spacing [ns]."""


class Handshake:
    """The ``prepare`` -> ``ready`` handshake of a node that follows the manager's trials.

    The node keeps the latest (latched) reference and the pending ``prepare``; once both
    describe the same trial (the reference's stamp is the announced start), the trial's
    :class:`TrialClock` is the *candidate*: the node sets itself up for it and, if it
    could, :meth:`confirm` s it and answers ``ready``. A repeated ``prepare`` for the
    trial already confirmed is answered again at once: the answer was lost, not the state.
    """

    def __init__(self) -> None:
        self.trial: TrialClock | None = None  #: the trial confirmed last
        self.pending: Announcement | None = None
        self.reference: tuple[int, Knots] | None = None  #: (start_ns, knots)

    def prepare(self, ann: Announcement) -> bool:
        """A ``prepare``. True when it repeats the confirmed trial (answer ``ready`` again);
        otherwise it is pending until :meth:`candidate` gives its clock."""
        tr = self.trial
        if tr is not None and self.pending is None and tr.matches(ann.trial, ann.start_ns):
            return True
        self.pending = ann
        return False

    def offer_reference(self, start_ns: int, knots: Knots) -> None:
        """The latest reference: its stamp (trial start [ns]) and knots."""
        self.reference = (start_ns, knots)

    def candidate(self, linked: bool = True) -> tuple[Announcement, TrialClock] | None:
        """The pending trial and its clock, once the reference is this trial's and the
        node's per-sample links are connected (``linked``, see :func:`unmatched`).

        Raises
        ------
        IlcError
            The reference does not fit the announced grid (:meth:`ReferenceTable.from_knots`).
        """
        ann, ref = self.pending, self.reference
        if ann is None or ref is None or ref[0] != ann.start_ns or not linked:
            return None
        table = ReferenceTable.from_knots(ref[1], int(ann.n_samples), int(ann.period_ns))
        return ann, TrialClock(int(ann.trial), ref[0], int(ann.period_ns), table)

    def confirm(self, tr: TrialClock) -> None:
        """The node is set up for ``tr``: it is the trial now, nothing is pending."""
        self.trial, self.pending = tr, None

