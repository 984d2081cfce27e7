"""A real-time trial: the plant's stepping rule, and whether each command came in time.

:class:`TickStats` is pure bookkeeping with wall times [s] from one monotonic clock
(``time.perf_counter``) and sample stamps [ns]; :class:`HoldStepper` is the rule by which
the real-time plant node advances its plant on the 1/rate grid. ``scripts/bench_graph.py``
prints what the stats report.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.trial import grid_index

__all__ = ["HoldStepper", "SteppedPlant", "TickStats", "stall_period"]

#: Stalls shorter than this [s] are noise for :func:`stall_period`.
PATTERN_MIN_STALL = 0.01


def stall_period(starts: FloatArray, tolerance: float = 0.05) -> float | None:
    """The period [s] at which stalls recur, if they do; else None.

    Stalls that start at whole multiples of one period (over 0.1 s; four stalls at least,
    four in five gaps fitting) are a machine's or a kernel's pattern, not noise: Linux's
    starvation guard takes 50 ms of every 1 s from a SCHED_FIFO thread that does not
    sleep. Stalls less than 0.1 s apart count as one.

    Parameters
    ----------
    starts : (m,) ndarray [s]
        Start times of the stalls, any order.
    tolerance : float
        How far a gap may be from a whole number of periods, as a fraction of one.

    Returns
    -------
    float or None
        The period [s], fitted over the gaps that fit.
    """
    t = np.sort(np.asarray(starts, dtype=np.float64))
    gaps = np.diff(t)
    gaps = gaps[gaps > 0.1]
    if gaps.size < 3:
        return None
    base = float(np.median(gaps))
    cycles = np.maximum(np.round(gaps / base), 1.0)
    fits = np.abs(gaps / base - cycles) <= tolerance
    if np.count_nonzero(fits) < 0.8 * gaps.size:
        return None
    return float(gaps[fits].sum() / cycles[fits].sum())


class TickStats:
    """Per-sample timing of one real-time trial on a fixed 1/rate grid.

    A sample is *on time* when its command arrived before the tick after the one that
    published it, i.e. it was applied within one period of the state that caused it. A
    sample the loop skipped (its tick came more than a period late) had no command in
    time: it counts as late.

    Every per-sample record is an array allocated (and touched) here, before the trial:
    the loop then allocates nothing as the trial goes on. (A list and a dict that grew
    with the samples took about 200 KB/s of fresh pages, some 47 page faults a second
    in the first trial of a run.)

    Parameters
    ----------
    period_ns : int
        Grid period [ns], > 0.
    n_samples : int
        Samples in the trial, > 0.
    start_ns : int
        Stamp of sample 0 [ns]; a stamp off the trial's grid or outside it is no sample.

    Raises
    ------
    IlcValueError
        If ``period_ns`` or ``n_samples`` is not positive.
    """

    def __init__(self, period_ns: int, n_samples: int, start_ns: int = 0) -> None:
        if period_ns <= 0:
            raise IlcValueError(f"period_ns must be > 0 ns, got {period_ns}")
        if n_samples <= 0:
            raise IlcValueError(f"n_samples must be > 0, got {n_samples}")
        self.period_ns, self.n, self.start_ns = period_ns, n_samples, start_ns
        self.period = period_ns * 1e-9
        self.pub_wall = np.full(n_samples, np.nan)  # [s], NaN: not published
        self.ans_wall = np.full(n_samples, np.nan)  # [s], NaN: no command (yet)
        self.on_time = 0
        self.checked = 0
        self.skips: list[tuple[int, int]] = []
        self.cpu0: tuple[float, float] | None = None  # (process CPU, wall) at the first sample
        #: ``() -> (periods, throttled)`` of the process's CPU quota so far (the host's
        #: :func:`ilc_ros.host.realtime.cpu_throttling`; the core reads no OS files), or None
        self.throttling: Callable[[], tuple[int, int]] | None = None
        self.throttle0 = (0, 0)

    def stamp(self, i: int) -> int:
        """Stamp [ns] of sample ``i``."""
        return self.start_ns + i * self.period_ns

    def index(self, ns: int) -> int:
        """Index of the sample stamped ``ns`` [ns]; -1 if it is none of the trial's."""
        return grid_index(ns, self.start_ns, self.period_ns, self.n)

    def published(self, ns: int, wall: float) -> None:
        """Sample stamped ``ns`` [ns] went out at ``wall`` [s]."""
        if (i := self.index(ns)) >= 0:
            self.pub_wall[i] = wall
            if self.cpu0 is None:
                self.cpu0 = (time.process_time(), time.perf_counter())
                self.throttle0 = self.throttling() if self.throttling else (0, 0)

    def answer(self, ns: int, wall: float) -> None:
        """The command for sample ``ns`` [ns] arrived at ``wall`` [s] (the first counts)."""
        if (i := self.index(ns)) >= 0 and math.isnan(self.ans_wall[i]):
            self.ans_wall[i] = wall

    def answered(self, ns: int) -> bool:
        """Whether the command for sample ``ns`` [ns] has arrived."""
        i = self.index(ns)
        return i >= 0 and not math.isnan(self.ans_wall[i])

    def tick(self, prev_ns: int) -> None:
        """A tick applies a command: was the one for ``prev_ns`` [ns] there?"""
        self.checked += 1
        if self.answered(prev_ns):
            self.on_time += 1

    def skipped(self, reached: int, missed: int) -> None:
        """The loop skipped ``missed`` (> 0) samples, reaching sample index ``reached``."""
        self.skips.append((reached, missed))

    def catch_up(self, late: float, i: int) -> int:
        """Samples a tick ``late`` [s] after its due time skips, after sample ``i``.

        The whole periods it is late by, short of the trial's last sample (which is always
        published); a skip is recorded with :meth:`skipped`. The loop's next tick is then
        due ``missed + 1`` periods after this one's due time, on the same grid.
        """
        missed = max(min(int(late / self.period), self.n - 2 - i), 0)
        if missed:
            self.skipped(i + missed + 1, missed)
        return missed

    def report(self) -> dict[str, object]:
        """The trial's figures; empty before three samples went out.

        Returns
        -------
        dict
            ``on_time_fraction`` (of every sample ticked past or skipped),
            ``jitter_p99_ms``/``jitter_max_ms`` (|period between published samples - 1/rate|
            [ms]; a gap after a stall counts as the period it really was),
            ``latency_p50_ms``/``latency_p99_ms`` (publish to command arrival [ms], -1 if
            none arrived), ``answered_fraction`` (samples with a command at all, of every
            sample published or skipped), ``skipped_samples``, ``stalls`` and
            ``longest_stalls`` (up to 10 ``[sample reached, samples skipped]``),
            ``stall_period_s`` (stalls of 10 ms or more recurring at a fixed period, see
            :func:`stall_period`; None if they do not), ``cpu_fraction`` (CPU time of the
            whole process per second of wall time since the first sample: of a composed
            graph, what the graph costs this host), ``throttled_fraction`` (of the CPU
            quota's periods since the first sample in which the process ran out of quota;
            0 without a quota).
        """
        sent = ~np.isnan(self.pub_wall)
        if np.count_nonzero(sent) < 3:
            return {}
        jitter = np.abs(np.diff(self.pub_wall[sent]) - self.period) * 1e3
        lat = (self.ans_wall - self.pub_wall)[sent & ~np.isnan(self.ans_wall)] * 1e3
        skipped = sum(m for _, m in self.skips)
        return {"on_time_fraction": self.on_time / max(self.checked + skipped, 1),
                "jitter_p99_ms": float(np.percentile(jitter, 99)),
                "jitter_max_ms": float(jitter.max()),
                "latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else -1.0,
                "latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else -1.0,
                "answered_fraction": lat.size / (np.count_nonzero(sent) + skipped),
                "skipped_samples": skipped, "stalls": len(self.skips),
                "longest_stalls": [list(x) for x in
                                   sorted(self.skips, key=lambda x: -x[1])[:10]],
                "stall_period_s": self.stall_period(),
                "cpu_fraction": self._cpu_fraction(),
                "throttled_fraction": self._throttled_fraction()}

    def _throttled_fraction(self) -> float:
        if self.throttling is None:
            return 0.0
        periods, throttled = self.throttling()
        periods, throttled = periods - self.throttle0[0], throttled - self.throttle0[1]
        return throttled / periods if periods > 0 else 0.0

    def _cpu_fraction(self) -> float:
        if self.cpu0 is None:
            return -1.0
        wall = time.perf_counter() - self.cpu0[1]
        return (time.process_time() - self.cpu0[0]) / wall if wall > 0 else -1.0

    def stall_period(self) -> float | None:
        """:func:`stall_period` of this trial's stalls of :data:`PATTERN_MIN_STALL` or more."""
        starts = [(reached - missed) * self.period for reached, missed in self.skips
                  if missed * self.period >= PATTERN_MIN_STALL]
        return stall_period(np.asarray(starts))


class SteppedPlant(Protocol):
    """What :class:`HoldStepper` needs of a plant (:class:`ilc_ros.core.sim.plant.Plant`)."""

    q: FloatArray

    def step(self, tau: FloatArray) -> None:
        """Integrate one period under ``tau`` (n,) [N·m]."""


class HoldStepper:
    """How the real-time plant advances one trial on its 1/rate grid (zero-order hold).

    Sample ``i`` is read and published at tick ``i``. The period from sample ``i`` to
    ``i + 1`` is integrated under the latest command, either as soon as the command that
    answers sample ``i`` is in (its values, and its stamp on the confirming topic, in
    either order), or at tick ``i + 1`` with whatever command is held then. Both give the
    same trajectory; integrating ahead only takes the integration (35-50 µs here) off the
    tick, which then publishes that much sooner and leaves the next answer that much
    longer. A tick late by whole periods integrates those periods too, under the held
    command, and the samples in them are skipped (:meth:`TickStats.catch_up`).

    Parameters
    ----------
    plant : SteppedPlant
        Reset to the trial's initial state; stepped here only.
    start_ns, period_ns : int
        Stamp of sample 0 and the grid period [ns].
    n_samples : int
        Samples in the trial, >= 2.

    Attributes
    ----------
    stats : TickStats
        The trial's timing.
    true_q : (n_samples, n) ndarray [rad]
        The plant's true positions, sample by sample (NaN until reached).
    i : int
        Index of the sample published last (-1 before sample 0).
    """

    def __init__(self, plant: SteppedPlant, start_ns: int, period_ns: int,
                 n_samples: int) -> None:
        if n_samples < 2:
            raise IlcValueError(f"a trial needs at least 2 samples, got {n_samples}")
        self.plant = plant
        self.stats = TickStats(period_ns, n_samples, start_ns)
        self.true_q = np.full((n_samples, plant.q.shape[0]), np.nan)
        self.tau: FloatArray = np.zeros(plant.q.shape[0])
        self.i = -1
        self.fresh = False  # a command came after sample i was published
        self.ahead = False  # the period after sample i is integrated already

    def sampled(self, i: int, wall: float) -> None:
        """Sample ``i`` (the plant's current state) was published at ``wall`` [s]."""
        self.i, self.fresh, self.ahead = i, False, False
        self.true_q[i] = self.plant.q
        self.stats.published(self.stats.stamp(i), wall)

    def command(self, tau: FloatArray) -> None:
        """A command ``tau`` (n,) [N·m] arrived; it is held from the next integration on.

        Raises
        ------
        IlcError
            From the plant, if integrating ahead fails.
        """
        self.tau, self.fresh = tau, True
        self._integrate_ahead()

    def answer(self, ns: int, wall: float) -> None:
        """The command for sample ``ns`` [ns] was confirmed at ``wall`` [s] (stamped topic).

        Raises
        ------
        IlcError
            From the plant, if integrating ahead fails.
        """
        self.stats.answer(ns, wall)
        self._integrate_ahead()

    def _integrate_ahead(self) -> None:
        # Only for the command answering the sample just published: an older command
        # arriving late must not take the period the on-time one is still due for.
        if self.fresh and not self.ahead and 0 <= self.i < self.stats.n - 1 \
                and self.stats.answered(self.stats.stamp(self.i)):
            self.plant.step(self.tau)
            self.ahead = True

    def tick(self, late: float) -> tuple[int, int] | None:
        """The tick after sample ``i``, ``late`` [s] after its due time.

        Returns
        -------
        (int, int) or None
            The index of the sample to publish now and the periods skipped to reach it
            (the next tick is due ``skipped + 1`` periods after this one's due time); None
            when sample ``i`` was the trial's last.

        Raises
        ------
        IlcError
            From the plant; the samples integrated so far stay in :attr:`true_q`.
        """
        self.stats.tick(self.stats.stamp(self.i))
        if self.i >= self.stats.n - 1:
            return None
        missed = self.stats.catch_up(late, self.i)
        if not self.ahead:
            self.plant.step(self.tau)
        for _ in range(missed):
            self.i += 1
            self.true_q[self.i] = self.plant.q
            self.plant.step(self.tau)
        self.ahead = False
        return self.i + 1, missed
