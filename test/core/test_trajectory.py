"""Desired trajectories: the paper's sines, CSV samples, and the trial-grid table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ilc_ros.core.errors import IlcConfigError, IlcShapeError, IlcValueError
from ilc_ros.core.trajectory import (
    ReferenceTable,
    RunUp,
    SampledTrajectory,
    SineTrajectory,
    Trajectory,
)

AMP = np.array([0.6, 0.8])
OMEGA = np.array([2.0, 3.0])
PHASE = np.array([0.0, 0.5])
OFFSET = np.array([0.3, -0.2])


def sine() -> SineTrajectory:
    return SineTrajectory(AMP, OMEGA, PHASE, OFFSET)


def test_sine_values_and_shapes() -> None:
    t = np.linspace(0.0, 3.0, 31)
    q, qd, qdd = sine().evaluate(t)
    assert q.shape == qd.shape == qdd.shape == (31, 2)
    np.testing.assert_allclose(q[0], OFFSET + AMP * np.sin(PHASE), rtol=0, atol=1e-15)
    np.testing.assert_allclose(q.max(axis=0) <= OFFSET + AMP, True)
    # q̈ = -ω² (q - offset) for a sine.
    np.testing.assert_allclose(qdd, -OMEGA**2 * (q - OFFSET), rtol=0, atol=1e-12)


def assert_own_derivatives(tr: Trajectory, t: np.ndarray, h: float, atol: float
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Central differences of q and q̇ over ±h equal q̇ and q̈; returns ``tr.evaluate(t)``."""
    q, qd, qdd = tr.evaluate(t)
    qp, qdp, _ = tr.evaluate(t + h)
    qm, qdm, _ = tr.evaluate(t - h)
    np.testing.assert_allclose((qp - qm) / (2 * h), qd, rtol=0, atol=atol)
    np.testing.assert_allclose((qdp - qdm) / (2 * h), qdd, rtol=0, atol=atol)
    return q, qd, qdd


def test_sine_derivatives_match_finite_differences() -> None:
    tr, h = sine(), 1e-5
    # Central differences: truncation ~ h² A ω³ / 6 < 1e-9, round-off ~ 1e-16 / h.
    t = np.linspace(0.1, 5.0, 200)
    q, _, qdd = assert_own_derivatives(tr, t, h, 1e-8)
    qp, qm = tr.evaluate(t + h)[0], tr.evaluate(t - h)[0]
    np.testing.assert_allclose((qp - 2 * q + qm) / h**2, qdd, rtol=0, atol=1e-4)


def test_sine_defaults_and_scalar_time() -> None:
    tr = SineTrajectory([1.0, 2.0], [1.0, 1.0])
    q, qd, _ = tr.evaluate(0.0)
    np.testing.assert_array_equal(q, [[0.0, 0.0]])
    np.testing.assert_array_equal(qd, [[1.0, 2.0]])


def test_sine_rejects_bad_input() -> None:
    with pytest.raises(IlcShapeError):
        SineTrajectory([1.0, 2.0], [1.0, 1.0, 1.0])
    with pytest.raises(IlcValueError):
        SineTrajectory([1.0, np.nan], [1.0, 1.0])
    with pytest.raises(IlcValueError):
        sine().evaluate(np.array([0.0, np.inf]))
    with pytest.raises(IlcShapeError):
        sine().evaluate(np.zeros((2, 2)))


# -- CSV ------------------------------------------------------------------------------------
def write_sine_csv(path: Path, rate: float = 200.0, duration: float = 3.0) -> Path:
    """Samples of :func:`sine` with the columns shuffled and an extra one."""
    t = np.arange(round(duration * rate) + 1) / rate
    q, _, _ = sine().evaluate(t)
    lines = ["joint_b, time, extra, joint_a"]
    for ti, (qa, qb) in zip(t.tolist(), q.tolist(), strict=True):
        lines.append(f"{qb!r},{ti!r},7.0,{qa!r}")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("smoothing", [0.0, 1e-12])
def test_sampled_from_csv_reproduces_the_sine(tmp_path: Path, smoothing: float) -> None:
    path = write_sine_csv(tmp_path / "traj.csv")
    tr = SampledTrajectory.from_csv(path, ["joint_a", "joint_b"], smoothing=smoothing)
    assert tr.n == 2
    # Interior only: the natural spline forces q̈ = 0 at the two ends.
    t = np.linspace(0.3, 2.7, 500)
    q, qd, qdd = tr.evaluate(t)
    q0, qd0, qdd0 = sine().evaluate(t)
    np.testing.assert_allclose(q, q0, rtol=0, atol=1e-8)
    np.testing.assert_allclose(qd, qd0, rtol=0, atol=1e-6)
    np.testing.assert_allclose(qdd, qdd0, rtol=0, atol=1e-3)


def test_sampled_holds_outside_its_time_range(tmp_path: Path) -> None:
    tr = SampledTrajectory.from_csv(write_sine_csv(tmp_path / "t.csv"), ["joint_a", "joint_b"],
                                    smoothing=0.0)
    q, qd, qdd = tr.evaluate(np.array([3.0, 3.5, 10.0]))
    np.testing.assert_array_equal(q[1], q[0])
    np.testing.assert_array_equal(q[2], q[0])
    np.testing.assert_array_equal(qd[1:], 0.0)
    np.testing.assert_array_equal(qdd[1:], 0.0)


def test_sampled_smoothing_by_cross_validation_follows_noisy_samples(tmp_path: Path) -> None:
    t = np.linspace(0.0, 3.0, 301)
    q, _, _ = sine().evaluate(t)
    noisy = q + np.random.default_rng(1).normal(0.0, 1e-3, q.shape)
    tr = SampledTrajectory(t, noisy, smoothing=None)
    qs, _, _ = tr.evaluate(t[30:-30])
    assert np.sqrt(np.mean((qs - q[30:-30]) ** 2)) < 1e-3  # closer than the noise


def csv_error(path: Path, joints: list[str]) -> IlcConfigError:
    with pytest.raises(IlcConfigError) as info:
        SampledTrajectory.from_csv(path, joints)
    assert info.value.key == "trajectory.file"
    assert str(info.value).startswith("trajectory.file=")
    assert str(path) in str(info.value)
    return info.value


def test_csv_missing_column(tmp_path: Path) -> None:
    err = csv_error(write_sine_csv(tmp_path / "t.csv"), ["joint_a", "joint_c"])
    assert "missing columns ['joint_c']" in err.reason


def test_csv_missing_time_column(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("joint_a\n" + "\n".join(str(i) for i in range(10)) + "\n")
    assert "'time'" in csv_error(path, ["joint_a"]).reason


def test_csv_non_numeric(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    rows = [f"{i * 0.1},{i * 0.01}" for i in range(10)]
    rows[4] = "0.4,abc"
    path.write_text("time,joint_a\n" + "\n".join(rows) + "\n")
    assert "non-numeric" in csv_error(path, ["joint_a"]).reason


@pytest.mark.parametrize("kind", ["absent", "directory"])
def test_csv_unreadable(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "nope.csv"
    if kind == "directory":
        path.mkdir()
    assert "cannot read" in csv_error(path, ["joint_a"]).reason


@pytest.mark.parametrize(("body", "reason"), [
    ("", "header row"),
    ("0.0,0.0\n0.1,0.1\n", "at least 5"),
    ("0.0,0\n0.1,0\n0.1,0\n0.2,0\n0.3,0\n0.4,0\n", "increase strictly"),
    ("0.0,0\n0.1,0\n0.2,nan\n0.3,0\n0.4,0\n0.5,0\n", "non-finite"),
])
def test_csv_bad_contents(tmp_path: Path, body: str, reason: str) -> None:
    path = tmp_path / "t.csv"
    path.write_text("time,joint_a\n" + body if body else "")
    assert reason in csv_error(path, ["joint_a"]).reason


# -- the trial grid ---------------------------------------------------------------------------
def test_reference_table_uses_integer_nanosecond_times() -> None:
    period_ns = 1_000_000
    ref = ReferenceTable.sample(sine(), 2001, period_ns)
    assert ref.t.shape == (2001,) and ref.q.shape == (2001, 2)
    for i in (0, 1, 3, 999, 1234, 2000):
        assert ref.t[i] == (i * period_ns) * 1e-9  # bit-identical to a node's stamp
    q, qd, qdd = sine().evaluate(ref.t)
    np.testing.assert_array_equal(ref.q, q)
    np.testing.assert_array_equal(ref.qd, qd)
    np.testing.assert_array_equal(ref.qdd, qdd)


def test_hermite5_reproduces_a_quintic_and_its_knots() -> None:
    from ilc_ros.core.trajectory import Knots, ReferenceTable, hermite5

    c = np.array([0.3, -1.0, 0.5, 2.0, -0.7, 0.25])  # q(t) = sum c_k t^k, degree 5
    t_ns = np.array([0, 7_000_000, 10_000_000, 25_000_000], dtype=np.int64)  # uneven knots
    tk = t_ns * 1e-9

    def poly(t: np.ndarray, d: int) -> np.ndarray:
        return np.polyval(np.polyder(c[::-1], d) if d else c[::-1], t)[:, None]

    knots = Knots(t_ns, poly(tk, 0), poly(tk, 1), poly(tk, 2))
    t = np.linspace(0.0, tk[-1], 101)
    q, qd, qdd = hermite5(knots, t)
    np.testing.assert_allclose(q, poly(t, 0), atol=1e-13)
    np.testing.assert_allclose(qd, poly(t, 1), atol=1e-10)
    np.testing.assert_allclose(qdd, poly(t, 2), atol=1e-7)
    table = ReferenceTable.from_knots(knots, 3, 10_000_000)  # samples 0, 10, 20 ms
    assert table.q[0, 0] == knots.q[0, 0] and table.q[1, 0] == knots.q[2, 0]
    with pytest.raises(IlcValueError):
        ReferenceTable.from_knots(knots, 4, 10_000_000)  # 30 ms is past the last knot


def test_knots_at_100_hz_match_the_sine_to_rounding() -> None:
    from ilc_ros.core.trajectory import Knots, ReferenceTable

    traj = SineTrajectory([2.0, 0.8], [0.4, 1.5])
    knots = Knots.sample(traj, 19_999_000_000, 10_000_000)
    table = ReferenceTable.from_knots(knots, 20_000, 1_000_000)
    exact = ReferenceTable.sample(traj, 20_000, 1_000_000)
    assert np.max(np.abs(table.q - exact.q)) < 1e-12
    assert np.max(np.abs(table.qdd - exact.qdd)) < 1e-8


# -- the run-up (trial.run_up) ----------------------------------------------------------------
def test_run_up_starts_at_rest_and_joins_the_trajectory_smoothly() -> None:
    inner, run_s = sine(), 0.5
    tr = RunUp(inner, run_s)
    q, qd, qdd = tr.evaluate(np.array([0.0, run_s]))
    q0, v0, a0 = (x[0] for x in inner.evaluate(np.zeros(1)))
    np.testing.assert_array_equal(qd[0], 0.0)
    np.testing.assert_array_equal(qdd[0], 0.0)
    np.testing.assert_allclose(q[0], q0 - v0 * run_s / 2, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(tr.start, q[0])
    # at and after the join it *is* the inner trajectory, delayed by run_s
    t = np.linspace(run_s, 3.0, 50)
    for a, b in zip(tr.evaluate(t), inner.evaluate(t - run_s), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)
    # continuous in q, q̇, q̈ across the join (one-sided limits agree)
    eps = 1e-7
    below, above = tr.evaluate(np.array([run_s - eps])), tr.evaluate(np.array([run_s + eps]))
    for a, b, tol in zip(below, above, (1e-6, 1e-5, 1e-3), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=tol)
    np.testing.assert_allclose(below[2][0], a0, rtol=0, atol=1e-3 + 1e-6 * np.abs(a0).max())


def test_run_up_is_its_own_derivatives_and_monotone_from_phase_zero() -> None:
    tr = RunUp(SineTrajectory(AMP, OMEGA), 0.8)
    _, qd, _ = assert_own_derivatives(tr, np.linspace(0.01, 0.79, 40), 1e-6, 1e-6)
    # a0 = 0: the speed rises monotonically to v0 = A ω, never past it (v0 (3s² - 2s³))
    assert np.all(np.diff(qd, axis=0) * np.sign(AMP) > 0)
    assert np.all(np.abs(qd) <= np.abs(AMP * OMEGA) + 1e-12)


def test_run_up_must_be_positive() -> None:
    with pytest.raises(IlcValueError, match="run-up"):
        RunUp(sine(), 0.0)
