"""The three torque parts of paper eq. 3 and their sum.

``tau = tau_ilc + tau_id + tau_pd``: inverse-dynamics feedforward (eq. 4), PD feedback
(eqs. 5-7) and the learned feedforward (see :mod:`ilc_ros.core.laws.learning`).
"""

from __future__ import annotations

import math

import numpy as np

from ilc_ros.core.checks import FloatArray, as_vector, check_finite, clip
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.model.robot import RobotModel
from ilc_ros.core.trajectory import ReferenceTable

__all__ = [
    "VELOCITY_SOURCES",
    "inverse_dynamics_table",
    "PDController",
    "mix",
]

VELOCITY_SOURCES = ("measured", "filtered")


def inverse_dynamics_table(model: RobotModel, ref: ReferenceTable,
                           viscous: FloatArray | None = None, coulomb: FloatArray | None = None,
                           coulomb_velocity: float = 0.02) -> FloatArray:
    """Eq. 4 on a trial grid: ``tau_id[i] = rnea(q_d[i], q̇_d[i], q̈_d[i])``, plus the
    friction the model assumes, ``viscous q̇_d + coulomb tanh(q̇_d / coulomb_velocity)``.

    Parameters
    ----------
    model : RobotModel
        The nominal model (what the controller believes).
    ref : ReferenceTable
        Desired trajectory on the grid, (N, n) arrays.
    viscous : (n,) ndarray [N·m·s/rad] or None
    coulomb : (n,) ndarray [N·m] or None
    coulomb_velocity : float [rad/s]

    Returns
    -------
    tau_id : (N, n) ndarray [N·m]
    """
    out = np.empty_like(ref.q)
    for i in range(ref.q.shape[0]):
        out[i] = model.rnea(ref.q[i], ref.qd[i], ref.qdd[i])
    if viscous is not None and np.any(viscous):
        out += np.asarray(viscous) * ref.qd
    if coulomb is not None and np.any(coulomb):
        out += np.asarray(coulomb) * np.tanh(ref.qd / coulomb_velocity)
    return out


class PDController:
    """Joint-space PD feedback ``tau_pd = Kp e + Kd ė`` (eqs. 5-7).

    Parameters
    ----------
    kp : (n,) array_like [N·m/rad]
    kd : (n,) array_like [N·m·s/rad]
    velocity : {"measured", "filtered"}
        Where q̇ comes from: the sensor's velocity, or (as in the paper) a first-order
        low-pass filtered backward difference of the measured position.
    cutoff_hz : float [Hz]
        Cut-off of that low-pass filter; unused for ``"measured"``.

    Notes
    -----
    The filter is discretised exactly for each sample interval ``dt`` (taken from the
    sample stamps), so it behaves the same at 100 Hz on hardware and at 1 kHz in
    simulation. Call :meth:`reset` at the start of each trial.
    """

    def __init__(
        self,
        kp: FloatArray,
        kd: FloatArray,
        velocity: str = "measured",
        cutoff_hz: float = 50.0,
    ) -> None:
        n = len(np.atleast_1d(kp))
        self.kp = as_vector(kp, n, "kp")
        self.kd = as_vector(kd, n, "kd")
        if np.any(self.kp < 0) or np.any(self.kd < 0):
            raise IlcConfigError("controller.kp/kd", (self.kp, self.kd), "gains must be >= 0")
        if velocity not in VELOCITY_SOURCES:
            raise IlcConfigError("controller.velocity", velocity, f"one of {VELOCITY_SOURCES}")
        if not (cutoff_hz > 0 and math.isfinite(cutoff_hz)):
            raise IlcConfigError("controller.velocity_cutoff", cutoff_hz, "must be > 0 Hz")
        self.n = n
        self.velocity = velocity
        self.cutoff_hz = float(cutoff_hz)
        self._q_prev: FloatArray | None = None
        self._t_prev = 0.0
        self._v_filt = np.zeros(n)
        self._dt_cached = -1.0
        self._alpha = 0.0

    def reset(self, v0: FloatArray | None = None) -> None:
        """Forget the filter state; ``v0`` (n,) [rad/s] seeds it (a trial starts at q̇_d(0))."""
        self._q_prev = None
        self._v_filt = np.zeros(self.n) if v0 is None else as_vector(v0, self.n, "v0").copy()

    def velocity_estimate(self, q_meas: FloatArray, v_meas: FloatArray, t: float) -> FloatArray:
        """Velocity used by the D term, (n,) [rad/s]; advances the filter when filtering."""
        if self.velocity == "measured":
            return v_meas
        if self._q_prev is not None:
            dt = t - self._t_prev
            if dt > 0.0:
                if dt != self._dt_cached:
                    self._alpha = math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
                    self._dt_cached = dt
                raw = (q_meas - self._q_prev) / dt
                self._v_filt = self._alpha * self._v_filt + (1.0 - self._alpha) * raw
        self._q_prev = q_meas
        self._t_prev = t
        return self._v_filt

    def command(
        self,
        q_des: FloatArray,
        v_des: FloatArray,
        q_meas: FloatArray,
        v_meas: FloatArray,
        t: float,
    ) -> FloatArray:
        """PD effort for one sample.

        Parameters
        ----------
        q_des, v_des : (n,) ndarray [rad, rad/s]
            Desired position and velocity at ``t``.
        q_meas, v_meas : (n,) ndarray [rad, rad/s]
            Measured position and velocity (``v_meas`` unused when filtering).
        t : float [s]
            Sample time; must increase from call to call within a trial.

        Returns
        -------
        tau_pd : (n,) ndarray [N·m]
        """
        v = self.velocity_estimate(q_meas, v_meas, t)
        return self.kp * (q_des - q_meas) + self.kd * (v_des - v)


def mix(
    tau_ilc: FloatArray, tau_id: FloatArray, tau_pd: FloatArray, limit: FloatArray
) -> FloatArray:
    """Eq. 3 with saturation: ``clip(tau_ilc + tau_id + tau_pd, -limit, limit)``.

    Parameters
    ----------
    tau_ilc, tau_id, tau_pd : (n,) ndarray [N·m]
    limit : (n,) ndarray [N·m]
        Symmetric effort limit, > 0.

    Returns
    -------
    tau : (n,) ndarray [N·m]

    Raises
    ------
    IlcValueError
        If the sum is not finite: a NaN command must never leave the core.
    """
    tau: FloatArray = clip(tau_ilc + tau_id + tau_pd, -limit, limit)
    check_finite(tau, "tau")
    return tau
