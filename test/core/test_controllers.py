"""PD feedback with its velocity filter, the torque mix, and the inverse-dynamics table."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ilc_ros.core.control.controllers import PDController, inverse_dynamics_table, mix
from ilc_ros.core.errors import IlcConfigError, IlcShapeError, IlcValueError
from ilc_ros.core.model.robot import RobotModel
from ilc_ros.core.trajectory import ReferenceTable, SineTrajectory

KP = np.array([8.0, 6.0, 4.0, 2.0])
KD = np.array([0.1, 0.2, 0.3, 0.4])


def pd(velocity: str = "measured", cutoff: float = 50.0) -> PDController:
    return PDController(KP, KD, velocity, cutoff)


@pytest.mark.parametrize("velocity", ["measured", "filtered"])
def test_zero_error_gives_zero_torque(velocity: str) -> None:
    c = pd(velocity)
    q = np.array([0.1, -0.2, 0.3, -0.4])
    c.reset()
    for i in range(50):
        tau = c.command(q, np.zeros(4), q, np.zeros(4), i * 1e-3)
        np.testing.assert_array_equal(tau, 0.0)


def test_zero_error_while_moving_gives_zero_torque_measured() -> None:
    c = pd("measured")
    v = np.array([0.5, -1.0, 2.0, 0.1])
    for i in range(20):
        q = v * i * 1e-3
        np.testing.assert_array_equal(c.command(q, v, q, v, i * 1e-3), 0.0)


def test_pd_law_signs_and_gains() -> None:
    c = pd("measured")
    e = np.array([0.01, -0.02, 0.03, -0.04])
    ed = np.array([1.0, 2.0, -3.0, 0.5])
    q_meas, v_meas = np.full(4, 0.2), np.full(4, -0.1)
    tau = c.command(q_meas + e, v_meas + ed, q_meas, v_meas, 0.0)
    np.testing.assert_allclose(tau, KP * e + KD * ed, rtol=1e-12, atol=1e-15)


def test_measured_mode_uses_v_meas_and_ignores_position_history() -> None:
    c = pd("measured")
    z = np.zeros(4)
    v_meas = np.array([0.3, -0.7, 1.1, 0.0])
    # A position jump between samples would swing a differentiating filter; measured
    # mode must not see it.
    c.command(z, z, z, v_meas, 0.0)
    tau = c.command(z, z, z + 0.5, v_meas, 1e-3)
    np.testing.assert_allclose(tau, KP * -0.5 - KD * v_meas, rtol=1e-15)
    assert c.velocity_estimate(z, v_meas, 2e-3) is v_meas


def test_filtered_mode_ignores_v_meas() -> None:
    a, b = pd("filtered"), pd("filtered")
    a.reset()
    b.reset()
    for i in range(10):
        q = np.full(4, 0.01 * i)
        ta = a.command(np.zeros(4), np.zeros(4), q, np.zeros(4), i * 1e-3)
        tb = b.command(np.zeros(4), np.zeros(4), q, np.full(4, 99.0), i * 1e-3)
        np.testing.assert_array_equal(ta, tb)


@pytest.mark.parametrize("dt", [1e-3, 1e-2, 2.5e-4])
def test_filtered_velocity_of_a_ramp_converges_to_its_slope(dt: float) -> None:
    slope = np.array([0.5, -1.0, 2.0, 0.0])
    c = pd("filtered", cutoff=50.0)
    c.reset()  # filter starts at zero: it must climb to the slope
    z = np.zeros(4)
    alpha = math.exp(-2.0 * math.pi * 50.0 * dt)
    est = []
    for i in range(round(0.3 / dt)):
        t = i * dt
        est.append(c.velocity_estimate(slope * t + 0.1, z, t).copy())
    est_arr = np.array(est)
    np.testing.assert_array_equal(est_arr[0], 0.0)  # no history yet: the seed
    # Exact discretisation of the first-order low-pass: error shrinks by alpha per step.
    np.testing.assert_allclose(est_arr[1], (1 - alpha) * slope, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(est_arr[2], (1 - alpha**2) * slope, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(est_arr[-1], slope, rtol=1e-9, atol=1e-12)


def test_filter_is_rate_independent_in_time() -> None:
    # Same ramp at 1 kHz and 100 Hz: after 10 ms both estimates equal (1 - e^(-2π fc t)).
    slope = np.ones(4)
    out = []
    for dt in (1e-3, 1e-2):
        c = pd("filtered", cutoff=20.0)
        c.reset()
        for i in range(round(0.01 / dt) + 1):
            v = c.velocity_estimate(slope * i * dt, slope, i * dt)
        out.append(v.copy())
    np.testing.assert_allclose(out[0], out[1], rtol=1e-12)
    np.testing.assert_allclose(out[0], 1 - math.exp(-2 * math.pi * 20.0 * 0.01), rtol=1e-12)


def test_reset_seeds_and_forgets_the_filter() -> None:
    c = pd("filtered")
    for i in range(5):
        c.velocity_estimate(np.full(4, 0.1 * i), np.zeros(4), i * 1e-3)
    v0 = np.array([1.0, 2.0, 3.0, 4.0])
    c.reset(v0)
    # First sample after reset has no previous position: it returns the seed.
    np.testing.assert_array_equal(c.velocity_estimate(np.full(4, 5.0), np.zeros(4), 0.0), v0)
    v0[:] = 0.0  # the controller keeps its own copy
    np.testing.assert_array_equal(c.velocity_estimate(np.full(4, 5.0), np.zeros(4), 0.0),
                                  [1.0, 2.0, 3.0, 4.0])


def test_repeated_stamp_does_not_divide_by_zero() -> None:
    c = pd("filtered")
    c.reset()
    c.velocity_estimate(np.zeros(4), np.zeros(4), 0.0)
    v = c.velocity_estimate(np.ones(4), np.zeros(4), 0.0)
    assert np.all(np.isfinite(v))


@pytest.mark.parametrize(("kwargs", "key"), [
    ({"kp": [-1.0, 0, 0, 0]}, "controller.kp/kd"),
    ({"kd": [0, 0, -0.1, 0]}, "controller.kp/kd"),
    ({"velocity": "estimated"}, "controller.velocity"),
    ({"cutoff_hz": 0.0}, "controller.velocity_cutoff"),
    ({"cutoff_hz": math.inf}, "controller.velocity_cutoff"),
])
def test_bad_pd_parameters_raise(kwargs: dict[str, object], key: str) -> None:
    args: dict[str, object] = {"kp": KP, "kd": KD, "velocity": "measured", "cutoff_hz": 50.0}
    args.update(kwargs)
    with pytest.raises(IlcConfigError) as info:
        PDController(**args)  # type: ignore[arg-type]
    assert info.value.key == key


def test_pd_gain_shapes_are_checked() -> None:
    with pytest.raises(IlcShapeError):
        PDController(KP, KD[:3])


# -- mix ---------------------------------------------------------------------------------------
def test_mix_sums_and_saturates() -> None:
    limit = np.full(4, 4.1)
    a, b, c = np.array([1.0, 2.0, -3.0, 0.0]), np.array([0.5, 2.5, -1.5, 0.0]), np.ones(4)
    np.testing.assert_array_equal(mix(a, b, c, limit), [2.5, 4.1, -3.5, 1.0])
    np.testing.assert_array_equal(mix(a, b, c, np.full(4, 100.0)), a + b + c)


def test_mix_rejects_non_finite() -> None:
    z = np.zeros(4)
    with pytest.raises(IlcValueError):
        mix(z, np.array([0.0, np.nan, 0.0, 0.0]), z, np.ones(4))
    # Clipping would turn inf into the limit; NaN must still be caught.
    with pytest.raises(IlcValueError), np.errstate(invalid="ignore"):
        mix(np.full(4, np.inf), np.full(4, -np.inf), z, np.ones(4))


# -- inverse dynamics --------------------------------------------------------------------------
def test_inverse_dynamics_table_is_rowwise_rnea(omx: RobotModel) -> None:
    tr = SineTrajectory([0.5, 0.4, 0.3, 0.2], [0.4, 0.6, 1.5, 1.0])
    ref = ReferenceTable.sample(tr, 200, 10_000_000)
    table = inverse_dynamics_table(omx, ref)
    assert table.shape == (200, 4)
    for i in (0, 17, 199):
        np.testing.assert_array_equal(table[i], omx.rnea(ref.q[i], ref.qd[i], ref.qdd[i]))
    # Holding still at q = 0 costs exactly gravity.
    still = ReferenceTable(ref.t[:3], np.zeros((3, 4)), np.zeros((3, 4)), np.zeros((3, 4)))
    np.testing.assert_allclose(inverse_dynamics_table(omx, still),
                               np.tile(omx.gravity(np.zeros(4)), (3, 1)), atol=1e-15)


def test_inverse_dynamics_table_adds_the_models_friction(omx: RobotModel) -> None:
    tr = SineTrajectory([0.5, 0.4, 0.3, 0.2], [0.4, 0.6, 1.5, 1.0])
    ref = ReferenceTable.sample(tr, 200, 10_000_000)
    b, fc = np.array([0.1, 0.2, 0.0, 0.4]), np.array([0.05, 0.0, 0.1, 0.0])
    rigid = inverse_dynamics_table(omx, ref)
    np.testing.assert_array_equal(inverse_dynamics_table(omx, ref, 0 * b, 0 * fc), rigid)
    np.testing.assert_allclose(inverse_dynamics_table(omx, ref, b, fc, 0.05),
                               rigid + b * ref.qd + fc * np.tanh(ref.qd / 0.05),
                               rtol=0, atol=1e-15)
