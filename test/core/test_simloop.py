"""core.simloop: the simulated arm's lockstep and real-time trial loops, and its session."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from ilc_ros.core.errors import IlcShapeError, IlcTimeoutError, IlcValueError
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.core.sim.loop import (
    DONE,
    FIRST_RESENDS,
    LockstepLoop,
    RealtimeLoop,
    SimSession,
    check_command,
)
from ilc_ros.transport.protocol import Prepare


@pytest.fixture
def exp(paper_config: Any) -> Experiment:
    return Experiment(paper_config("trial.duration=0.01"))


def test_commands_are_checked() -> None:
    limit = np.array([1.0, 2.0])
    np.testing.assert_array_equal(check_command((0.5, -19.0), limit), [0.5, -19.0])
    with pytest.raises(IlcValueError):
        check_command((0.5, 21.0), limit)  # beyond 10x the limit
    with pytest.raises(IlcValueError):
        check_command((float("nan"), 0.0), limit)
    with pytest.raises(IlcShapeError):
        check_command((0.5,), limit)


def test_lockstep_steps_once_per_command_and_equals_the_offline_trial(
        exp: Experiment) -> None:
    plant = exp.make_plant()
    ref = exp.ref
    plant.reset(ref.q[0], ref.qd[0], 0)
    twin = exp.make_plant()
    twin.reset(ref.q[0], ref.qd[0], 0)
    n = exp.n_samples
    loop = LockstepLoop(plant, 5000, exp.period_ns, n, step_timeout=2.0)
    tau = np.full(plant.n, 0.01)
    assert loop.command(tau) is None and not loop.done  # nothing pending: ignored
    assert loop.publish(0, 0.0) == 5000
    for i in range(n):
        nxt = loop.command(tau)
        twin.step(tau)
        np.testing.assert_array_equal(plant.q, twin.q)
        if i < n - 1:
            assert nxt == i + 1 and not loop.done
            assert loop.publish(nxt, 0.0) == 5000 + nxt * exp.period_ns
        else:
            assert nxt is None and loop.done
    assert not np.isnan(loop.true_q).any()
    assert loop.command(tau) is None  # a stray command after the last: no step
    np.testing.assert_array_equal(plant.q, twin.q)


def test_lockstep_resends_the_first_sample_then_times_out(exp: Experiment) -> None:
    plant = exp.make_plant()
    loop = LockstepLoop(plant, 0, exp.period_ns, exp.n_samples, step_timeout=10.0)
    assert loop.check(0.0) is None  # nothing published yet
    loop.publish(0, 0.0)
    assert loop.check(0.5) is None
    t = 0.0
    for _ in range(FIRST_RESENDS):
        t += 1.1
        assert loop.check(t) == "resend"
    assert loop.check(t + 1.1) is None
    assert loop.check(t + 10.5) == "timeout"
    loop.command(np.zeros(plant.n))
    loop.publish(1, 100.0)
    assert loop.check(101.5) is None  # later samples are not resent
    assert loop.check(111.0) == "timeout"


def test_realtime_publishes_sample_0_at_its_deadline_then_one_per_period(
        exp: Experiment) -> None:
    plant = exp.make_plant()
    plant.reset(exp.ref.q[0], exp.ref.qd[0], 0)
    loop = RealtimeLoop(plant, 0, exp.period_ns, exp.n_samples, first_due=10.0)
    period = exp.period_ns * 1e-9
    assert loop.deadline == 10.0
    assert loop.due(10.0) == 0 and loop.deadline == pytest.approx(10.0 + period)
    loop.stepper.sampled(0, 10.0)
    seen = [0]
    while (due := loop.deadline) is not None:
        i = loop.due(due)
        if i is None:
            break
        loop.stepper.sampled(i, due)
        seen.append(i)
    assert seen == list(range(exp.n_samples)) and loop.deadline is None
    assert loop.due(99.0) is None


# -- SimSession: the plant node's trial protocol ------------------------------------------
START = 7_000_000


def _session(exp: Experiment, lockstep: bool = True, step_timeout: float = 2.0) -> SimSession:
    sim = SimSession(exp.make_plant(), exp.period_ns, lockstep, step_timeout)
    sim.effort_limit = np.asarray(exp.cfg.robot.effort_limit, dtype=np.float64)
    return sim


def _prepared(exp: Experiment, sim: SimSession, trial: int = 0, start: int = START) -> None:
    sim.handshake.pending = Prepare(trial, start_ns=start, n_samples=exp.n_samples,
                                    period_ns=exp.period_ns)
    sim.handshake.offer_reference(start, exp.knots)


def test_session_from_config_is_the_offline_plant(paper_config: Any) -> None:
    cfg = paper_config("trial.duration=0.01")
    exp = Experiment(cfg)
    sim = SimSession.from_config(cfg, lockstep=True)
    assert sim.period_ns == exp.period_ns and sim.step_timeout == cfg.graph.step_timeout
    np.testing.assert_array_equal(sim.effort_limit, cfg.robot.effort_limit)
    twin = exp.make_plant()
    for p in (sim.plant, twin):
        p.reset(exp.ref.q[0], exp.ref.qd[0], 0)
        p.step(np.full(p.n, 0.05))
    np.testing.assert_array_equal(sim.plant.q, twin.q)


def test_session_reset_needs_the_prepared_trials_reference(exp: Experiment) -> None:
    sim = _session(exp)
    assert sim.reset() == "no reference for the prepared trial yet"  # nothing prepared
    sim.handshake.pending = Prepare(3, start_ns=START, n_samples=exp.n_samples,
                                    period_ns=exp.period_ns)
    sim.handshake.offer_reference(START - 1, exp.knots)  # an older trial's reference
    assert sim.reset() == "no reference for the prepared trial yet"
    sim.handshake.pending = Prepare(3, start_ns=START, n_samples=10 * exp.n_samples,
                                    period_ns=exp.period_ns)
    sim.handshake.offer_reference(START, exp.knots)  # short of the announced grid
    assert (why := sim.reset()) is not None and why.startswith("bad reference: ")
    assert sim.trial == -1 and sim.handshake.trial is None
    _prepared(exp, sim, trial=3)
    assert sim.reset() is None
    assert sim.trial == 3 and sim.handshake.pending is None
    np.testing.assert_array_equal(sim.plant.q, exp.ref.q[0])
    np.testing.assert_array_equal(sim.plant.v, exp.ref.qd[0])
    assert sim.stamp(2) == START + 2 * exp.period_ns


def test_session_reset_waits_for_the_per_sample_links(exp: Experiment) -> None:
    # Reset is what lets the manager start: not before sample 0 can reach PD, ID and
    # ILC and the mixer's command can reach the plant (a lost one is never sent again).
    sim = _session(exp)
    _prepared(exp, sim, trial=0)
    assert sim.reset(readers=2, writers=1) == "waiting for /joint_states readers (2 of 3)"
    assert sim.reset(readers=3, writers=0) == "waiting for command writers (0 of 1)"
    assert sim.trial == -1 and sim.handshake.pending is not None  # nothing was reset
    assert sim.reset(readers=4, writers=1) is None and sim.trial == 0  # (+ the recorder)


def test_session_starts_the_reset_trial_once(exp: Experiment) -> None:
    sim = _session(exp)
    assert not sim.start(0, 0, 0.0)  # nothing reset
    _prepared(exp, sim, trial=1)
    sim.reset()
    assert not sim.start(0, 0, 0.0)  # not the trial reset
    assert sim.loop is None and sim.sample == -1
    assert sim.start(1, 0, 0.0)
    assert isinstance(sim.loop, LockstepLoop) and sim.started == 1
    loop = sim.loop
    assert not sim.start(1, 0, 0.0) and sim.loop is loop  # a resent start changes nothing
    assert sim.deadline is None  # lockstep is paced by commands, not deadlines


def test_session_lockstep_trial_equals_the_offline_plant(exp: Experiment) -> None:
    sim = _session(exp)
    _prepared(exp, sim)
    sim.reset()
    assert sim.command(np.zeros(sim.plant.n)) is None  # between trials: no step
    sim.start(0, 0, 0.0)
    twin = exp.make_plant()
    twin.reset(exp.ref.q[0], exp.ref.qd[0], 0)
    truth, seen = [], []
    step: int | str | None = 0
    while isinstance(step, int):
        sim.published(step, 0.0)
        seen.append(step)
        truth.append(twin.q.copy())
        tau = np.full(sim.plant.n, 0.01 * (step + 1))
        step = sim.command(tau)
        twin.step(tau)
        np.testing.assert_array_equal(sim.plant.q, twin.q)
        assert sim.command(tau) is None  # a second command for the same sample: no step
    assert step == DONE and seen == list(range(exp.n_samples))
    np.testing.assert_array_equal(sim.plant.q, twin.q)
    q, stats = sim.end()  # type: ignore[misc]
    np.testing.assert_array_equal(q, np.array(truth))
    assert stats == {} and sim.loop is None and sim.end() is None


def test_session_lockstep_resends_then_times_out_with_a_named_error(exp: Experiment) -> None:
    sim = _session(exp, step_timeout=10.0)
    assert not sim.check(100.0)  # no trial
    _prepared(exp, sim, trial=2)
    sim.reset()
    sim.start(2, 0, 0.0)
    sim.published(0, 0.0)
    assert not sim.check(0.5)
    assert sim.check(1.5)  # the first sample again
    sim.command(np.zeros(sim.plant.n))
    sim.published(1, 2.0)
    assert not sim.check(11.5)  # later samples are not resent; within the timeout
    ms = exp.period_ns * 1e-6
    with pytest.raises(IlcTimeoutError, match=rf"trial 2 sample 1 \(t = {ms / 1e3:.3f} s\) "
                                              r"within graph.step_timeout = 10 s"):
        sim.check(12.5)


def test_session_realtime_deadlines_and_stats(exp: Experiment) -> None:
    sim = _session(exp, lockstep=False)
    _prepared(exp, sim)
    sim.reset()
    assert sim.due(0.0) is None and sim.deadline is None  # no trial
    assert sim.start(0, START - 500_000_000, 20.0)  # start is 0.5 s ahead of the wall clock
    assert isinstance(sim.loop, RealtimeLoop) and sim.deadline == pytest.approx(20.5)
    period = exp.period_ns * 1e-9
    seen: list[int] = []
    while (due := sim.deadline) is not None:
        step = sim.due(due)
        if step == DONE:
            break
        assert isinstance(step, int)
        sim.published(step, due)
        sim.command(np.zeros(sim.plant.n))
        sim.answer(sim.stamp(step), due + 0.1 * period)
        seen.append(step)
    assert seen == list(range(exp.n_samples))
    q, stats = sim.end()  # type: ignore[misc]
    assert not np.isnan(q).any() and stats["on_time_fraction"] == pytest.approx(1.0)


def test_session_realtime_start_late_is_due_at_once(exp: Experiment) -> None:
    sim = _session(exp, lockstep=False)
    _prepared(exp, sim)
    sim.reset()
    sim.start(0, START + 10**9, 3.0)  # the start is 1 s past already
    assert sim.deadline == 3.0


def test_session_failure_drops_the_trial(exp: Experiment) -> None:
    sim = _session(exp)
    _prepared(exp, sim)
    sim.reset()
    sim.start(0, 0, 0.0)
    loop = sim.loop
    assert sim.end() is None  # nothing published yet: nothing to report, the trial runs on
    assert sim.loop is loop
    sim2 = _session(exp)
    _prepared(exp, sim2)
    sim2.reset()
    sim2.start(0, 0, 0.0)
    sim2.published(0, 0.0)
    assert sim2.sample == 0
    sim2.fail()
    assert sim2.sample == -1 and sim2.end() is None and sim2.command(np.zeros(4)) is None
