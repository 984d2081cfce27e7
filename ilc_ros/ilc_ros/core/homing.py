"""Homing a real arm between trials (assumption A2 without a reset service).

A quintic move from where the arm is to q_d(0), with zero velocity and acceleration at
both ends, then a hold; the manager runs it as a trial the controllers track (PD plus
the ID feedforward, which includes gravity) and checks with :class:`SettleMonitor` that
the arm has settled before the real trial starts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ilc_ros.core.checks import FloatArray, as_vector
from ilc_ros.core.errors import IlcConfigError

__all__ = ["QuinticMove", "SettleMonitor"]


class QuinticMove:
    """Rest-to-rest quintic from ``q0`` to ``q1`` over ``duration``; holds ``q1`` after.

    Parameters
    ----------
    q0, q1 : (n,) array_like [rad]
    duration : float [s], > 0
    """

    def __init__(self, q0: FloatArray, q1: FloatArray, duration: float) -> None:
        if not duration > 0:
            raise IlcConfigError("hardware.home_time", duration, "must be > 0 s")
        self.n = len(np.atleast_1d(q0))
        self.q0 = as_vector(q0, self.n, "q0")
        self.q1 = as_vector(q1, self.n, "q1")
        self.duration = float(duration)

    def evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(q, qd, qdd)``, each ``(len(t), n)`` [rad, rad/s, rad/s²]."""
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))[:, None]
        s = np.clip(tt / self.duration, 0.0, 1.0)
        d = self.q1 - self.q0
        pos = 10 * s**3 - 15 * s**4 + 6 * s**5
        vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / self.duration
        acc = (60 * s - 180 * s**2 + 120 * s**3) / self.duration**2
        return self.q0 + d * pos, d * vel, d * acc


@dataclass
class SettleMonitor:
    """Settled = within ``tol_q`` of the target and below ``tol_v`` for ``hold`` seconds.

    Attributes
    ----------
    target : (n,) ndarray [rad]
    tol_q : float [rad]
    tol_v : float [rad/s]
    hold : float [s]
    """

    target: FloatArray
    tol_q: float
    tol_v: float
    hold: float
    _since: float | None = None

    def update(self, t: float, q: FloatArray, v: FloatArray) -> bool:
        """Feed a sample at time ``t`` [s]; True once settled."""
        ok = bool(np.all(np.abs(q - self.target) <= self.tol_q)
                  and np.all(np.abs(v) <= self.tol_v))
        if not ok:
            self._since = None
            return False
        if self._since is None:
            self._since = t
        return t - self._since >= self.hold

    def worst(self, q: FloatArray, v: FloatArray) -> tuple[float, float]:
        """Largest position error [rad] and speed [rad/s] of a sample, for messages."""
        return float(np.max(np.abs(q - self.target))), float(np.max(np.abs(v)))
