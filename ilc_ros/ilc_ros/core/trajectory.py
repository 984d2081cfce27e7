"""Desired joint trajectories q_d(t), q̇_d(t), q̈_d(t).

Two kinds: the paper's sines (eq. 33) and a trajectory sampled in a CSV file, fitted
with a smoothing spline so its first and second derivatives are continuous
(assumption A1). :class:`RunUp` puts a start from rest before either (``trial.run_up``).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from scipy.interpolate import make_smoothing_spline

from ilc_ros.core.checks import FloatArray, as_vector
from ilc_ros.core.errors import IlcConfigError, IlcShapeError, IlcValueError

__all__ = ["Trajectory", "SineTrajectory", "SampledTrajectory", "RunUp", "ReferenceTable",
           "Knots", "hermite5"]


class Trajectory(Protocol):
    """Anything that gives q_d, q̇_d, q̈_d at a vector of times."""

    n: int

    def evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return ``(q, qd, qdd)``, each ``(len(t), n)`` [rad, rad/s, rad/s²]."""
        ...


def _times(t: FloatArray) -> FloatArray:
    arr = np.atleast_1d(np.asarray(t, dtype=np.float64))
    if arr.ndim != 1:
        raise IlcShapeError(f"t: expected a 1-D array of times, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise IlcValueError("t: non-finite time")
    return arr


class SineTrajectory:
    """``q_d,j(t) = offset_j + amplitude_j sin(omega_j t + phase_j)`` (paper eq. 33).

    Parameters
    ----------
    amplitude : (n,) array_like [rad]
    omega : (n,) array_like [rad/s]
    phase : (n,) array_like [rad], optional
    offset : (n,) array_like [rad], optional
    """

    def __init__(
        self,
        amplitude: Sequence[float] | FloatArray,
        omega: Sequence[float] | FloatArray,
        phase: Sequence[float] | FloatArray | None = None,
        offset: Sequence[float] | FloatArray | None = None,
    ) -> None:
        self.n = len(np.atleast_1d(amplitude))
        self.amplitude = as_vector(amplitude, self.n, "amplitude")
        self.omega = as_vector(omega, self.n, "omega")
        self.phase = as_vector(0.0 if phase is None else phase, self.n, "phase")
        self.offset = as_vector(0.0 if offset is None else offset, self.n, "offset")

    def evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """See :class:`Trajectory`."""
        tt = _times(t)[:, None]
        arg = self.omega * tt + self.phase
        s, c = np.sin(arg), np.cos(arg)
        q = self.offset + self.amplitude * s
        qd = self.amplitude * self.omega * c
        qdd = -self.amplitude * self.omega**2 * s
        return q, qd, qdd


class SampledTrajectory:
    """A trajectory given as samples, fitted with one cubic smoothing spline per joint.

    Parameters
    ----------
    t : (m,) array_like [s]
        Strictly increasing sample times.
    q : (m, n) array_like [rad]
        Joint positions at those times.
    smoothing : float or None
        Spline penalty ``lam`` of :func:`scipy.interpolate.make_smoothing_spline`;
        ``None`` picks it by generalised cross-validation, 0 interpolates.

    Notes
    -----
    Outside ``[t[0], t[-1]]`` the trajectory holds its end position with zero velocity,
    so a trial longer than the file does not extrapolate a polynomial.
    """

    def __init__(self, t: FloatArray, q: FloatArray, smoothing: float | None = None) -> None:
        tt = _times(t)
        qq = np.asarray(q, dtype=np.float64)
        if qq.ndim != 2 or qq.shape[0] != tt.shape[0]:
            raise IlcShapeError(f"q: expected shape ({tt.shape[0]}, n), got {qq.shape}")
        if tt.shape[0] < 5:
            raise IlcValueError("sampled trajectory needs at least 5 samples")
        if np.any(np.diff(tt) <= 0):
            raise IlcValueError("sampled trajectory times must increase strictly")
        if not np.all(np.isfinite(qq)):
            raise IlcValueError("sampled trajectory holds non-finite positions")
        self.n = qq.shape[1]
        self.t0, self.t1 = float(tt[0]), float(tt[-1])
        self._splines = [make_smoothing_spline(tt, qq[:, j], lam=smoothing) for j in range(self.n)]

    @classmethod
    def from_csv(
        cls, path: str | Path, joints: Sequence[str], smoothing: float | None = None
    ) -> SampledTrajectory:
        """Read a CSV whose header is ``time`` then joint names (any order, extra ignored).

        Raises
        ------
        IlcConfigError
            If the file is unreadable or lacks a column.
        """
        key = "trajectory.file"
        try:
            with open(path, newline="") as fh:
                rows = list(csv.reader(fh))
        except OSError as exc:
            raise IlcConfigError(key, str(path), f"cannot read: {exc.strerror}") from exc
        if len(rows) < 2:
            raise IlcConfigError(key, str(path), "needs a header row and samples")
        header = [h.strip() for h in rows[0]]
        missing = [c for c in ("time", *joints) if c not in header]
        if missing:
            raise IlcConfigError(key, str(path), f"missing columns {missing}; has {header}")
        try:
            data = np.array([[float(x) for x in r] for r in rows[1:] if r], dtype=np.float64)
        except ValueError as exc:
            raise IlcConfigError(key, str(path), f"non-numeric value: {exc}") from exc
        cols = [header.index(c) for c in joints]
        try:
            return cls(data[:, header.index("time")], data[:, cols], smoothing)
        except (IlcShapeError, IlcValueError) as exc:
            raise IlcConfigError(key, str(path), str(exc)) from exc

    def evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """See :class:`Trajectory`."""
        tt = _times(t)
        tc = np.clip(tt, self.t0, self.t1)
        inside = ((tt >= self.t0) & (tt <= self.t1))[:, None]
        q = np.column_stack([s(tc) for s in self._splines])
        qd = np.column_stack([s.derivative(1)(tc) for s in self._splines]) * inside
        qdd = np.column_stack([s.derivative(2)(tc) for s in self._splines]) * inside
        return q, qd, qdd


class RunUp:
    """``inner`` delayed by ``run_up`` [s], after a start from rest that reaches its state.

    Eq. 33 starts moving (q̇_d(0) = A ω), and an arm homed between trials starts at rest:
    the velocity step is an error in the first samples that no causal learning removes
    (on the 200 Hz stand-in arms it was most of the worst joint's RMSE after five trials).
    Over ``[0, run_up)`` this trajectory instead goes from rest at
    ``q0 - v0 run_up / 2`` to ``inner``'s ``(q0, v0, a0)`` at ``t = run_up`` by a quintic,
    so the whole trial, run-up included, is smooth and repeats from rest: the law learns
    the run-up too. With ``a0 = 0`` (a sine from phase 0) the quintic is
    ``v0 run_up (s³ - s⁴ / 2)``: its speed rises monotonically, ``v0 (3s² - 2s³)``.

    Parameters
    ----------
    inner : Trajectory
    run_up : float [s], > 0
    """

    def __init__(self, inner: Trajectory, run_up: float) -> None:
        if not run_up > 0:
            raise IlcValueError(f"run-up must be > 0 s, got {run_up}")
        t_ns = np.array([0, round(run_up * 1e9)], dtype=np.int64)
        # in whole nanoseconds, as the grid's times are formed
        self.inner, self.run_up, self.n = inner, float(t_ns[1] * 1e-9), inner.n
        q0, v0, a0 = (x[0] for x in inner.evaluate(np.zeros(1)))
        zero = np.zeros(self.n)
        self._ramp = Knots(t_ns, np.vstack([q0 - v0 * self.run_up / 2, q0]),
                           np.vstack([zero, v0]), np.vstack([zero, a0]))

    @property
    def start(self) -> FloatArray:
        """The rest pose the trial starts from, (n,) [rad] (homing goes there)."""
        return np.asarray(self._ramp.q[0])

    def evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """See :class:`Trajectory`; before 0 the rest pose, at rest."""
        tt = _times(t)
        q, qd, qdd = self.inner.evaluate(tt - self.run_up)
        ramp = tt < self.run_up
        if np.any(ramp):
            tr = np.clip(tt[ramp], 0.0, self.run_up)
            q[ramp], qd[ramp], qdd[ramp] = hermite5(self._ramp, tr)
        return q, qd, qdd


@dataclass(frozen=True)
class ReferenceTable:
    """A trajectory sampled on a trial's time grid.

    Attributes
    ----------
    t : (N,) ndarray [s]
        Sample times ``i * period`` for ``i = 0..N-1``.
    q, qd, qdd : (N, n) ndarray [rad, rad/s, rad/s²]
    """

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray

    @classmethod
    def sample(cls, traj: Trajectory, n_samples: int, period_ns: int) -> ReferenceTable:
        """Sample ``traj`` at ``t_i = i * period_ns * 1e-9`` s.

        Times are formed from integer nanoseconds so that a node, which receives
        integer stamps, computes bit-identical times.
        """
        t = _grid(n_samples, period_ns)
        q, qd, qdd = traj.evaluate(t)
        return cls(t, q, qd, qdd)

    @classmethod
    def from_knots(cls, knots: Knots, n_samples: int, period_ns: int) -> ReferenceTable:
        """The control grid ``t_i = i * period_ns`` interpolated from ``knots`` (quintic Hermite).

        This is how every consumer of a trial's reference builds its table, offline and in
        the nodes alike, so all of them hold bit-identical numbers.

        Raises
        ------
        IlcValueError
            If the grid reaches past the last knot.
        """
        t = _grid(n_samples, period_ns)
        q, qd, qdd = hermite5(knots, t)
        return cls(t, q, qd, qdd)


def _grid(n_samples: int, period_ns: int) -> FloatArray:
    return np.asarray(np.arange(n_samples, dtype=np.int64) * period_ns * 1e-9, dtype=np.float64)


@dataclass(frozen=True)
class Knots:
    """A trajectory's position, velocity and acceleration at coarse knot times.

    What ``/ilc/reference`` carries: at 100 Hz a 20 s trial is 2,001 points, against
    20,000 at the control rate, whose deserialisation in Python stalled a 1 kHz loop for
    hundreds of milliseconds. Quintic Hermite interpolation matches q, q̇ and q̈ at both
    ends of each interval, so a smooth trajectory is reproduced to rounding
    (error O(h⁶ q⁽⁶⁾): about 1e-15 rad for eq. 33 at 100 Hz).

    Attributes
    ----------
    t_ns : (K,) int64 ndarray [ns]
        Knot times from the trial start, increasing, ``t_ns[0] = 0``.
    q, qd, qdd : (K, n) ndarray [rad, rad/s, rad/s²]
    """

    t_ns: np.ndarray
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray

    @classmethod
    def sample(cls, traj: Trajectory, duration_ns: int, knot_period_ns: int) -> Knots:
        """Knots every ``knot_period_ns`` from 0 up to (at least) ``duration_ns``."""
        if knot_period_ns <= 0 or duration_ns < 0:
            raise IlcValueError("knot period must be > 0 and duration >= 0")
        k = -(-duration_ns // knot_period_ns) + 1
        t_ns = np.arange(k, dtype=np.int64) * knot_period_ns
        q, qd, qdd = traj.evaluate(np.asarray(t_ns * 1e-9, dtype=np.float64))
        return cls(t_ns, q, qd, qdd)


def hermite5(knots: Knots, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Quintic Hermite interpolation of ``knots`` at times ``t`` (M,) [s].

    Returns
    -------
    q, qd, qdd : (M, n) ndarray

    Raises
    ------
    IlcValueError
        If a time lies outside the knots.
    """
    tk = np.asarray(knots.t_ns * 1e-9, dtype=np.float64)
    tt = _times(t)
    if tt.size and (tt.min() < tk[0] or tt.max() > tk[-1]):
        raise IlcValueError(f"times [{tt.min()}, {tt.max()}] s outside the knots "
                            f"[{tk[0]}, {tk[-1]}] s")
    j = np.clip(np.searchsorted(tk, tt, side="right") - 1, 0, len(tk) - 2)
    h = (tk[j + 1] - tk[j])[:, None]
    s = ((tt - tk[j])[:, None]) / h
    s2, s3 = s * s, s * s * s
    s4, s5 = s3 * s, s3 * s2
    p0, p1 = knots.q[j], knots.q[j + 1]
    v0, v1 = knots.qd[j] * h, knots.qd[j + 1] * h
    a0, a1 = knots.qdd[j] * h * h, knots.qdd[j + 1] * h * h
    q = (p0 * (1 - 10 * s3 + 15 * s4 - 6 * s5) + v0 * (s - 6 * s3 + 8 * s4 - 3 * s5)
         + a0 * (0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5) + a1 * (0.5 * s3 - s4 + 0.5 * s5)
         + v1 * (-4 * s3 + 7 * s4 - 3 * s5) + p1 * (10 * s3 - 15 * s4 + 6 * s5))
    dq = (p0 * (-30 * s2 + 60 * s3 - 30 * s4) + v0 * (1 - 18 * s2 + 32 * s3 - 15 * s4)
          + a0 * (s - 4.5 * s2 + 6 * s3 - 2.5 * s4) + a1 * (1.5 * s2 - 4 * s3 + 2.5 * s4)
          + v1 * (-12 * s2 + 28 * s3 - 15 * s4) + p1 * (30 * s2 - 60 * s3 + 30 * s4))
    ddq = (p0 * (-60 * s + 180 * s2 - 120 * s3) + v0 * (-36 * s + 96 * s2 - 60 * s3)
           + a0 * (1 - 9 * s + 18 * s2 - 10 * s3) + a1 * (3 * s - 12 * s2 + 10 * s3)
           + v1 * (-24 * s + 84 * s2 - 60 * s3) + p1 * (60 * s - 180 * s2 + 120 * s3))
    return np.asarray(q), np.asarray(dq / h), np.asarray(ddq / (h * h))
