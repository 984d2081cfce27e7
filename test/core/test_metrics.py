"""Tracking metrics."""

from __future__ import annotations

import numpy as np
import pytest
from ilc_ros.core.errors import IlcShapeError
from ilc_ros.core.metrics import PAPER_TABLE2, max_abs_error, rmse, score


def test_rmse_of_zero_error_is_zero(rng: np.random.Generator) -> None:
    q = rng.normal(size=(500, 4))
    np.testing.assert_array_equal(rmse(q, q.copy()), np.zeros(4))
    np.testing.assert_array_equal(max_abs_error(q, q.copy()), np.zeros(4))


def test_rmse_of_constant_error_is_its_magnitude(rng: np.random.Generator) -> None:
    c = np.array([0.01, -0.02, 3.0, -1e-5])
    z = np.zeros((1000, 4))
    np.testing.assert_allclose(rmse(z + c, z), np.abs(c), rtol=1e-14)
    np.testing.assert_allclose(rmse(z, z + c), np.abs(c), rtol=1e-14)
    np.testing.assert_array_equal(max_abs_error(z - c, z), np.abs(c))
    # On top of a moving reference: only the rounding of q + c - q is left.
    q = rng.normal(size=(1000, 4))
    np.testing.assert_allclose(rmse(q + c, q), np.abs(c), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(max_abs_error(q + c, q), np.abs(c), rtol=1e-12, atol=1e-15)


def test_rmse_of_a_sine_over_whole_periods() -> None:
    t = np.arange(1000) / 1000.0
    e = np.column_stack([0.3 * np.sin(2 * np.pi * 2 * t), 0.1 * np.cos(2 * np.pi * 5 * t)])
    np.testing.assert_allclose(rmse(e, np.zeros_like(e)), [0.3, 0.1] / np.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(max_abs_error(e, np.zeros_like(e)), [0.3, 0.1], rtol=1e-12)


def test_rmse_is_per_joint() -> None:
    q_des = np.zeros((4, 2))
    q = np.array([[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [-1.0, 2.0]])
    np.testing.assert_array_equal(rmse(q_des, q), [1.0, 1.0])
    np.testing.assert_array_equal(max_abs_error(q_des, q), [1.0, 2.0])


@pytest.mark.parametrize(("a", "b"), [((10, 4), (10, 3)), ((10,), (10,)), ((0, 4), (0, 4))])
def test_bad_shapes_raise(a: tuple[int, ...], b: tuple[int, ...]) -> None:
    with pytest.raises(IlcShapeError):
        rmse(np.zeros(a), np.zeros(b))
    with pytest.raises(IlcShapeError):
        max_abs_error(np.zeros(a), np.zeros(b))


def test_paper_table2_copy_is_consistent() -> None:
    before, after = np.array(PAPER_TABLE2["before"]), np.array(PAPER_TABLE2["after_10"])
    assert before.shape == after.shape == (4,)
    assert np.all(after < before) and np.all(after > 0)


def test_score_of_complete_samples_is_rmse_and_max_error(rng: np.random.Generator) -> None:
    a, b = rng.normal(size=(50, 4)), rng.normal(size=(50, 4))
    r, m, count = score(a, b)
    np.testing.assert_array_equal(r, rmse(a, b))
    np.testing.assert_array_equal(m, max_abs_error(a, b))
    assert count == 50


def test_score_ignores_missing_samples(rng: np.random.Generator) -> None:
    a, b = rng.normal(size=(50, 4)), rng.normal(size=(50, 4))
    missing = b.copy()
    missing[10:20] = np.nan
    missing[30, 2] = np.nan  # one field missing: the whole sample is
    keep = np.r_[0:10, 20:30, 31:50]
    r, m, count = score(a, missing)
    np.testing.assert_array_equal(r, rmse(a[keep], b[keep]))
    np.testing.assert_array_equal(m, max_abs_error(a[keep], b[keep]))
    assert count == keep.size


def test_score_of_no_samples_is_nan_and_zero() -> None:
    r, m, count = score(np.zeros((5, 3)), np.full((5, 3), np.nan))
    assert count == 0 and np.isnan(r).all() and np.isnan(m).all() and r.shape == (3,)
    with pytest.raises(IlcShapeError):
        score(np.zeros((5, 3)), np.zeros((5, 2)))


def test_score_from_a_first_sample_leaves_the_rows_before_it_out(
        rng: np.random.Generator) -> None:
    a, b = rng.normal(size=(40, 3)), rng.normal(size=(40, 3))
    r, m, c = score(a, b, first=10)
    np.testing.assert_array_equal(r, rmse(a[10:], b[10:]))
    np.testing.assert_array_equal(m, max_abs_error(a[10:], b[10:]))
    assert c == 30
    # a trial aborted before its first scored row is scored on what it ran
    b[5:] = np.nan
    r, _, c = score(a, b, first=10)
    np.testing.assert_array_equal(r, rmse(a[:5], b[:5]))
    assert c == 5
