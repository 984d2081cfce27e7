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
def _floor(results: list[object]) -> tuple[float, float]:
    worst = np.array([r.rmse.max() for r in results])  # type: ignore[attr-defined]
    return float(worst[0] / worst[5]), float(worst[5])


@pytest.mark.slow
def test_position_only_through_a_read_update_write_cycle_reaches_30x_in_5_trials() -> None:
    # issue 23 (a): the stock stack at 100 Hz, commands acting one cycle after the state
    # they answer; 20 s of eq. 33, trial 0 over trial 5 on the worst joint
    assert Variant().ruw
    results, arm, _ = run_offline(config(duration=20.0, iterations=5), Variant())
    ratio, last = _floor(results)
    assert arm.rejected == [] and ratio >= 30.0, (ratio, last)
    design = results[0].extra["design"]
    assert max(design["rho"]) < 1 and "effort" not in design
    # the fitted dead time has the extra cycle on most joints, the lead makes up for it
    assert sum(design["delay_s"]) >= 0.04 and min(design["lead_s"]) >= 0.01, design


@pytest.mark.slow
def test_position_and_effort_through_a_read_update_write_cycle_reach_30x_and_1_mrad() -> None:
    # issue 23 (b): the JTC passes each point's effort (tau_ID) through; dq is learned
    cfg = config(duration=20.0, iterations=5,
                 **{"hardware.command_interfaces": "[position,effort]"})
    results, arm, sent = run_offline(cfg, Variant(effort=True))
    ratio, last = _floor(results)
    assert arm.rejected == [] and ratio >= 30.0 and last <= 1e-3, (ratio, last)
    assert all(p.effort is not None for p in sent if p.kind == "trial")
    design = results[0].extra["design"]
    assert design["effort"] == "tau_ID" and max(design["rho"]) < 1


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
