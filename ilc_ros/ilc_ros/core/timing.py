"""Timing of a real-time trial: did each sample's command arrive in time, how regular the loop.

Pure bookkeeping with wall times [s] from one monotonic clock (``time.perf_counter``) and
sample stamps [ns]; the real-time plant node feeds it, ``scripts/bench_graph.py`` prints
what it reports.
"""

from __future__ import annotations

import numpy as np

from ilc_ros.core.errors import IlcValueError

__all__ = ["TickStats"]


class TickStats:
    """Per-sample timing of one real-time trial on a fixed 1/rate grid.

    A sample is *on time* when its command arrived before the tick after the one that
    published it, i.e. it was applied within one period of the state that caused it. A
    sample the loop skipped (its tick came more than a period late) had no command in
    time: it counts as late.

    Parameters
    ----------
    period_ns : int
        Grid period [ns], > 0.

    Raises
    ------
    IlcValueError
        If ``period_ns`` is not positive.
    """

    def __init__(self, period_ns: int) -> None:
        if period_ns <= 0:
            raise IlcValueError(f"period_ns must be > 0 ns, got {period_ns}")
        self.period = period_ns * 1e-9
        self.pub_ns: list[int] = []
        self.pub_wall: list[float] = []
        self.answered: dict[int, float] = {}
        self.on_time = 0
        self.checked = 0
        self.skips: list[tuple[int, int]] = []

    def published(self, ns: int, wall: float) -> None:
        """Sample stamped ``ns`` [ns] went out at ``wall`` [s]."""
        self.pub_ns.append(ns)
        self.pub_wall.append(wall)

    def answer(self, ns: int, wall: float) -> None:
        """The command for sample ``ns`` [ns] arrived at ``wall`` [s]."""
        self.answered[ns] = wall

    def tick(self, prev_ns: int) -> None:
        """A tick applies a command: was the one for ``prev_ns`` [ns] there?"""
        self.checked += 1
        if prev_ns in self.answered:
            self.on_time += 1

    def skipped(self, reached: int, missed: int) -> None:
        """The loop skipped ``missed`` (> 0) samples, reaching sample index ``reached``."""
        self.skips.append((reached, missed))

    def catch_up(self, late: float, i: int, n: int) -> int:
        """Samples a tick ``late`` [s] after its due time skips, after sample ``i`` of ``n``.

        The whole periods it is late by, short of the trial's last sample (which is always
        published); a skip is recorded with :meth:`skipped`. The loop's next tick is then
        due ``missed + 1`` periods after this one's due time, on the same grid.
        """
        missed = max(min(int(late / self.period), n - 2 - i), 0)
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
            ``longest_stalls`` (up to 10 ``[sample reached, samples skipped]``).
        """
        if len(self.pub_wall) < 3:
            return {}
        jitter = np.abs(np.diff(self.pub_wall) - self.period) * 1e3
        lat = np.array([self.answered[s] - w for s, w in zip(self.pub_ns, self.pub_wall,
                                                             strict=True)
                        if s in self.answered]) * 1e3
        skipped = sum(m for _, m in self.skips)
        return {"on_time_fraction": self.on_time / max(self.checked + skipped, 1),
                "jitter_p99_ms": float(np.percentile(jitter, 99)),
                "jitter_max_ms": float(jitter.max()),
                "latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else -1.0,
                "latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else -1.0,
                "answered_fraction": lat.size / (len(self.pub_wall) + skipped),
                "skipped_samples": skipped, "stalls": len(self.skips),
                "longest_stalls": [list(x) for x in
                                   sorted(self.skips, key=lambda x: -x[1])[:10]]}
