"""The simulated arm: integration, friction, saturation, sensor and disturbances."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ilc_ros.core.errors import IlcConfigError, IlcShapeError, IlcValueError
from ilc_ros.core.model.robot import RobotModel
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.core.sim.plant import Disturbance, Friction, Plant, SensorModel

Sampler = Callable[[RobotModel, int, np.random.Generator], np.ndarray]
PERIOD = 1e-3


def make_plant(model: RobotModel, *, substeps: int = 4, integrator: str = "euler",
               limit: float = 4.1, viscous: float = 0.0, coulomb: float = 0.0,
               sensor: SensorModel | None = None, dist: Disturbance | None = None,
               seed: int = 0) -> Plant:
    n = model.n
    return Plant(model, PERIOD, substeps, integrator, np.full(n, limit),
                 Friction(np.full(n, viscous), np.full(n, coulomb), 0.02),
                 sensor or SensorModel(),
                 dist or Disturbance(np.zeros(n), np.ones(n), np.zeros(n)), seed=seed)


def trial0_rmse(paper_config: Callable[..., dict[str, Any]], *overrides: str,
                duration: float = 2.0) -> np.ndarray:
    exp = Experiment(paper_config(*overrides), duration)
    return exp.run_trial(exp.zero_memory(), 0, exp.make_plant(), exp.make_pd()).rmse


# -- physics ------------------------------------------------------------------------------------
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_compensated_arm_at_rest_stays_at_rest(omx: RobotModel, integrator: str,
                                               rng: np.random.Generator,
                                               sample_q: Sampler) -> None:
    z = np.zeros(4)
    for q0 in sample_q(omx, 5, rng):
        plant = make_plant(omx, integrator=integrator)
        plant.reset(q0, z)
        for _ in range(1000):  # 1 s
            plant.step(omx.rnea(plant.q, plant.v, z))  # gravity + Coriolis compensation
        np.testing.assert_allclose(plant.q, q0, rtol=0, atol=1e-10)
        np.testing.assert_allclose(plant.v, 0.0, rtol=0, atol=1e-10)
        assert plant.t == pytest.approx(1.0, abs=1e-9)


def test_uncompensated_arm_falls(omx: RobotModel) -> None:
    # The same start with zero torque must move (the test above is not vacuous).
    plant = make_plant(omx)
    q0 = np.array([0.0, 0.5, 0.3, 0.0])
    plant.reset(q0, np.zeros(4))
    for _ in range(100):
        plant.step(np.zeros(4))
    assert np.max(np.abs(plant.q - q0)) > 1e-2


def test_euler_step_is_semi_implicit(omx: RobotModel) -> None:
    plant = make_plant(omx, substeps=1, viscous=0.1)
    q0, v0 = np.array([0.1, -0.2, 0.3, 0.4]), np.array([0.5, -0.5, 1.0, 0.0])
    tau = np.array([0.1, -0.3, -0.2, 0.05])
    plant.reset(q0, v0)
    plant.step(tau)
    v1 = v0 + PERIOD * omx.aba(q0, v0, tau - 0.1 * v0)
    np.testing.assert_array_equal(plant.v, v1)
    np.testing.assert_array_equal(plant.q, q0 + PERIOD * v1)


def test_rk4_step_is_classic_runge_kutta(omx: RobotModel) -> None:
    plant = make_plant(omx, substeps=1, integrator="rk4")
    q, v = np.array([0.1, -0.2, 0.3, 0.4]), np.array([0.5, -0.5, 1.0, 0.0])
    tau = np.array([0.1, -0.3, -0.2, 0.05])
    plant.reset(q, v)
    plant.step(tau)
    h = PERIOD

    def f(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[4:], omx.aba(x[:4], x[4:], tau)])

    x = np.concatenate([q, v])
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    x1 = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(plant.q, x1[:4], rtol=0, atol=1e-15)
    np.testing.assert_allclose(plant.v, x1[4:], rtol=0, atol=1e-13)


def test_integrators_converge_to_the_same_motion(omx: RobotModel) -> None:
    # Open loop, no friction: a constant torque a little off g(q0), held for 0.5 s; the arm
    # sags by up to 0.65 rad.
    q0 = np.array([0.2, -0.3, 0.4, 0.1])
    tau = omx.gravity(q0) + np.array([0.002, -0.005, 0.003, 0.0005])
    final = {}
    for integ, sub in (("euler", 4), ("euler", 8), ("rk4", 4), ("rk4", 32)):
        plant = make_plant(omx, substeps=sub, integrator=integ)
        plant.reset(q0, np.zeros(4))
        for _ in range(500):
            plant.step(tau)
        final[integ, sub] = plant.q.copy()
    exact = final["rk4", 32]
    assert np.max(np.abs(final["euler", 4] - q0)) > 0.5
    assert np.max(np.abs(final["rk4", 4] - exact)) < 1e-10
    err4 = np.max(np.abs(final["euler", 4] - exact))
    err8 = np.max(np.abs(final["euler", 8] - exact))
    assert err4 < 2e-3  # euler and rk4 agree ...
    assert err8 == pytest.approx(err4 / 2, rel=0.1)  # ... and euler is first order


def test_halving_the_step_barely_changes_trial_0(paper_config: Callable[..., dict[str, Any]]
                                                 ) -> None:
    # Acceptance figure: substeps 4 -> 8 changes trial-0 RMSE of config/paper.yaml < 1 %.
    r4 = trial0_rmse(paper_config)
    r8 = trial0_rmse(paper_config, "plant.substeps=8")
    assert np.all(np.abs(r8 / r4 - 1) < 0.01), (r4, r8)


def test_rk4_and_euler_agree_on_trial_0(paper_config: Callable[..., dict[str, Any]]) -> None:
    r_euler = trial0_rmse(paper_config)
    r_rk4 = trial0_rmse(paper_config, "plant.integrator=rk4")
    assert np.all(np.abs(r_rk4 / r_euler - 1) < 0.01), (r_euler, r_rk4)


class PlainFriction(Friction):
    """Same friction; its type keeps Plant.step off its inlined euler path."""


@pytest.mark.parametrize("coulomb", [0.0, 0.05])
def test_inlined_euler_path_is_the_generic_one_bit_for_bit(omx: RobotModel,
                                                          coulomb: float) -> None:
    plants = []
    for cls in (Friction, PlainFriction):
        plant = make_plant(omx, viscous=0.12)
        plant.friction = cls(np.array([0.12, 0.28, 0.185, 0.15]), np.full(4, coulomb), 0.02)
        plant.reset(np.array([0.1, -0.4, 0.6, 0.2]), np.array([0.3, 0.0, -0.2, 0.5]))
        plants.append(plant)
    for i in range(300):
        tau = omx.gravity(plants[0].q) + 0.2 * np.sin(np.arange(4) + i * 1e-2)
        for plant in plants:
            plant.step(tau)
        assert plants[0].q.tobytes() == plants[1].q.tobytes()
        assert plants[0].v.tobytes() == plants[1].v.tobytes()


def test_friction_opposes_motion() -> None:
    fr = Friction(np.array([0.1, 0.2]), np.array([0.05, 0.0]), 0.02)
    v = np.array([0.3, -1.0])
    np.testing.assert_array_equal(fr(np.zeros(2)), 0.0)
    np.testing.assert_array_equal(fr(-v), -fr(v))
    assert np.all(fr(v) * v > 0)
    np.testing.assert_allclose(fr(np.array([10.0, 10.0])), [1.05, 2.0], rtol=1e-12)


def test_viscous_friction_slows_the_arm(omx: RobotModel) -> None:
    z = np.zeros(4)
    speeds = []
    for viscous in (0.0, 0.2):
        plant = make_plant(omx, viscous=viscous)
        plant.reset(z, np.array([1.0, 0.0, 0.0, 0.0]))  # joint1 spins about the vertical
        for _ in range(200):
            plant.step(omx.rnea(plant.q, plant.v, z))  # compensates all but friction
        speeds.append(plant.v[0])
    assert speeds[0] == pytest.approx(1.0, abs=1e-9)
    # dv/dt = -b v / M11 with M11(0) = 7.6e-3 kg m²: time constant 38 ms, 0.2 s = 5 of them.
    assert 0 < speeds[1] < 0.05


def test_effort_is_saturated(omx: RobotModel) -> None:
    plant = make_plant(omx, limit=1.0)
    plant.reset(np.zeros(4), np.zeros(4))
    plant.step(np.array([5.0, -5.0, 0.5, -0.2]))
    np.testing.assert_array_equal(plant.last_effort, [1.0, -1.0, 0.5, -0.2])


def test_non_finite_effort_raises_and_leaves_state_untouched(omx: RobotModel) -> None:
    plant = make_plant(omx)
    plant.reset(np.full(4, 0.1), np.full(4, 0.2))
    plant.step(omx.gravity(plant.q))
    before = (plant.q.copy(), plant.v.copy(), plant.t, plant.last_effort.copy())
    for bad in (np.nan, np.inf):
        with pytest.raises(IlcValueError, match="tau"):
            plant.step(np.array([0.0, bad, 0.0, 0.0]))
        np.testing.assert_array_equal(plant.q, before[0])
        np.testing.assert_array_equal(plant.v, before[1])
        assert plant.t == before[2]
        np.testing.assert_array_equal(plant.last_effort, before[3])
    with pytest.raises(IlcShapeError):
        plant.step(np.zeros(3))


def test_bad_plant_parameters_raise(omx: RobotModel) -> None:
    with pytest.raises(IlcConfigError, match=r"plant\.integrator"):
        make_plant(omx, integrator="leapfrog")
    with pytest.raises(IlcConfigError, match=r"plant\.substeps"):
        make_plant(omx, substeps=0)


@pytest.mark.parametrize("order", [("joint4", "joint3", "joint2", "joint1"),
                                   ("joint2", "joint4", "joint1", "joint3")])
def test_plant_in_another_joint_order_gives_permuted_motion(
    omx: RobotModel, project_urdf: Path, order: tuple[str, ...]
) -> None:
    perm = np.array([omx.joints.index(j) for j in order])
    other = RobotModel.from_urdf(project_urdf, order)
    plants = [make_plant(omx, viscous=0.05), make_plant(other, viscous=0.05)]
    q0 = np.array([0.1, -0.4, 0.6, 0.2])
    v0 = np.array([0.3, 0.0, -0.2, 0.5])
    plants[0].reset(q0, v0)
    plants[1].reset(q0[perm], v0[perm])
    for i in range(100):
        tau = 0.1 * np.sin(np.arange(4) + i * 1e-2)
        plants[0].step(tau)
        plants[1].step(tau[perm])
    np.testing.assert_allclose(plants[1].q, plants[0].q[perm], rtol=0, atol=1e-12)
    np.testing.assert_allclose(plants[1].v, plants[0].v[perm], rtol=0, atol=1e-10)


# -- sensor -------------------------------------------------------------------------------------
def test_ideal_sensor_reads_the_state_as_copies() -> None:
    q, v = np.array([0.1, 0.2]), np.array([0.3, 0.4])
    qm, vm = SensorModel().measure(q, v, np.random.default_rng(0))
    np.testing.assert_array_equal(qm, q)
    np.testing.assert_array_equal(vm, v)
    assert qm is not q and vm is not v


def test_quantised_sensor_reads_multiples_of_its_resolution(rng: np.random.Generator) -> None:
    res, vres = 1.5339808e-3, 0.02397
    sensor = SensorModel(resolution=res, velocity_resolution=vres)
    q, v = rng.uniform(-3, 3, 1000), rng.uniform(-4.8, 4.8, 1000)
    qm, vm = sensor.measure(q, v, rng)
    np.testing.assert_allclose(qm / res, np.round(qm / res), rtol=0, atol=1e-6)
    np.testing.assert_allclose(vm / vres, np.round(vm / vres), rtol=0, atol=1e-6)
    assert np.max(np.abs(qm - q)) <= res / 2 * (1 + 1e-9)
    assert np.max(np.abs(vm - v)) <= vres / 2 * (1 + 1e-9)
    assert len(np.unique(np.round(qm / res))) > 100  # not everything rounded to one count


def test_sensor_noise_is_seeded(rng: np.random.Generator) -> None:
    sensor = SensorModel(noise=1e-3, velocity_noise=1e-2)
    q, v = np.zeros(4), np.zeros(4)
    a = sensor.measure(q, v, np.random.default_rng(5))
    b = sensor.measure(q, v, np.random.default_rng(5))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert np.all(a[0] != 0) and np.all(a[1] != 0)


def test_plant_measure_applies_its_sensor(omx: RobotModel) -> None:
    res = 1e-2
    plant = make_plant(omx, sensor=SensorModel(resolution=res))
    plant.reset(np.array([0.1234, -0.5678, 0.0049, 0.0051]), np.zeros(4))
    qm, _ = plant.measure()
    np.testing.assert_allclose(qm, [0.12, -0.57, 0.0, 0.01], rtol=0, atol=1e-15)


# -- disturbances -------------------------------------------------------------------------------
def disturbance_trace(omx: RobotModel, seed: int, trial: int, steps: int = 200,
                      amplitude: float = 0.0, noise: float = 0.05) -> np.ndarray:
    dist = Disturbance(np.full(4, amplitude), np.full(4, 3.0), np.full(4, noise), 5.0)
    plant = make_plant(omx, dist=dist, seed=seed)
    plant.reset(np.zeros(4), np.zeros(4), trial)
    out = []
    for _ in range(steps):
        tau = omx.gravity(plant.q)
        plant.step(tau)
        out.append(plant.last_effort - tau)
    return np.array(out)


def test_non_repetitive_disturbance_is_reproducible_per_seed_and_trial(omx: RobotModel) -> None:
    a = disturbance_trace(omx, seed=3, trial=2)
    np.testing.assert_array_equal(a, disturbance_trace(omx, seed=3, trial=2))
    assert not np.allclose(a, disturbance_trace(omx, seed=3, trial=4))
    assert not np.allclose(a, disturbance_trace(omx, seed=4, trial=2))
    assert 0.005 < np.std(a) < 0.1  # band-limited noise of roughly its std


def test_repetitive_disturbance_repeats_every_trial(omx: RobotModel) -> None:
    a = disturbance_trace(omx, seed=3, trial=0, amplitude=0.2, noise=0.0)
    b = disturbance_trace(omx, seed=3, trial=7, amplitude=0.2, noise=0.0)
    np.testing.assert_array_equal(a, b)
    t = np.arange(200) * PERIOD
    np.testing.assert_allclose(a, 0.2 * np.sin(3.0 * t)[:, None] * np.ones(4), atol=1e-15)


def test_reset_restarts_the_noise(omx: RobotModel) -> None:
    dist = Disturbance(np.zeros(4), np.ones(4), np.full(4, 0.05))
    plant = make_plant(omx, dist=dist, seed=1)
    traces = []
    for _ in range(2):
        plant.reset(np.zeros(4), np.zeros(4), trial=0)
        trace = []
        for _ in range(50):
            tau = omx.gravity(plant.q)
            plant.step(tau)
            trace.append(plant.last_effort - tau)
        traces.append(np.array(trace))
    np.testing.assert_array_equal(traces[0], traces[1])
