"""Model-based ILC: the inverse of the arm's own model, linearised along q_d.

The closed loop (plant plus PD) is linearised along the reference with Pinocchio's RNEA
derivatives (armature included): a change ``δτ`` of the learned feedforward moves the
arm by ``δq`` where

    ``M(q_d) δq̈ + (∂τ/∂q̇ + b + Kd) δq̇ + (∂τ/∂q + Kp) δq = δτ``

(all matrices time-varying, (n, n) per sample; ``b`` the least viscous friction the
design states). The law asks for ``δq = e``, the error the trial left, and filters the
result with a zero-phase Q:

    ``tau_ilc[k] = Q(tau_ilc[k-1] + gamma * L Q2 e[k-1])`` (``Q2``: Q at twice its cut-off).

The error is not the raw quantised reading: it is recovered from the feedback effort the PD
actually applied, by inverting the PD's own velocity path sample by sample
(exact for the filtered-derivative path, a first-order estimate fusing the encoder and
velocity readings for the measured path). It is low-passed (zero-phase, at twice the
Q's cut-off) before it is differentiated: an estimate of the repetitive error.
The law therefore needs only ``(tau_ilc, tau_fb)``, as every other law: it is the same
call in every mode.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcShapeError
from ilc_ros.core.filters import QFilter
from ilc_ros.core.laws.learning import LearningLaw
from ilc_ros.core.model.robot import RobotModel
from ilc_ros.core.trajectory import ReferenceTable

__all__ = ["Linearisation", "linearise", "ModelLaw", "error_from_feedback", "pre_cutoff"]


@dataclass
class Linearisation:
    """The arm's dynamics linearised along a reference, one (n, n) block per sample.

    Attributes
    ----------
    mass : (N, n, n) ndarray [kg·m²]
        ``M(q_d)``, armature included.
    damping : (N, n, n) ndarray [N·m·s/rad]
        ``∂τ/∂q̇`` of the RNEA at ``(q_d, q̇_d, q̈_d)`` (Coriolis terms).
    stiffness : (N, n, n) ndarray [N·m/rad]
        ``∂τ/∂q`` of the RNEA there (gravity and inertial terms).
    """

    mass: FloatArray
    damping: FloatArray
    stiffness: FloatArray


def linearise(model: RobotModel, ref: ReferenceTable) -> Linearisation:
    """RNEA derivatives of ``model`` at every sample of ``ref``.

    Parameters
    ----------
    model : RobotModel
        The nominal model; its ``model.armature`` counts.
    ref : ReferenceTable
        (N, n) desired positions, velocities and accelerations.

    Returns
    -------
    Linearisation
    """
    pm, data, idx = model.model, model.model.createData(), model._idx
    n_s, n = ref.q.shape
    mass, damp, stiff = (np.empty((n_s, n, n)) for _ in range(3))
    sel = np.ix_(idx, idx)
    for i in range(n_s):
        q, v, a = (model._to_pin(x[i]) for x in (ref.q, ref.qd, ref.qdd))
        pin.computeRNEADerivatives(pm, data, q, v, a)
        m = np.triu(data.M)
        m = m + np.triu(m, 1).T
        mass[i] = m[sel]
        damp[i] = np.asarray(data.dtau_dv)[sel]
        stiff[i] = np.asarray(data.dtau_dq)[sel]
    return Linearisation(mass, damp, stiff)


def error_from_feedback(
    tau_fb: FloatArray, ref: ReferenceTable, kp: FloatArray, kd: FloatArray, period: float,
    velocity: str, cutoff_hz: float,
) -> FloatArray:
    """The tracking error ``q_d - q_meas`` (N, n) [rad] the PD saw, from its effort.

    ``filtered``: the PD's ``Kp e + Kd (q̇_d - v_f)`` with ``v_f`` the low-passed
    backward difference of the measured position is solved for ``e`` sample by sample;
    this is exact (to rounding) on the grid. ``measured``: the velocity reading is
    replaced by the backward difference of the error, ``e_i = (f_i + Kd e_{i-1}/T) /
    (Kp + Kd/T)``, a first-order estimate (time constant ``Kd/Kp``) that fuses the
    encoder and velocity readings as the PD weighs them.
    """
    f = np.asarray(tau_fb, dtype=np.float64)
    e = np.empty_like(f)
    kp, kd, T = np.asarray(kp, float), np.asarray(kd, float), float(period)  # noqa: N806
    if velocity == "measured":
        den = kp + kd / T
        prev = np.zeros(f.shape[1])
        for i in range(f.shape[0]):
            prev = e[i] = (f[i] + kd / T * prev) / den
        return e
    alpha = math.exp(-2.0 * math.pi * cutoff_hz * T)
    c = kd * (1.0 - alpha) / T
    safe_kp = np.where(kp > 0, kp, 1.0)
    e[0] = np.where(kp > 0, f[0] / safe_kp, 0.0)  # v_f starts at q̇_d(0): no D term
    vf = ref.qd[0].copy()
    qm_prev = ref.q[0] - e[0]
    for i in range(1, f.shape[0]):
        qd_i = ref.q[i]
        e[i] = (f[i] - kd * ref.qd[i] + kd * alpha * vf + c * (qd_i - qm_prev)) / (kp + c)
        qm = qd_i - e[i]
        vf = alpha * vf + (1.0 - alpha) * (qm - qm_prev) / T
        qm_prev = qm
    return e


def pre_cutoff(q_cutoff: float, rate: float) -> float:
    """Cut-off [Hz] of the model law's error estimate: twice the Q's, below Nyquist."""
    return min(2.0 * q_cutoff, 0.45 * rate)


class ModelLaw(LearningLaw):
    """Inverse-model ILC on the time-varying linearisation of the closed loop.

    Parameters
    ----------
    model : RobotModel
        Nominal model (the one the ID uses), armature included.
    reference : callable
        ``reference(N)`` gives the trial's (N-sample) reference table; the law is
        linearised along it once per trial length and cached.
    period : float [s]
        Control period.
    kp, kd : (n,) array_like [N·m/rad, N·m·s/rad]
        The PD gains of the loop being learned through.
    velocity : {"measured", "filtered"}, cutoff_hz : float [Hz]
        The PD's velocity path (see :class:`~ilc_ros.core.control.controllers.PDController`).
    qfilter : callable
        ``qfilter(N)`` gives the zero-phase Q for a trial of N samples (its cut-off comes
        from the design check, which may depend on the reference).
    gamma : float
        Gain on the correction; 1 asks for the whole error in one trial.
    lead : float [samples]
        The correction is advanced by this many samples: 0.5 for the zero-order hold
        (the held command acts, on average, half a period after it is computed) plus the
        stated loop delay.
    limit : (n,) array_like [N·m] or None
    viscous : (n,) array_like [N·m·s/rad] or None
        Viscous friction the arm is known to have at least (``design.friction_min``): the
        URDF has none, and the gearbox always damps some.
    """

    def __init__(
        self, model: RobotModel, reference: Callable[[int], ReferenceTable], period: float,
        kp: FloatArray, kd: FloatArray, velocity: str, cutoff_hz: float,
        qfilter: Callable[[int], QFilter], gamma: float = 1.0, lead: float = 0.5,
        limit: FloatArray | None = None, viscous: FloatArray | None = None,
    ) -> None:
        super().__init__(gamma, limit)
        self.model = model
        self.reference = reference
        self.period = float(period)
        self.kp = np.asarray(kp, dtype=np.float64)
        self.kd = np.asarray(kd, dtype=np.float64)
        self.velocity, self.cutoff_hz = velocity, float(cutoff_hz)
        self.qfilter_for = qfilter
        self.lead = float(lead)
        self.viscous = np.zeros_like(self.kp) if viscous is None \
            else np.asarray(viscous, dtype=np.float64)
        self._cache: tuple[int, ReferenceTable, Linearisation, QFilter] | None = None
        self._pre_q: QFilter | None = None

    def prepared(self, n_samples: int) -> tuple[ReferenceTable, Linearisation, QFilter]:
        """Reference, linearisation and Q for a trial of ``n_samples`` (computed once)."""
        if self._cache is None or self._cache[0] != n_samples:
            ref = self.reference(n_samples)
            if ref.q.shape[0] != n_samples:
                raise IlcShapeError(f"reference has {ref.q.shape[0]} samples, not {n_samples}")
            self._cache = (n_samples, ref, linearise(self.model, ref),
                           self.qfilter_for(n_samples))
        return self._cache[1:]

    def correction(self, e: FloatArray, lin: Linearisation) -> FloatArray:
        """``L e``: the feedforward change (N, n) [N·m] that moves the arm by ``e`` (N, n)."""
        T = self.period  # noqa: N806
        ed = np.gradient(e, T, axis=0)
        edd = np.gradient(ed, T, axis=0)
        d = (np.einsum("tij,tj->ti", lin.mass, edd)
             + np.einsum("tij,tj->ti", lin.damping, ed)
             + np.einsum("tij,tj->ti", lin.stiffness, e)
             + (self.kd + self.viscous) * ed + self.kp * e)
        if self.lead:
            idx = np.arange(d.shape[0], dtype=np.float64)
            d = np.column_stack([np.interp(idx + self.lead, idx, col) for col in d.T])
        out: FloatArray = d
        return out

    def _update(self, tau_ilc: FloatArray, tau_fb: FloatArray) -> FloatArray:
        ref, lin, q = self.prepared(tau_ilc.shape[0])
        if tau_ilc.shape[1] != self.model.n:
            raise IlcShapeError(f"tau_ilc has {tau_ilc.shape[1]} joints, model {self.model.n}")
        e = error_from_feedback(tau_fb, ref, self.kp, self.kd, self.period, self.velocity,
                                self.cutoff_hz)
        # The estimate is low-passed (zero-phase, twice Q's cut-off) before it is
        # differentiated: the encoder's steps, twice differentiated, would otherwise leave
        # ~0.3 N·m of noise in the memory (measured with the XM430's 1.53 mrad steps).
        return q(tau_ilc + self.gamma * self.correction(self._pre(q)(e), lin))

    def _pre(self, q: QFilter) -> QFilter:
        fc = pre_cutoff(q.cutoff_hz, q.rate_hz)
        if self._pre_q is None or self._pre_q.cutoff_hz != fc:
            self._pre_q = QFilter(fc, q.rate_hz, q.order)
        return self._pre_q

