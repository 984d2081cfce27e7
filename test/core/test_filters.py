"""The zero-phase Q-filter of the robust law."""

from __future__ import annotations

import numpy as np
import pytest
from ilc_ros.core.errors import IlcConfigError, IlcShapeError
from ilc_ros.core.filters import QFilter

RATE = 1000.0
T = np.arange(20_000) / RATE  # a 20 s trial at 1 kHz


def test_constant_passes_unchanged() -> None:
    f = QFilter(2.5, RATE, 2)
    x = np.tile([0.3, -1.7, 4.1, 1e-3], (len(T), 1))
    np.testing.assert_allclose(f(x), x, rtol=1e-12, atol=0)


@pytest.mark.parametrize("order", [1, 2, 4, 8])
@pytest.mark.parametrize("cutoff", [0.5, 2.5, 100.0])
def test_dc_gain_is_one(order: int, cutoff: float) -> None:
    sos = QFilter(cutoff, RATE, order).sos
    dc = np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1))
    assert abs(dc - 1.0) <= 4 * np.finfo(float).eps


def test_constant_memory_is_a_fixed_point_over_many_passes() -> None:
    # The robust law applies Q once per trial: a constant must not drift over 100 trials.
    f = QFilter(2.5, RATE, 2)
    x = np.full((2000, 2), 0.7)
    y = x
    for _ in range(100):
        y = f(y)
    np.testing.assert_allclose(y, x, rtol=1e-12)


def test_attenuates_a_sine_well_above_cutoff() -> None:
    f = QFilter(2.5, RATE, 2)
    x = np.sin(2 * np.pi * 25.0 * T)[:, None]  # a decade above: |H|² = 1 / (1 + 10⁴)
    y = f(x)[1000:-1000]  # away from the edges
    assert np.max(np.abs(y)) < 2e-4


def test_passes_a_sine_well_below_cutoff() -> None:
    f = QFilter(2.5, RATE, 2)
    x = np.sin(2 * np.pi * 0.25 * T)[:, None]
    y = f(x)[1000:-1000]
    np.testing.assert_allclose(y, x[1000:-1000], rtol=0, atol=2e-4)


def test_zero_phase() -> None:
    f = QFilter(2.5, RATE, 2)
    x = np.sin(2 * np.pi * 1.0 * T)  # 1 Hz: a one-way 2nd-order pass lags it by ~36 ms
    y = f(x[:, None])[:, 0]
    mid = slice(2000, 18000)
    # Peaks line up to the sample ...
    period = round(RATE / 1.0)
    for k in range(3, 17):
        win = slice(k * period, (k + 1) * period)
        assert np.argmax(y[win]) == np.argmax(x[win])
    # ... and the cross-correlation peaks at lag 0.
    lags = np.arange(-50, 51)
    corr = [np.dot(x[mid], np.roll(y, -lag)[mid]) for lag in lags]
    assert lags[int(np.argmax(corr))] == 0


def test_columns_are_filtered_independently() -> None:
    f = QFilter(2.5, RATE, 2)
    rng = np.random.default_rng(3)
    x = rng.normal(size=(3000, 3))
    y = f(x)
    for j in range(3):
        np.testing.assert_allclose(f(x[:, [j]])[:, 0], y[:, j], rtol=0, atol=1e-15)


def test_short_signal_is_filtered() -> None:
    f = QFilter(2.5, RATE, 2)
    y = f(np.ones((5, 2)))  # shorter than the default pad length
    np.testing.assert_allclose(y, 1.0, rtol=1e-12)


@pytest.mark.parametrize("cutoff", [500.0, 501.0, 1e6, 0.0, -1.0])
def test_bad_cutoff_raises(cutoff: float) -> None:
    with pytest.raises(IlcConfigError) as info:
        QFilter(cutoff, RATE, 2)
    assert info.value.key == "learning.q_cutoff"
    assert "Nyquist" in str(info.value)


@pytest.mark.parametrize("order", [0, 9])
def test_bad_order_raises(order: int) -> None:
    with pytest.raises(IlcConfigError) as info:
        QFilter(2.5, RATE, order)
    assert info.value.key == "learning.q_order"


def test_one_dimensional_input_raises() -> None:
    with pytest.raises(IlcShapeError):
        QFilter(2.5, RATE)(np.ones(100))
