"""Unit tests of the reference-update law, its servo model, design check and resampling."""

from __future__ import annotations

import numpy as np
import pytest
from ilc_ros.core.errors import IlcShapeError, IlcValueError
from ilc_ros.core.filters import QFilter
from ilc_ros.core.laws.reference_ilc import (
    ReferenceLaw,
    ServoModel,
    design_reference_law,
    identify_servo,
    resample,
)
from scipy.signal import lfilter

RATE = 100.0
T = 1.0 / RATE


def unit_model(n: int = 2, delay: int = 0) -> ServoModel:
    return ServoModel(np.zeros(n), np.ones(n), np.zeros(n), np.full(n, delay), T, np.zeros(n))


def law(n_s: int = 400, gain: float = 0.5, lead: int = 0, limit: float = 1.0) -> ReferenceLaw:
    q_des = np.zeros((n_s, 2))
    return ReferenceLaw(q_des, [gain, gain], np.array([lead, lead]), QFilter(4.0, RATE),
                        [limit, limit], [-2.0, -2.0], [2.0, 2.0])


def test_resample_passes_grid_samples_and_interpolates_lines_exactly() -> None:
    start, period = 10_000, 10_000_000
    grid = start + np.arange(50) * period
    vals = np.column_stack([np.arange(50.0), -np.arange(50.0)])
    assert np.array_equal(resample(grid, vals, start, period, 50, period), vals)
    off = grid + 3_000_000  # an arm's own clock, 3 ms after each grid point
    line = (off - start)[:, None] * np.array([[1e-9, 2e-9]])
    out = resample(off, line, start, period, 50, 2 * period)
    expect = (grid - start)[:, None] * np.array([[1e-9, 2e-9]])
    assert np.isnan(out[0]).all()  # before the first sample: not invented
    np.testing.assert_allclose(out[1:], expect[1:], rtol=0, atol=1e-15)


def test_resample_leaves_silences_longer_than_the_gap_empty() -> None:
    period = 10_000_000
    t = np.r_[np.arange(10), np.arange(30, 40)] * period
    out = resample(t, np.ones((20, 1)), 0, period, 40, 3 * period)
    assert np.isnan(out[11:29]).all() and not np.isnan(out[:10]).any()
    assert not np.isnan(out[30:40]).any()
    with pytest.raises(IlcValueError):
        resample(t[::-1], np.ones((20, 1)), 0, period, 40, period)


def test_identify_servo_recovers_a_lag_with_dead_time() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(1500) * T
    u = np.column_stack([0.8 * np.sin(1.5 * t), 0.5 * np.sin(0.6 * t + 1.0)])
    y = np.empty_like(u)
    for j, (p, d, off) in enumerate(((0.4, 2, -0.01), (0.7, 0, 0.02))):
        shifted = np.r_[np.full(d, u[0, j]), u[:len(t) - d, j]]
        y[:, j] = lfilter([1 - p], [1, -p], shifted - u[0, j]) + u[0, j] + off
    y = np.round((y + 1e-4 * rng.standard_normal(y.shape)) / 1.534e-3) * 1.534e-3  # encoder
    m = identify_servo(u, y, T)
    assert m.delay.tolist() == [2, 0]
    np.testing.assert_allclose(m.a, [0.4, 0.7], atol=0.03)
    np.testing.assert_allclose(m.dc_gain(), [1.0, 1.0], atol=0.01)
    np.testing.assert_allclose(m.c, [-0.01, 0.02], atol=2e-3)
    with pytest.raises(IlcShapeError):
        identify_servo(u[:5], y[:5], T)


def test_update_without_error_keeps_a_smooth_correction() -> None:
    lw = law()
    dq = np.full((400, 2), 0.01)  # a constant passes the Q-filter bit for bit
    assert np.array_equal(lw.update(dq, np.zeros_like(dq)), dq)


def test_update_adds_the_error_advanced_by_the_lead_and_bounded() -> None:
    lw = law(gain=0.5, lead=3, limit=0.02)
    e = np.zeros((400, 2))
    e[200:, 0] = 0.01  # a step at sample 200
    out = lw.update(np.zeros_like(e), e)
    assert abs(out[196, 0] - 0.0025) < 1e-3  # half-way (zero-phase Q) three samples early
    assert out[399, 0] == pytest.approx(0.005, abs=1e-4)
    big = lw.update(np.zeros_like(e), e * 100)
    assert np.max(np.abs(big)) <= 0.02 + 1e-15  # |dq| bound
    near = ReferenceLaw(np.full((400, 2), 1.95), [1.0, 1.0], np.zeros(2, dtype=int),
                        QFilter(4.0, RATE), [1.0, 1.0], [-2.0, -2.0], [2.0, 2.0])
    assert np.max(1.95 + near.update(np.zeros_like(e), e * 10)) <= 2.0  # joint limits


def test_update_rejects_bad_shapes() -> None:
    with pytest.raises(IlcShapeError):
        law().update(np.zeros((400, 2)), np.zeros((399, 2)))


def test_design_check_of_a_unit_servo_is_one_minus_gain() -> None:
    rho = law(gain=0.9).design_check(unit_model())
    np.testing.assert_allclose(rho, [0.1, 0.1], atol=1e-12)


def test_identified_design_leads_by_the_dead_time_and_contracts() -> None:
    q = np.zeros((400, 2))
    lw, rho = design_reference_law(q, T, 0.9, 0.0, "identify", QFilter(4.0, RATE), [0.1, 0.1],
                                   [-2, -2], [2, 2], unit_model(delay=3))
    assert lw.lead.tolist() == [3, 3]
    assert rho is not None and np.all(rho < 0.11)
    # the same servo with no lead (fixed design) contracts less or not at all
    _, rho0 = design_reference_law(q, T, 0.9, 0.0, "fixed", QFilter(4.0, RATE), [0.1, 0.1],
                                   [-2, -2], [2, 2], unit_model(delay=3))
    assert rho0 is not None and np.all(rho0 > rho)


def test_a_design_that_cannot_contract_is_halved_then_stopped() -> None:
    q = np.zeros((400, 2))
    lw, rho = design_reference_law(q, T, 2.5, 0.0, "fixed", QFilter(4.0, RATE), [0.1, 0.1],
                                   [-2, -2], [2, 2], unit_model())
    np.testing.assert_allclose(lw.gain, [1.25, 1.25])  # one halving: |1 - 1.25| < 1
    assert rho is not None and np.all(rho < 1)
    inverted = ServoModel(np.zeros(2), -np.ones(2), np.zeros(2), np.zeros(2, dtype=int), T,
                          np.zeros(2))
    lw, rho = design_reference_law(q, T, 0.9, 0.0, "fixed", QFilter(4.0, RATE), [0.1, 0.1],
                                   [-2, -2], [2, 2], inverted)
    assert lw.gain.tolist() == [0.0, 0.0]  # no L makes 1 + L contract: that joint stops
    with pytest.raises(IlcValueError):
        design_reference_law(q, T, 0.9, 0.0, "identify", QFilter(4.0, RATE), [0.1, 0.1],
                             [-2, -2], [2, 2], None)
