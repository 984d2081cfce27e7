"""Unit tests of the model law and the design check, against identities."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from ilc_ros.core.config.schema import load_config, validate_config
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.filters import QFilter
from ilc_ros.core.laws.design import design_check, loop_matrices
from ilc_ros.core.laws.model_law import ModelLaw, error_from_feedback, linearise
from ilc_ros.core.sim.experiment import Experiment

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "config"


def _exp(name: str, duration: float, *overrides: str) -> Experiment:
    return Experiment(load_config(CONFIGS / name, list(overrides)), duration)


def test_linearisation_matches_finite_differences() -> None:
    exp = _exp("hardware.yaml", 1.0)  # it states its armature
    lin = linearise(exp.model, exp.ref)
    m, h = exp.model, 1e-6
    for i in (0, 57, 143):
        q, v, a = exp.ref.q[i], exp.ref.qd[i], exp.ref.qdd[i]
        dq = np.column_stack([(m.rnea(q + h * e, v, a) - m.rnea(q - h * e, v, a)) / (2 * h)
                              for e in np.eye(m.n)])
        dv = np.column_stack([(m.rnea(q, v + h * e, a) - m.rnea(q, v - h * e, a)) / (2 * h)
                              for e in np.eye(m.n)])
        np.testing.assert_allclose(lin.stiffness[i], dq, atol=1e-6)
        np.testing.assert_allclose(lin.damping[i], dv, atol=1e-6)
        # the mass matrix includes the armature the config states
        arm = np.asarray(exp.cfg.robot.armature)
        assert arm.min() > 0
        np.testing.assert_allclose(np.diag(lin.mass[i]),
                                   np.diag(m.mass_matrix(q)), rtol=1e-12)
        free = _exp("hardware.yaml", 1.0, "robot.armature=0.0")
        np.testing.assert_allclose(np.diag(lin.mass[i]) - np.diag(free.model.mass_matrix(q)),
                                   arm, rtol=1e-9)


@pytest.mark.parametrize("velocity", ["filtered", "measured"])
def test_error_recovered_from_the_feedback(velocity: str) -> None:
    exp = _exp("model.yaml", 1.0, "plant.sensor_resolution=1.5339808e-3",
               f"controller.velocity={velocity}")
    d = exp.run_trial(exp.zero_memory(), 0, exp.make_plant(), exp.make_pd())
    c = exp.cfg.controller
    e = error_from_feedback(d.tau_fb, exp.ref, c.kp, c.kd, exp.period, velocity,
                            c.velocity_cutoff)
    e_meas = exp.ref.q - d.q_meas
    if velocity == "filtered":  # the PD's own path inverted: exact
        np.testing.assert_allclose(e, e_meas, rtol=0, atol=1e-12)
    else:  # an estimate: within a few encoder counts of the reading
        assert np.abs(e - e_meas).max() < 5e-3
        assert np.sqrt(np.mean((e - e_meas) ** 2)) < 1e-3


def test_inverse_model_converges_in_one_trial_on_a_linear_plant() -> None:
    # joint1 alone, no gravity: J q̈ = tau with J constant, no friction, ideal sensor; the
    # ID is then perfect, so a repetitive torque disturbance makes the error to learn
    cfg = validate_config({
        "robot": {"joints": ["joint1"], "gravity": [0.0, 0.0, 0.0], "effort_limit": 100.0},
        "trajectory": {"amplitude": 1.0, "omega": 3.0, "phase": 0.5, "offset": 0.0},
        "trial": {"duration": 2.0},
        "learning": {"law": "model", "feedforward_limit": 100.0},
        "plant": {"disturbance_amplitude": 0.05, "disturbance_omega": 2.0}}, CONFIGS)
    exp = Experiment(cfg)
    plant, pd = exp.make_plant(), exp.make_pd()
    c = exp.cfg.controller
    nyq = 0.45 * exp.rate  # "no Q": a pass-band to 450 Hz at 1 kHz
    law = ModelLaw(exp.model, lambda n: exp.ref, exp.period, c.kp, c.kd, c.velocity,
                   c.velocity_cutoff, lambda n: QFilter(nyq, exp.rate, 8), 1.0, 0.5)
    d0 = exp.run_trial(exp.zero_memory(), 0, plant, pd)
    d1 = exp.run_trial(law.update(exp.zero_memory(), d0.tau_fb), 1, plant, pd)
    assert d0.rmse[0] > 1e-3
    assert d1.rmse[0] < 0.02 * d0.rmse[0], (d0.rmse, d1.rmse)


def test_loop_matrices_match_a_hand_discretisation() -> None:
    # double integrator, PD on the sample, zero-order hold, no delay
    j, kp, kd, t = 0.01, 8.0, 0.1, 1e-3
    a, bw, _ = loop_matrices(j, 0.0, 0.0, kp, kd, t, 0.0, "measured", 0.0)
    phi = np.array([[1.0, t], [0.0, 1.0]])
    g = np.array([t * t / (2 * j), t / j])
    want = phi + np.outer(g, [-kp, -kd])
    np.testing.assert_allclose(a[:2, :2], want, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(bw[:2], g, rtol=1e-9)
    # a stiffer D term at the same rate: spectral radius beyond 1
    a2 = loop_matrices(j, 0.0, 0.0, kp, 60.0 * j / t, t, 0.0, "measured", 0.0)[0]
    assert np.max(np.abs(np.linalg.eigvals(a2))) > 1.0
    # a sample of delay adds a state and lowers the margin
    a3 = loop_matrices(j, 0.0, 0.0, kp, kd, t, t, "measured", 0.0)[0]
    assert a3.shape[0] == a.shape[0] + 1
    assert math.isfinite(float(np.max(np.abs(np.linalg.eigvals(a3)))))


@pytest.mark.parametrize("name", ["paper.yaml", "robust.yaml", "model.yaml", "hardware.yaml"])
def test_shipped_designs_pass_the_check(name: str) -> None:
    exp = _exp(name, 5.0)
    rep = design_check(exp.cfg, exp.model, exp.ref)
    assert np.all(rep.rho < 1.0)
    assert len(rep.lines) == exp.n + 2
    if name in ("model.yaml", "hardware.yaml"):
        assert rep.q_cutoff is not None and rep.factor < 1.0


def test_check_refuses_an_unstable_pd_loop() -> None:
    exp = _exp("hardware.yaml", 5.0, "controller.kd=2.0")
    with pytest.raises(IlcConfigError, match="PD loop unstable at 200 Hz") as err:
        design_check(exp.cfg, exp.model, exp.ref)
    assert err.value.key == "controller.kd"
    assert "robot.armature" in str(err.value) and "\n" not in str(err.value)


def test_check_refuses_a_law_that_diverges_on_its_own_model() -> None:
    exp = _exp("robust.yaml", 5.0, "learning.q_cutoff=40.0")
    with pytest.raises(IlcConfigError, match="diverges even on its own model") as err:
        design_check(exp.cfg, exp.model, exp.ref)
    assert err.value.key == "learning.q_cutoff"


def test_armature_decides_the_model_law_and_the_check() -> None:
    # less stated uncertainty lets the model law learn a wider band
    lo = _exp("hardware.yaml", 5.0, "design.mass_uncertainty=0.1")
    hi = _exp("hardware.yaml", 5.0, "design.mass_uncertainty=1.0")
    f_lo = design_check(lo.cfg, lo.model, lo.ref).q_cutoff
    f_hi = design_check(hi.cfg, hi.model, hi.ref).q_cutoff
    assert f_lo is not None and f_hi is not None and f_lo > f_hi
    # without the armature the wrist's gain margin shrinks
    a = _exp("hardware.yaml", 5.0)
    b = _exp("hardware.yaml", 5.0, "robot.armature=0.0")
    m_a = design_check(a.cfg, a.model, a.ref).gain_margin
    m_b = design_check(b.cfg, b.model, b.ref).gain_margin
    assert m_b[3] < m_a[3]
