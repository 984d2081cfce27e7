"""The trajectory-trial protocol against the stand-in JTC arm in simulated time (no ROS).

The core's sequencer and the stand-in exchange trajectories and samples directly
(``ilc_ros.testing.jtc_offline``): learning, the JTC's acceptance of every trajectory, the
watchdog and the envelope, deterministically and in seconds.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT
from ilc_ros.core.config.schema import Config, load_config
from ilc_ros.testing.jtc_offline import run_offline
from ilc_ros.testing.standin_jtc import Variant


def config(duration: float = 6.0, iterations: int = 3, **sets: object) -> Config:
    return load_config(ROOT / "config" / "hardware_trajectory.yaml",
                       [f"{k}={v}" for k, v in sets.items()]).replace(
        trial={"duration": duration, "iterations": iterations})


@pytest.mark.slow
def test_learns_a_reference_correction_and_every_trajectory_is_accepted() -> None:
    results, arm, sent = run_offline(config(), Variant())
    assert arm.rejected == [] and arm.received == len(sent)
    assert [p.kind for p in sent] == ["homing", "trial"] * 4
    worst = np.array([r.rmse.max() for r in results])
    assert worst[0] > 5e-3 and worst[2] < worst[0] / 10, worst  # 10x by trial 2
    assert all(r.status == "learning" for r in results)
    design = results[0].extra["design"]
    assert max(design["rho"]) < 1 and min(design["gain"]) > 0
    # homing goes to the run-up's start, so trial k's trajectory starts where the arm is
    for home, trial in zip(sent[::2], sent[1::2], strict=True):
        np.testing.assert_allclose(home.q[-1], trial.q[0], atol=1e-12)


@pytest.mark.slow
def test_a_soft_servo_without_integral_action_learns_its_sag_away() -> None:
    soft = Variant(kp=12, ki=0, kd=0.3, payload=0.15, coulomb=0.1, profile_ms=40)
    results, arm, _ = run_offline(config(duration=8.0, iterations=4), soft)
    worst = np.array([r.rmse.max() for r in results])
    assert arm.rejected == [] and worst[0] > 0.05 and worst[1:].min() < worst[0] / 10, worst


@pytest.mark.slow
def test_fixed_design_learns_too() -> None:
    results, _, _ = run_offline(config(**{"learning.reference_design": "fixed"}), Variant())
    worst = np.array([r.rmse.max() for r in results])
    assert worst[-1] < worst[0] / 5, worst
    assert results[0].extra["design"]["lead_s"] == [0.03] * 4


@pytest.mark.slow
def test_a_silent_bus_holds_the_arm_and_aborts_only_that_trial() -> None:
    # trial 0 runs from about 5.5 s of bus time (homing 3 s, settling, lead, run-up 1 s)
    results, _, sent = run_offline(config(iterations=2), Variant(), silence=(8.0, 11.0))
    assert results[0].status == "aborted" and "silent" in results[0].extra["abort_reason"]
    assert sent[2].kind == "hold" and sent[2].start_ns == 0 and len(sent[2].t_ns) == 1
    assert np.array_equal(results[0].memory_next, np.zeros_like(results[0].memory_next))
    assert [r.status for r in results[1:]] == ["learning", "learning"]


def test_the_envelope_aborts_with_a_hold() -> None:
    results, _, sent = run_offline(
        config(iterations=0, **{"safety.max_tracking_error": 0.004}), Variant())
    assert results[0].status == "aborted" and "envelope" in results[0].extra["abort_reason"]
    assert [p.kind for p in sent] == ["homing", "trial", "hold"]


def test_an_arm_on_another_clock_base_is_timed_by_its_own_stamps() -> None:
    for offset in (-3600.0, 3600.0):  # the arm stamps with a clock an hour off ours
        results, arm, _ = run_offline(config(duration=2.0, iterations=0), Variant(),
                                         wall_offset_s=offset)
        assert arm.rejected == [] and results[0].status == "learning"
        assert results[0].rmse.max() < 0.03


def test_samples_without_velocity_are_differentiated() -> None:
    from ilc_ros.core.laws.learning import MemoryBook
    from ilc_ros.core.protocol.jtc_plan import make_learner
    from ilc_ros.core.protocol.jtc_trial import TrajectoryTrials
    from ilc_ros.core.sim.experiment import Experiment

    exp = Experiment(config(duration=1.0, iterations=0))
    seq = TrajectoryTrials(exp, make_learner(exp), MemoryBook(exp.make_monitor(),
                                                              exp.zero_memory()), 0)
    seq.on_sample(0.0, 10**9, np.zeros(4), None)
    seq.on_sample(0.01, 10**9 + 10**7, np.full(4, 0.001), None)
    assert seq.latest is not None
    np.testing.assert_allclose(seq.latest[2], 0.1)  # rad/s from 1 mrad in 10 ms
