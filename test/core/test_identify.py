"""Identities of the identification: the regressor is the dynamics, a fit recovers it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ilc_ros.core.config.schema import load_config
from ilc_ros.core.errors import IlcShapeError, IlcValueError
from ilc_ros.core.model.identify import consistent, identify, regressor
from ilc_ros.core.model.robot import RobotModel
from ilc_ros.core.model.urdf_inertia import body_parts, write_urdf
from ilc_ros.core.sim.experiment import Experiment, build_model

REPO = Path(__file__).resolve().parents[2]
PROJECT_URDF = REPO / "ilc_ros" / "urdf" / "open_manipulator_x.urdf"
OMX_JOINTS = ("joint1", "joint2", "joint3", "joint4")
VC = 0.02  # Coulomb smoothing velocity [rad/s]


def _true_arm(base: RobotModel) -> RobotModel:
    arm = base.scaled(1.3, 1.1).with_payload(0.06, "end_effector_link", (0.03, 0.0, 0.01))
    arm.model.armature = np.array([0.006, 0.005, 0.003, 0.0025])
    return arm


def _sines(rate: float, seconds: float, scale: float = 1.0) -> tuple[np.ndarray, ...]:
    """q, q̇, q̈ (N, 4) of eq. 33-like sines, with a second tone so that more is excited."""
    t = np.arange(int(seconds * rate))[:, None] / rate
    amp = np.array([2.0, 0.7, 0.7, 1.0]) * scale
    w = np.array([0.4, 0.6, 1.5, 1.0])
    q = amp * np.sin(w * t) + 0.2 * np.sin(3.1 * w * t + 1.0)
    v = amp * w * np.cos(w * t) + 0.2 * 3.1 * w * np.cos(3.1 * w * t + 1.0)
    a = -amp * w**2 * np.sin(w * t) - 0.2 * (3.1 * w) ** 2 * np.sin(3.1 * w * t + 1.0)
    return q, v, a


def _torque(arm: RobotModel, q: np.ndarray, v: np.ndarray, a: np.ndarray,
            viscous: np.ndarray, coulomb: np.ndarray) -> np.ndarray:
    rig = np.array([arm.rnea(q[k], v[k], a[k]) for k in range(q.shape[0])])
    return rig + viscous * v + coulomb * np.tanh(v / VC)


@pytest.fixture(scope="module")
def nominal() -> RobotModel:
    m = RobotModel.from_urdf(PROJECT_URDF, OMX_JOINTS)
    m.model.armature = np.full(4, 0.004)
    return m


def test_regressor_times_the_parameters_is_the_dynamics(nominal: RobotModel) -> None:
    rng = np.random.default_rng(1)
    q, v, a = (rng.uniform(-1.5, 1.5, (7, 4)) for _ in range(3))
    b, fc = np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.05, 0.0, 0.07, 0.01])
    y = regressor(nominal, q, v, a, VC)
    theta = np.concatenate([nominal.model.inertias[i].toDynamicParameters()
                            for i in range(1, 5)] + [nominal.model.armature, b, fc])
    want = _torque(nominal, q, v, a, b, fc)
    np.testing.assert_allclose((y @ theta).reshape(7, 4), want, rtol=0, atol=1e-12)


def test_regressor_follows_the_callers_joint_order() -> None:
    flipped = RobotModel.from_urdf(PROJECT_URDF, OMX_JOINTS[::-1])
    plain = RobotModel.from_urdf(PROJECT_URDF, OMX_JOINTS)
    q, v, a = (np.array([[0.1, 0.4, -0.3, 0.7]]) * s for s in (1.0, 2.0, -3.0))
    y_plain = regressor(plain, q, v, a, VC)
    y_flip = regressor(flipped, q[:, ::-1], v[:, ::-1], a[:, ::-1], VC)
    np.testing.assert_allclose(y_flip[:, :40], y_plain[::-1, :40], atol=1e-14)


def test_fit_reproduces_a_heavier_arm_it_did_not_know(nominal: RobotModel) -> None:
    rate = 500.0
    arm = _true_arm(nominal)
    b, fc = np.array([0.15, 0.45, 0.3, 0.12]), np.array([0.05, 0.1, 0.08, 0.04])
    q = _sines(rate, 12.0)[0]
    # tau[i] is held over [t_i, t_i+1): its value there is the torque half a sample on
    qh, vh, ah = _sines(rate, 12.0 + 0.5 / rate)
    half = np.array([np.interp(np.arange(len(q)) + 0.5, np.arange(len(qh)), c)
                     for c in _torque(arm, qh, vh, ah, b, fc).T]).T
    ident = identify(nominal, q, half, rate, coulomb_velocity=VC,
                     payload_frame="end_effector_link")
    assert all(consistent(p) for p in ident.identified)
    assert np.all(ident.residual < 0.05 * ident.residual_nominal), ident.residual
    np.testing.assert_allclose(ident.viscous, b, atol=0.02)
    # On motions it was not fitted on, the refined model's rigid-body torque is far
    # closer to the true arm's than the URDF's is.
    refined = ident.refined(nominal)
    q2, v2, a2 = _sines(rate, 6.0, scale=0.6)
    true = _torque(arm, q2, v2, a2, 0 * b, 0 * fc)
    off_nominal = np.sqrt(np.mean((_torque(nominal, q2, v2, a2, 0 * b, 0 * fc) - true) ** 2))
    off_refined = np.sqrt(np.mean((_torque(refined, q2, v2, a2, 0 * b, 0 * fc) - true) ** 2))
    assert off_refined < 0.2 * off_nominal, (off_refined, off_nominal)


def test_fit_from_an_offline_trial_improves_the_inverse_dynamics() -> None:
    cfg = load_config(REPO / "config" / "hardware.yaml", [
        "trial.duration=8", "trial.run_up=0", "plant.mass_scale=1.3",
        "plant.inertia_scale=1.1", "plant.payload_mass=0.06",
        "plant.armature=[0.006, 0.005, 0.003, 0.0025]",
        "plant.viscous=[0.15, 0.45, 0.3, 0.12]", "plant.coulomb=[0.05, 0.1, 0.08, 0.04]",
        "plant.sensor_resolution=1.5339808e-3", "plant.velocity_resolution=0.023981"])
    exp = Experiment(cfg)
    data = exp.run_trial(exp.zero_memory(), 0, exp.make_plant(), exp.make_pd(),
                         exp.make_envelope())
    model = build_model(cfg)
    ident = identify(model, data.q_meas, data.tau_cmd, cfg.trial.rate,
                     payload_frame="end_effector_link")
    assert np.all(ident.residual < 0.5 * ident.residual_nominal), ident.residual
    truth = exp.make_plant().model  # the plant's rigid bodies and armature
    ref, refined = exp.ref, ident.refined(model)

    def off(m: RobotModel) -> float:
        tau = [m.rnea(ref.q[k], ref.qd[k], ref.qdd[k]) for k in range(0, len(ref.q), 10)]
        want = [truth.rnea(ref.q[k], ref.qd[k], ref.qdd[k]) for k in range(0, len(ref.q), 10)]
        return float(np.sqrt(np.mean((np.array(tau) - np.array(want)) ** 2)))

    assert off(refined) < 0.5 * off(model), (off(refined), off(model))


def test_the_urdfs_links_add_up_to_the_models_bodies(nominal: RobotModel) -> None:
    parts = body_parts(PROJECT_URDF, OMX_JOINTS)
    assert [p.joint for p in parts] == list(OMX_JOINTS)
    assert set(parts[3].links) == {"link5", "gripper_left_link", "gripper_right_link",
                                   "end_effector_link"}
    for i, p in enumerate(parts, start=1):
        np.testing.assert_allclose(p.point + p.rotational,
                                   nominal.model.inertias[i].toDynamicParameters(),
                                   rtol=1e-12, atol=1e-15)


def test_a_urdf_written_back_loads_as_the_refined_model(nominal: RobotModel,
                                                         tmp_path: Path) -> None:
    rate = 500.0
    q, v, a = _sines(rate, 8.0)
    tau = _torque(_true_arm(nominal), q, v, a, np.zeros(4), np.zeros(4))
    parts = body_parts(PROJECT_URDF, OMX_JOINTS)
    ident = identify(nominal, q, tau, rate, payload_frame="end_effector_link",
                     parts={p.joint: (p.point, p.rotational) for p in parts})
    # link 1 (on the vertical axis) hardly moves a torque: it keeps the URDF's mass
    assert abs(ident.mass_scale[0] - 1) < 1e-3, ident.mass_scale
    assert ident.payload > 0.01, ident.payload
    assert ident.total_mass()[1] > 1.1 * ident.total_mass()[0], ident.total_mass()
    write_urdf(PROJECT_URDF, tmp_path / "id.urdf", parts, ident.mass_scale,
               ident.inertia_scale, ident.payload, "end_effector_link")
    loaded = RobotModel.from_urdf(tmp_path / "id.urdf", OMX_JOINTS)
    refined = ident.refined(nominal)
    loaded.model.armature = refined.model.armature
    for k in range(0, len(q), 400):
        np.testing.assert_allclose(loaded.rnea(q[k], v[k], a[k]),
                                   refined.rnea(q[k], v[k], a[k]), rtol=1e-9, atol=1e-12)
    # unit scales and no payload write the same arm back
    write_urdf(PROJECT_URDF, tmp_path / "same.urdf", parts, np.ones(4), np.ones(4))
    same = RobotModel.from_urdf(tmp_path / "same.urdf", OMX_JOINTS)
    bare = RobotModel.from_urdf(PROJECT_URDF, OMX_JOINTS)
    np.testing.assert_allclose(same.rnea(q[5], v[5], a[5]), bare.rnea(q[5], v[5], a[5]),
                               rtol=1e-12, atol=1e-14)


def test_links_of_another_urdf_are_refused(nominal: RobotModel) -> None:
    parts = {p.joint: (2 * p.point, p.rotational) for p in body_parts(PROJECT_URDF,
                                                                      OMX_JOINTS)}
    q = _sines(200.0, 3.0)[0]
    with pytest.raises(IlcValueError, match="do not add up"):
        identify(nominal, q, np.zeros_like(q), 200.0, parts=parts)


def test_bad_input_raises_named_errors(nominal: RobotModel) -> None:
    q, v, a = _sines(200.0, 2.0)
    tau = _torque(nominal, q, v, a, np.zeros(4), np.zeros(4))
    with pytest.raises(IlcShapeError, match="expected the same"):
        identify(nominal, q, tau[:-1], 200.0)
    with pytest.raises(IlcShapeError, match=r"expected \(N, 4\)"):
        identify(nominal, q[:, :3], tau[:, :3], 200.0)
    with pytest.raises(IlcValueError, match="cutoff"):
        identify(nominal, q, tau, 200.0, cutoff_hz=150.0)
    few = q.copy()
    few[30:] = np.nan
    with pytest.raises(IlcValueError, match="only 30 samples"):
        identify(nominal, few, tau, 200.0)


def test_missing_samples_are_not_fitted(nominal: RobotModel) -> None:
    rate = 500.0
    q, v, a = _sines(rate, 8.0)
    tau = _torque(nominal, q, v, a, np.zeros(4), np.zeros(4))
    gappy = q.copy()
    gappy[1500:1530] = np.nan
    gappy[2000, 2] = np.nan
    full, holed = identify(nominal, q, tau, rate), identify(nominal, gappy, tau, rate)
    assert holed.samples < full.samples
    assert np.all(np.isfinite(holed.tau_identified))
    np.testing.assert_allclose(holed.residual, full.residual, atol=2e-3)
