"""The simulated arm: forward dynamics, friction, actuator limits, sensor and disturbances.

The plant is what the controllers do not know: its model may differ from the nominal
one (scaled masses, a payload), it has joint friction, its sensor quantises, and
torque disturbances act on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ilc_ros.core.checks import FloatArray, as_vector, clip
from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.core.model.robot import RobotModel

__all__ = ["INTEGRATORS", "Friction", "SensorModel", "Disturbance", "Plant"]

INTEGRATORS = ("euler", "rk4")


@dataclass
class Friction:
    """Viscous plus (smoothed) Coulomb joint friction.

    ``tau_f = viscous * v + coulomb * tanh(v / coulomb_velocity)``; the tanh keeps the
    right-hand side Lipschitz so an explicit integrator stays accurate through
    velocity reversals.

    Attributes
    ----------
    viscous : (n,) ndarray [N·m·s/rad]
    coulomb : (n,) ndarray [N·m]
    coulomb_velocity : float [rad/s]
    """

    viscous: FloatArray
    coulomb: FloatArray
    coulomb_velocity: float = 0.02

    def __call__(self, v: FloatArray) -> FloatArray:
        """Friction torque (n,) [N·m] opposing velocity ``v`` (n,) [rad/s]."""
        return self.viscous * v + self.coulomb * np.tanh(v / self.coulomb_velocity)


@dataclass
class SensorModel:
    """Encoder model: additive Gaussian noise, then quantisation.

    Attributes
    ----------
    resolution : float [rad/count]
        0 for an ideal sensor; XM430-W350: 2π/4096 = 1.5339808e-3.
    noise : float [rad]
        Standard deviation of position noise.
    velocity_resolution : float [rad/s/count]
        0 for an ideal velocity reading; XM430: 0.229 rpm = 0.02398 rad/s.
    velocity_noise : float [rad/s]
    """

    resolution: float = 0.0
    noise: float = 0.0
    velocity_resolution: float = 0.0
    velocity_noise: float = 0.0

    def measure(
        self, q: FloatArray, v: FloatArray, rng: np.random.Generator
    ) -> tuple[FloatArray, FloatArray]:
        """Measured ``(q, v)``, each (n,) [rad, rad/s]."""
        if self.noise > 0:
            q = q + rng.normal(0.0, self.noise, q.shape)
        if self.resolution > 0:
            q = np.round(q / self.resolution) * self.resolution
        if self.velocity_noise > 0:
            v = v + rng.normal(0.0, self.velocity_noise, v.shape)
        if self.velocity_resolution > 0:
            v = np.round(v / self.velocity_resolution) * self.velocity_resolution
        return np.array(q), np.array(v)


@dataclass
class Disturbance:
    """Joint torque disturbances: a repetitive sine and seeded band-limited noise.

    The repetitive part ``amplitude * sin(omega * t)`` is the same every trial, so ILC
    can learn it; the random part is first-order low-pass filtered white noise whose
    seed changes with the trial, so it cannot.

    Attributes
    ----------
    amplitude : (n,) ndarray [N·m]
    omega : (n,) ndarray [rad/s]
    noise_std : (n,) ndarray [N·m]
        Stationary standard deviation of the random part.
    noise_cutoff : float [Hz]
    """

    amplitude: FloatArray
    omega: FloatArray
    noise_std: FloatArray
    noise_cutoff: float = 5.0
    _state: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def active(self) -> bool:
        """True when any part is non-zero."""
        # count_nonzero: the same test as any(x != 0), at a tenth of the cost per step.
        return bool(np.count_nonzero(self.amplitude) or np.count_nonzero(self.noise_std))

    def reset(self) -> None:
        """Start the random part from zero."""
        self._state = np.zeros_like(self.noise_std)

    def __call__(self, t: float, dt: float, rng: np.random.Generator) -> FloatArray:
        """Disturbance torque (n,) [N·m] held over the sample ``[t, t + dt)``."""
        d = self.amplitude * np.sin(self.omega * t)
        if np.any(self.noise_std != 0):
            a = np.exp(-2.0 * np.pi * self.noise_cutoff * dt)
            # Scaled so the filtered process has standard deviation noise_std.
            w = rng.standard_normal(self.noise_std.shape) * self.noise_std * np.sqrt(1 - a * a)
            self._state = a * self._state + w
            d = d + self._state
        return np.asarray(d)


class Plant:
    """Forward dynamics of the true arm, integrated over one control period at a time.

    Parameters
    ----------
    model : RobotModel
        The true arm (possibly scaled or with payload).
    period : float [s]
        Control period; the command is held over it (zero-order hold).
    substeps : int
        Integration steps per control period.
    integrator : {"euler", "rk4"}
        Semi-implicit (symplectic) Euler or classic Runge-Kutta 4.
    effort_limit : (n,) ndarray [N·m]
        Actuator saturation.
    friction, sensor, disturbance
        See the classes above.
    seed : int
        Base seed of the random parts; trial ``k`` uses ``(seed, k)``.
    """

    def __init__(
        self,
        model: RobotModel,
        period: float,
        substeps: int,
        integrator: str,
        effort_limit: FloatArray,
        friction: Friction,
        sensor: SensorModel,
        disturbance: Disturbance,
        seed: int = 0,
    ) -> None:
        if integrator not in INTEGRATORS:
            raise IlcConfigError("plant.integrator", integrator, f"one of {INTEGRATORS}")
        if substeps < 1:
            raise IlcConfigError("plant.substeps", substeps, "must be >= 1")
        self.model = model
        self.n = model.n
        self.period = float(period)
        self.substeps = int(substeps)
        self.h = self.period / self.substeps
        self.integrator = integrator
        self.effort_limit = as_vector(effort_limit, self.n, "effort_limit")
        self.friction = friction
        self.sensor = sensor
        self.disturbance = disturbance
        self.seed = seed
        self.q = np.zeros(self.n)
        self.v = np.zeros(self.n)
        self.t = 0.0
        self.rng = np.random.default_rng(seed)
        self.last_effort = np.zeros(self.n)
        self._hot_key: tuple[float, float] | None = None
        self._hot_h = np.zeros(self.n)
        self._hot_cvel = np.zeros(self.n)

    def reset(self, q0: FloatArray, v0: FloatArray, trial: int = 0) -> None:
        """Put the arm at ``q0`` [rad] moving at ``v0`` [rad/s] with ``t = 0`` (the reset)."""
        self.q = as_vector(q0, self.n, "q0").copy()
        self.v = as_vector(v0, self.n, "v0").copy()
        self.t = 0.0
        self.rng = np.random.default_rng([self.seed, trial])
        self.disturbance.reset()
        self.last_effort = np.zeros(self.n)

    def measure(self) -> tuple[FloatArray, FloatArray]:
        """Sensor reading ``(q, v)`` of the current state, each (n,) [rad, rad/s]."""
        return self.sensor.measure(self.q, self.v, self.rng)

    def _accel(self, q: FloatArray, v: FloatArray, tau: FloatArray) -> FloatArray:
        m = self.model
        f = tau - self.friction(v)
        return np.asarray(pin.aba(m.model, m.data, m._to_pin(q), m._to_pin(v), m._to_pin(f)))

    def step(self, tau: FloatArray) -> None:
        """Apply ``tau`` (n,) [N·m], saturated to the effort limit, for one period.

        Raises
        ------
        IlcValueError
            If ``tau`` is not finite; the state is left untouched.
        """
        tau = clip(as_vector(tau, self.n, "tau"), -self.effort_limit, self.effort_limit)
        if self.disturbance.active:
            tau = tau + self.disturbance(self.t, self.period, self.rng)
        self.last_effort = tau
        q, v, h = self.q, self.v, self.h
        m, fr = self.model, self.friction
        if (self.integrator == "euler" and m._identity and type(fr) is Friction
                and isinstance(fr.coulomb_velocity, float)):
            # The hot path (paper configs): the loop below with _accel_user, _accel and
            # Friction.__call__ written out, same operations in the same order. The
            # scalars h and coulomb_velocity enter as (n,) arrays of the same value: the
            # same IEEE products and quotients, without numpy's scalar conversion.
            key = (h, fr.coulomb_velocity)
            if key != self._hot_key:
                self._hot_key = key
                self._hot_h = np.full(self.n, h)
                self._hot_cvel = np.full(self.n, fr.coulomb_velocity)
            hv, cvel = self._hot_h, self._hot_cvel
            pm, pdata, aba, tanh = m.model, m.data, pin.aba, np.tanh
            visc, coul = fr.viscous, fr.coulomb
            for _ in range(self.substeps):
                v = v + hv * aba(pm, pdata, q, v, tau - (visc * v + coul * tanh(v / cvel)))
                q = q + hv * v
        elif self.integrator == "euler":
            for _ in range(self.substeps):
                v = v + h * self._accel_user(q, v, tau)
                q = q + h * v
        else:
            for _ in range(self.substeps):
                k1v = self._accel_user(q, v, tau)
                k2v = self._accel_user(q + 0.5 * h * v, v + 0.5 * h * k1v, tau)
                v2 = v + 0.5 * h * k1v
                k3v = self._accel_user(q + 0.5 * h * v2, v + 0.5 * h * k2v, tau)
                v3 = v + 0.5 * h * k2v
                k4v = self._accel_user(q + h * v3, v + h * k3v, tau)
                v4 = v + h * k3v
                q = q + h / 6.0 * (v + 2 * v2 + 2 * v3 + v4)
                v = v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            raise IlcValueError(f"plant state became non-finite at t={self.t:.4f} s")
        self.q, self.v = q, v
        self.t += self.period

    def _accel_user(self, q: FloatArray, v: FloatArray, tau: FloatArray) -> FloatArray:
        a = self._accel(q, v, tau)
        return a if self.model._identity else a[self.model._idx]

