"""Desired joint trajectories q_d(t), q̇_d(t), q̈_d(t).

Two kinds: the paper's sines (eq. 33) and a trajectory sampled in a CSV file, fitted
with a smoothing spline so its first and second derivatives are continuous
(assumption A1).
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

__all__ = ["Trajectory", "SineTrajectory", "SampledTrajectory", "ReferenceTable"]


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
        t = np.asarray(np.arange(n_samples, dtype=np.int64) * period_ns * 1e-9, dtype=np.float64)
        q, qd, qdd = traj.evaluate(t)
        return cls(t, q, qd, qdd)
