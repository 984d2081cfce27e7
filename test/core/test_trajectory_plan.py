"""Unit tests of the trajectories sent to a JointTrajectoryController and of their messages."""

from __future__ import annotations

import numpy as np
import pytest
from ilc_ros.core.config.schema import validate_config
from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.core.protocol.jtc_plan import (
    EffortLearner,
    ReferenceLearner,
    check_interfaces,
    hold_points,
    homing_points,
    make_learner,
)
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.transport.joint_trajectory import from_yaml, points_from_msg, points_msg, to_yaml

EPS32 = float(np.finfo(np.float32).eps)


def experiment(**hw: object) -> Experiment:
    return Experiment(validate_config({"trial": {"rate": 100.0, "duration": 3.0},
                                       "hardware": {"interface": "trajectory", **hw}}))


def test_trial_starts_at_rest_meets_q_ref_at_sample_0_and_ends_at_rest() -> None:
    exp = experiment()
    learner = make_learner(exp)
    assert isinstance(learner, ReferenceLearner)
    dq = np.tile(np.linspace(0.0, 0.01, exp.n_samples)[:, None], (1, 4))
    start = 5_000_000_000
    p = learner.points(dq, start)
    run_ns = round(exp.cfg.hardware.run_up * 1e9)
    assert p.start_ns == start - run_ns  # the stamp is the run-up's start
    assert np.all(np.diff(p.t_ns) > 0) and p.t_ns[0] == 0
    assert np.all(p.qd[0] == 0) and np.all(np.abs(p.qd[-1]) <= EPS32)  # a JTC accepts it
    i0 = int(np.searchsorted(p.t_ns, run_ns))
    np.testing.assert_allclose(p.q[i0], exp.ref.q[0] + dq[0], atol=1e-12)
    i1 = int(np.searchsorted(p.t_ns, run_ns + (exp.n_samples - 1) * exp.period_ns))
    np.testing.assert_allclose(p.q[i1], exp.ref.q[-1] + dq[-1], atol=1e-12)
    np.testing.assert_allclose(learner.target(dq), p.q[0])  # homing goes to the run-up
    assert p.effort is None


def test_effort_interface_carries_inverse_dynamics_and_the_learned_reference() -> None:
    exp = experiment(command_interfaces=["position", "effort"])
    learner = make_learner(exp)
    assert isinstance(learner, EffortLearner) and learner.unit == "rad"
    dq = np.full((exp.n_samples, 4), 0.01)
    p = learner.points(dq, 10**9)
    i0 = int(np.searchsorted(p.t_ns, round(exp.cfg.hardware.run_up * 1e9)))
    np.testing.assert_allclose(p.effort[i0], exp.tau_id[0], atol=1e-12)
    np.testing.assert_allclose(p.q[i0], exp.ref.q[0] + 0.01, atol=1e-12)
    np.testing.assert_allclose(learner.target(dq), p.q[0])
    np.testing.assert_allclose(p.effort[-1], exp.model.gravity(p.q[-1]))  # at rest: gravity


def test_homing_and_hold() -> None:
    exp = experiment()
    p = homing_points(exp, np.array([0.3, -0.6, 0.5, 0.2]), np.zeros(4), 2.0, 0)
    assert p.start_ns == 0 and p.t_ns[-1] == 2_000_000_000
    np.testing.assert_allclose(p.q[-1], 0.0, atol=1e-15)
    assert np.all(p.qd[-1] == 0)
    h = hold_points(np.ones(4))
    assert h.t_ns.tolist() == [0] and h.qd is None and h.start_ns == 0


def test_bad_interfaces_are_named() -> None:
    cfg = experiment().cfg
    with pytest.raises(IlcConfigError, match="command_interfaces"):
        check_interfaces(cfg.replace(hardware={"command_interfaces": ["velocity"]}))
    with pytest.raises(IlcConfigError, match="trajectory_topic"):
        check_interfaces(cfg.replace(hardware={"command_interfaces": ["position"],
                                               "trajectory_topic": "arm_controller/x"}))


def test_message_round_trips_through_rclpy_and_yaml() -> None:
    exp = experiment(command_interfaces=["position", "effort"])
    learner = make_learner(exp)
    p = learner.points(np.zeros((exp.n_samples, 4)), 1_234_567_890_123)
    msg = points_msg(p, exp.joints)
    assert msg.header.stamp.sec == 1233 and msg.header.stamp.nanosec == 567_890_123  # run-up
    back = points_from_msg(from_yaml(to_yaml(msg)), exp.joints)
    for a, b in ((p.q, back.q), (p.qd, back.qd), (p.qdd, back.qdd), (p.effort, back.effort)):
        assert np.array_equal(a, b)  # repr floats: exact
    assert np.array_equal(p.t_ns, back.t_ns) and back.start_ns == p.start_ns
    assert from_yaml(to_yaml(msg)) == msg
    reordered = points_from_msg(msg, ["joint4", "joint3", "joint2", "joint1"])
    assert np.array_equal(reordered.q, p.q[:, ::-1])
    p.q[3, 1] = np.nan
    with pytest.raises(IlcValueError, match="non-finite"):
        points_msg(p, exp.joints)
    with pytest.raises(IlcValueError, match="no field"):
        from_yaml("header: {}\nbogus: 1\n")


def test_the_stock_omx_configuration() -> None:
    from pathlib import Path

    from ilc_ros.core.config.schema import load_config

    cfg = load_config(Path(__file__).parents[2] / "config" / "hardware_trajectory.yaml")
    hw = cfg.hardware
    assert hw.interface == "trajectory" and hw.command_interfaces == ("position",)
    assert hw.trajectory_topic == "/arm_controller/joint_trajectory"
    assert cfg.trial.rate == 100.0  # the vendor's controller manager update_rate
    assert list(cfg.robot.joints) == ["joint1", "joint2", "joint3", "joint4"]
    assert isinstance(make_learner(Experiment(cfg)), ReferenceLearner)
