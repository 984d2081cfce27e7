"""Real-time trial timing: on-time share, skips, jitter, latency."""

from __future__ import annotations

import pytest
from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.timing import TickStats

P_NS = 1_000_000  # 1 kHz


def _loop(stats: TickStats, n: int, answer_after: float | None, start: int = 0) -> None:
    """``n`` samples published on the exact grid, each answered ``answer_after`` s later.

    As the plant does: each tick checks the sample before it, except the first (trial
    start, or the sample a skip reached: the tick before it checked the last published).
    """
    for i in range(start, start + n):
        ns, wall = i * P_NS, i * 1e-3
        if i > start:
            stats.tick((i - 1) * P_NS)
        stats.published(ns, wall)
        if answer_after is not None:
            stats.answer(ns, wall + answer_after)


def test_a_perfect_loop_is_all_on_time_without_jitter() -> None:
    s = TickStats(P_NS)
    _loop(s, 100, 2e-4)
    r = s.report()
    assert r["on_time_fraction"] == 1.0
    assert r["jitter_max_ms"] == pytest.approx(0.0, abs=1e-9)
    assert r["latency_p50_ms"] == pytest.approx(0.2)
    assert r["skipped_samples"] == r["stalls"] == 0 and r["answered_fraction"] == 1.0


def test_no_answer_is_never_on_time() -> None:
    s = TickStats(P_NS)
    _loop(s, 50, None)
    r = s.report()
    assert r["on_time_fraction"] == 0.0
    assert r["latency_p50_ms"] == -1.0 and r["answered_fraction"] == 0.0


def test_skipped_samples_count_as_late_and_their_gap_as_jitter() -> None:
    s = TickStats(P_NS)
    _loop(s, 10, 2e-4)  # samples 0..9
    s.tick(9 * P_NS)  # the late tick: 9 was answered
    s.skipped(15, 5)  # 10..14 never published; the loop woke at sample 15
    _loop(s, 10, 2e-4, start=15)  # 15..24
    s.tick(24 * P_NS)  # the trial's last tick
    r = s.report()
    # 20 samples ticked past, all answered, and 5 skipped: 20 of 25 in time
    assert r["on_time_fraction"] == pytest.approx(20 / 25)
    assert r["answered_fraction"] == pytest.approx(20 / 25)
    assert r["skipped_samples"] == 5 and r["stalls"] == 1
    assert r["longest_stalls"] == [[15, 5]]
    assert r["jitter_max_ms"] == pytest.approx(5.0)  # a 6 ms period between 9 and 15


def test_too_few_samples_report_nothing() -> None:
    s = TickStats(P_NS)
    _loop(s, 2, 1e-4)
    assert s.report() == {}


def test_a_period_must_be_positive() -> None:
    with pytest.raises(IlcValueError, match="period_ns"):
        TickStats(0)


def test_catch_up_skips_whole_late_periods_short_of_the_last_sample() -> None:
    s = TickStats(P_NS)
    assert s.catch_up(0.9e-3, 10, 100) == 0  # late, but within the period
    assert s.catch_up(2.5e-3, 10, 100) == 2  # samples 11, 12 skipped: 13 published
    assert s.catch_up(0.5, 95, 100) == 3  # 96..98 skipped; the last, 99, still published
    assert s.catch_up(0.5, 98, 100) == 0  # the next is the last
    assert s.skips == [(13, 2), (99, 3)]
