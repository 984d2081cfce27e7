"""Trial bookkeeping shared by the controller nodes: which trial, which grid, which sample."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.trajectory import ReferenceTable

__all__ = ["TrialClock"]


@dataclass
class TrialClock:
    """Maps a sample stamp to the trial's time grid.

    Attributes
    ----------
    trial : int
    start_ns : int
        Stamp of sample 0.
    period_ns : int
        Grid spacing.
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
        """``(i, frac)`` for a stamp: sample ``i`` plus ``frac`` of a period, or None outside.

        On the grid (lockstep, or hardware at the configured rate) ``frac`` is 0 and the
        tables are used row by row, bit-identically to the offline loop; between grid
        points (hardware at another rate) callers interpolate.
        """
        dt = ns - self.start_ns
        if dt < 0:
            return None
        i, rem = divmod(dt, self.period_ns)
        if i >= self.n_samples or (i == self.n_samples - 1 and rem):
            return None
        return int(i), rem / self.period_ns

    def row(self, table: FloatArray, i: int, frac: float) -> FloatArray:
        """Row ``i`` of ``table`` (N, n), linearly interpolated ``frac`` towards ``i + 1``."""
        if frac == 0.0:
            return np.asarray(table[i])
        return np.asarray(table[i] + frac * (table[i + 1] - table[i]))

    def matches(self, event: dict[str, Any]) -> bool:
        """Whether a ``prepare`` event announces this very trial."""
        return event.get("trial") == self.trial and event.get("start_ns") == self.start_ns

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
