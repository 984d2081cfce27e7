"""Real-time trial timing: on-time share, skips, jitter, latency."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.core.sim.plant import Plant
from ilc_ros.core.sim.timing import HoldStepper, TickStats, stall_period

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
    s = TickStats(P_NS, 100)
    _loop(s, 100, 2e-4)
    r = s.report()
    assert r["on_time_fraction"] == 1.0
    assert r["jitter_max_ms"] == pytest.approx(0.0, abs=1e-9)
    assert r["latency_p50_ms"] == pytest.approx(0.2)
    assert r["skipped_samples"] == r["stalls"] == 0 and r["answered_fraction"] == 1.0


def test_throttling_counts_from_the_first_sample_on() -> None:
    counts = iter([(1000, 400), (1300, 460)])  # (periods, throttled): at sample 0, at report
    s = TickStats(P_NS, 100)
    s.throttling = lambda: next(counts)
    _loop(s, 100, 2e-4)
    assert s.report()["throttled_fraction"] == pytest.approx(60 / 300)
    unhooked = TickStats(P_NS, 100)
    _loop(unhooked, 100, 2e-4)
    assert unhooked.report()["throttled_fraction"] == 0.0  # no quota known: none ran out


def test_no_answer_is_never_on_time() -> None:
    s = TickStats(P_NS, 100)
    _loop(s, 50, None)
    r = s.report()
    assert r["on_time_fraction"] == 0.0
    assert r["latency_p50_ms"] == -1.0 and r["answered_fraction"] == 0.0


def test_skipped_samples_count_as_late_and_their_gap_as_jitter() -> None:
    s = TickStats(P_NS, 100)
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
    s = TickStats(P_NS, 100)
    _loop(s, 2, 1e-4)
    assert s.report() == {}


def test_a_period_and_a_length_must_be_positive() -> None:
    with pytest.raises(IlcValueError, match="period_ns"):
        TickStats(0, 100)
    with pytest.raises(IlcValueError, match="n_samples"):
        TickStats(P_NS, 0)


def test_stamps_off_the_trial_are_no_samples() -> None:
    s = TickStats(P_NS, 10, start_ns=5 * P_NS)
    assert [s.index(ns) for ns in (5 * P_NS, 14 * P_NS, 4 * P_NS, 15 * P_NS, 5 * P_NS + 1)] \
        == [0, 9, -1, -1, -1]
    s.answer(4 * P_NS, 0.0)  # the previous trial's: ignored
    s.answer(6 * P_NS, 1.0)
    s.answer(6 * P_NS, 2.0)  # a repeat: the first arrival counts
    assert not s.answered(4 * P_NS) and s.answered(6 * P_NS) and s.ans_wall[1] == 1.0


def test_catch_up_skips_whole_late_periods_short_of_the_last_sample() -> None:
    s = TickStats(P_NS, 100)
    assert s.catch_up(0.9e-3, 10) == 0  # late, but within the period
    assert s.catch_up(2.5e-3, 10) == 2  # samples 11, 12 skipped: 13 published
    assert s.catch_up(0.5, 95) == 3  # 96..98 skipped; the last, 99, still published
    assert s.catch_up(0.5, 98) == 0  # the next is the last
    assert s.skips == [(13, 2), (99, 3)]


# -- HoldStepper: the real-time plant's stepping rule ------------------------------------------
class _Tally:
    """A plant whose position counts the commands applied: q += tau each period."""

    def __init__(self, n: int = 2) -> None:
        self.q = np.zeros(n)
        self.applied: list[float] = []

    def step(self, tau: np.ndarray) -> None:
        self.applied.append(float(tau[0]))
        self.q = self.q + tau


def _noisy_plant(paper_config: Callable[..., dict[str, Any]]) -> tuple[Plant, Experiment]:
    exp = Experiment(paper_config("plant.sensor_noise=1e-4", "plant.velocity_noise=1e-3",
                                  "plant.noise_torque_std=[0.01, 0.01, 0.01, 0.01]"), 0.2)
    plant = exp.make_plant()
    plant.reset(exp.ref.q[0], exp.ref.qd[0], 0)
    return plant, exp


@pytest.mark.parametrize("order", ["command first", "answer first"])
def test_integrating_ahead_is_integrating_at_the_tick(
        paper_config: Callable[..., dict[str, Any]], order: str) -> None:
    """The same readings and true positions whenever the period is integrated."""
    runs = []
    for how in ("no answer", order):
        plant, exp = _noisy_plant(paper_config)
        pd = exp.make_pd()
        n = exp.n_samples
        st = HoldStepper(plant, 0, P_NS, n)
        readings = []
        i: int | None = 0
        while i is not None:
            q_m, v_m = plant.measure()  # as the node reads before it publishes
            readings.append(q_m)
            st.sampled(i, i * 1e-3)
            tau = pd.command(exp.ref.q[i], exp.ref.qd[i], q_m, v_m, i * 1e-3)
            ahead_before = st.ahead
            if how == "command first":
                st.command(tau)
                st.answer(st.stats.stamp(i), i * 1e-3 + 2e-4)
            elif how == "answer first":
                st.answer(st.stats.stamp(i), i * 1e-3 + 2e-4)
                st.command(tau)
            else:
                st.command(tau)
            assert not ahead_before
            assert st.ahead == (how != "no answer" and i < n - 1)
            nxt = st.tick(0.0)
            i = None if nxt is None else nxt[0]
        runs.append((np.array(readings), st.true_q.copy()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert not np.isnan(runs[1][1]).any()


def test_a_late_command_does_not_take_the_period_of_the_on_time_one() -> None:
    plant = _Tally()
    st = HoldStepper(plant, 0, P_NS, 10)
    st.sampled(0, 0.0)
    st.tick(0.0)  # no command for sample 0: the period runs under zeros
    st.sampled(1, 1e-3)
    st.command(np.full(2, 7.0))  # sample 0's command, after sample 1 went out
    st.answer(st.stats.stamp(0), 1.1e-3)
    assert not st.ahead
    st.command(np.full(2, 3.0))  # sample 1's, on time
    st.answer(st.stats.stamp(1), 1.3e-3)
    assert st.ahead
    assert plant.applied == [0.0, 3.0]
    assert st.tick(0.0) == (2, 0) and plant.applied == [0.0, 3.0]


def test_a_late_tick_integrates_the_missed_periods_under_the_held_command() -> None:
    plant = _Tally()
    st = HoldStepper(plant, 0, P_NS, 20)
    st.sampled(0, 0.0)
    st.command(np.full(2, 1.0))
    st.answer(0, 2e-4)  # integrated ahead: sample 1's state is ready
    assert st.tick(3.5e-3) == (4, 3)  # 3 whole periods late: samples 1..3 skipped
    assert plant.applied == [1.0] * 4
    np.testing.assert_array_equal(st.true_q[:4, 0], [0.0, 1.0, 2.0, 3.0])
    assert np.isnan(st.true_q[4:]).all()  # sample 4 is filled when it is published
    st.sampled(4, 4.6e-3)
    assert st.true_q[4, 0] == 4.0
    assert st.stats.skips == [(4, 3)]


def test_the_last_sample_ends_the_trial_without_another_period() -> None:
    plant = _Tally()
    st = HoldStepper(plant, 0, P_NS, 2)
    st.sampled(0, 0.0)
    st.command(np.ones(2))
    st.answer(0, 1e-4)
    assert st.tick(50e-3) == (1, 0)  # never skips past the trial's last sample
    st.sampled(1, 0.051)
    st.command(np.ones(2))
    st.answer(st.stats.stamp(1), 0.0511)
    assert not st.ahead  # nothing after the last sample
    assert st.tick(0.0) is None and plant.applied == [1.0]


def test_a_trial_needs_two_samples() -> None:
    with pytest.raises(IlcValueError, match="at least 2 samples"):
        HoldStepper(_Tally(), 0, P_NS, 1)


def test_stalls_at_a_fixed_period_are_a_pattern() -> None:
    # the kernel's starvation guard: 50 ms once a second, at a fixed phase
    starts = 0.37 + np.arange(8) * 1.0
    assert stall_period(starts) == pytest.approx(1.0)
    # one period missing (a stall the loop happened to absorb) keeps the pattern
    assert stall_period(np.delete(starts, 3)) == pytest.approx(1.0)
    # shuffled input is the same pattern
    assert stall_period(starts[::-1]) == pytest.approx(1.0)


def test_scattered_stalls_and_too_few_are_no_pattern() -> None:
    rng = np.random.default_rng(3)
    assert stall_period(np.sort(rng.uniform(0, 20, 12))) is None
    assert stall_period(np.array([0.5, 1.5])) is None
    assert stall_period(np.array([0.50, 0.51, 0.52, 0.53])) is None  # a burst, not a period


def test_the_report_names_the_period_of_long_stalls_only() -> None:
    period_ns, n = 1_000_000, 10_000
    st = TickStats(period_ns, n)
    for k in range(6):  # 50-sample skips every 1000 samples: periodic
        st.skipped(200 + 1000 * k + 50, 50)
    st.skipped(777, 1)  # a 1 ms skip is noise, not part of any pattern
    for i in range(3):
        st.published(i * period_ns, i * 1e-3)
    assert st.report()["stall_period_s"] == pytest.approx(1.0)
    quiet = TickStats(period_ns, n)
    for i in range(3):
        quiet.published(i * period_ns, i * 1e-3)
    assert quiet.report()["stall_period_s"] is None
