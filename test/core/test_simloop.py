"""core.simloop: the simulated arm's lockstep and real-time trial loops."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from ilc_ros.core.errors import IlcShapeError, IlcValueError
from ilc_ros.core.experiment import Experiment
from ilc_ros.core.simloop import FIRST_RESENDS, LockstepLoop, RealtimeLoop, check_command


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
