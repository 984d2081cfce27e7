"""Identify the arm's inertial parameters, armature and friction from one trial's data.

The rigid-body torque is linear in the bodies' dynamic parameters,
``tau = Y(q, v, a) theta`` (Pinocchio's ``computeJointTorqueRegressor``; ``theta`` holds
per body ``m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz``, about the joint's
origin). Armature (``J_a a``), viscous (``b v``) and Coulomb (``f_c tanh(v / v_c)``)
friction add one column per joint each, so a trial's positions and applied efforts give a
linear least-squares problem.

A free fit of all ten parameters per body comes out unphysical on a trial of a small
arm: the rotational inertia about the centre of mass is a small difference of large terms.
The fit therefore searches a physically consistent family (:func:`basis`): per body a
factor on its point mass and one on its rotational inertia, a payload mass, and the
armature and friction, each bounded below by 0 (a bounded linear least-squares problem),
regularised towards the URDF's values and the configured armature (a Tikhonov prior on
column-scaled parameters) so that what the trial does not excite, or only together (the
armature of joint 1 and link 1's ``I_zz``), stays where the model put it.

The nominal model has no friction (the ID and the model law use ``robot.*`` only), so
the refined model (:meth:`Identification.refined`) carries the inertial parameters and
the armature; the friction is reported, and learned by the ILC as before.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import lsq_linear

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcShapeError, IlcValueError
from ilc_ros.core.filters import QFilter, fill_gaps
from ilc_ros.core.model.robot import RobotModel
from ilc_ros.core.model.urdf_inertia import split_inertia

__all__ = ["Identification", "identify", "regressor", "basis", "consistent",
           "PARAMETER_NAMES"]

#: Names of one body's ten dynamic parameters, in Pinocchio's order.
PARAMETER_NAMES = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")
#: Prior spreads: a body's scale factors 1, a payload [kg], an armature [kg·m²], viscous
#: [N·m·s/rad] and Coulomb [N·m] friction.
PAYLOAD_SPREAD, ARMATURE_SPREAD, FRICTION_SPREAD = 0.1, 0.005, 0.1
_MAX_SAMPLES = 4000  # regressor rows per joint: enough for ~50 parameters, ~0.1 s


def regressor(model: RobotModel, q: FloatArray, v: FloatArray, a: FloatArray,
              coulomb_velocity: float) -> FloatArray:
    """Stacked regressor of the rigid bodies, armature and friction.

    Parameters
    ----------
    model : RobotModel
    q, v, a : (N, n) ndarray [rad, rad/s, rad/s²]
    coulomb_velocity : float [rad/s]
        ``v_c`` of the Coulomb term ``tanh(v / v_c)``.

    Returns
    -------
    Y : (N * n, 10 * n + 3 * n) ndarray
        Rows sample-major in ``model.joints`` order; columns: the bodies' parameters
        (in Pinocchio's joint order), then armature, viscous and Coulomb per joint.
    """
    n, nb = model.n, model.model.njoints - 1
    rows = np.empty((q.shape[0], n, 10 * nb + 3 * n))
    data = model.model.createData()
    for k in range(q.shape[0]):
        y = pin.computeJointTorqueRegressor(model.model, data, model._to_pin(q[k]),
                                            model._to_pin(v[k]), model._to_pin(a[k]))
        rows[k, :, :10 * nb] = y[model._idx] if not model._identity else y
    eye = np.eye(n)
    rows[:, :, 10 * nb:10 * nb + n] = a[:, :, None] * eye
    rows[:, :, 10 * nb + n:10 * nb + 2 * n] = v[:, :, None] * eye
    rows[:, :, 10 * nb + 2 * n:] = np.tanh(v / coulomb_velocity)[:, :, None] * eye
    return rows.reshape(q.shape[0] * n, -1)


@dataclass(frozen=True)
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    bodies : tuple of str
        The moving bodies' joint names, in Pinocchio's order (rows of the parameter arrays).
    nominal, identified : (nb, 10) ndarray
        Dynamic parameters per body [kg, kg·m, kg·m²] (:data:`PARAMETER_NAMES`).
    armature_nominal, armature : (n,) ndarray [kg·m²]
    viscous : (n,) ndarray [N·m·s/rad]
    coulomb : (n,) ndarray [N·m]
    residual_nominal, residual : (n,) ndarray [N·m]
        RMS of the measured effort minus the nominal model's (no friction) and minus the
        identified model's (with friction), over the samples fitted.
    mass_scale, inertia_scale : (nb,) ndarray
        Per body, the factors of :func:`basis`: identified point mass and rotational
        inertia over the URDF's.
    payload : float [kg]
        The point mass identified at the payload frame (0 when none was asked for).
    rank : int
        Numerical rank of the fitted family: how many of its combinations the trial excites.
    samples : int
        Samples fitted.
    t, tau, tau_nominal, tau_identified : (M, n) ndarray [s, N·m]
        The fitted samples' times and efforts, for plots (M <= samples).
    """

    joints: tuple[str, ...]
    bodies: tuple[str, ...]
    nominal: FloatArray
    identified: FloatArray
    mass_scale: FloatArray
    inertia_scale: FloatArray
    payload: float
    armature_nominal: FloatArray
    armature: FloatArray
    viscous: FloatArray
    coulomb: FloatArray
    residual_nominal: FloatArray
    residual: FloatArray
    rank: int
    samples: int
    t: FloatArray
    tau: FloatArray
    tau_nominal: FloatArray
    tau_identified: FloatArray

    def refined(self, base: RobotModel) -> RobotModel:
        """A copy of ``base`` with the identified inertial parameters and armature."""
        model = base.model.copy()
        for i in range(1, model.njoints):
            model.inertias[i] = pin.Inertia.FromDynamicParameters(self.identified[i - 1])
        arm = np.zeros(base.n)
        arm[base._idx] = self.armature
        model.armature = arm
        return RobotModel(model, base.joints)

    def total_mass(self) -> tuple[float, float]:
        """Mass of the moving bodies [kg]: nominal, identified."""
        return float(self.nominal[:, 0].sum()), float(self.identified[:, 0].sum())


def consistent(theta: FloatArray) -> bool:
    """Whether one body's ten parameters are physical: mass > 0, inertia about COM > 0."""
    if not theta[0] > 0.0:
        return False
    inertia = pin.Inertia.FromDynamicParameters(np.asarray(theta, dtype=float))
    return bool(np.all(np.linalg.eigvalsh(inertia.inertia) > 0.0))


def _prepare(q: FloatArray, tau: FloatArray, rate: float, cutoff_hz: float,
             trim: float) -> tuple[FloatArray, ...]:
    """Filtered positions, velocities, accelerations and efforts at the usable samples."""
    if q.ndim != 2 or q.shape != tau.shape:
        raise IlcShapeError(f"q and tau: expected the same (N, n), got {q.shape} and "
                            f"{tau.shape}")
    good = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(tau), axis=1)
    edge = max(round(trim * rate), 2)
    if good.sum() < 2 * edge + 20:
        raise IlcValueError(f"only {int(good.sum())} samples with a position and an effort; "
                            f"need more than {2 * edge + 20} for a {trim} s trim at {rate} Hz")
    idx = np.arange(q.shape[0])
    n = q.shape[1]
    filled = fill_gaps(np.hstack([q, tau]))[0]  # gaps: interpolated for the filter, never fitted
    qf, tf = filled[:, :n], filled[:, n:]
    # A zero-order hold applies tau[i] over [t_i, t_i+1): the central-difference
    # acceleration at t_i averages tau[i-1] and tau[i].
    tf[1:] = 0.5 * (tf[1:] + tf[:-1])
    lp = QFilter(cutoff_hz, rate)
    qf, tf = lp(qf), lp(tf)
    dt = 1.0 / rate
    v = np.gradient(qf, dt, axis=0)
    a = np.gradient(v, dt, axis=0)
    # Keep samples far from a gap and from the ends, where the filter and the
    # differences see made-up data.
    keep = good.copy()
    keep[:edge] = keep[-edge:] = False
    for k in np.flatnonzero(~good):
        keep[max(k - edge, 0):k + edge + 1] = False
    sel = np.flatnonzero(keep)
    if sel.size == 0:
        raise IlcValueError("no sample left after trimming the gaps and the ends")
    sel = sel[::max(1, -(-sel.size // _MAX_SAMPLES))]
    out = (idx[sel] * dt, qf[sel], v[sel], a[sel], tf[sel])
    return tuple(np.asarray(x, dtype=np.float64) for x in out)


def basis(model: RobotModel, payload_frame: str | None,
          parts: Mapping[str, tuple[FloatArray, FloatArray]] | None = None
          ) -> tuple[FloatArray, FloatArray]:
    """The physically consistent family the fit searches, as a linear map to the regressor's.

    Per body two scale factors, of its links' point masses at their centres of mass (the
    centres stay where the URDF has them) and of their rotational inertias about those
    centres; a point mass at ``payload_frame``'s origin; armature, viscous and Coulomb
    friction per joint. With every factor >= 0 each link is physical.

    Parameters
    ----------
    model : RobotModel
    payload_frame : str or None
    parts : mapping of joint name to ((10,), (10,)) ndarray, or None
        Per body, the dynamic parameters of its links' point masses and of their
        rotational inertias in the joint's frame
        (:func:`ilc_ros.core.model.urdf_inertia.body_parts`); None: the body taken as one link.

    Returns
    -------
    B : (10 nb + 3 n, 2 nb + 1 + 3 n) ndarray
        Full parameters = ``B @ x``.
    x0 : (2 nb + 1 + 3 n,) ndarray
        The nominal point: scales 1, no payload, the model's armature, no friction.
    """
    n, nb = model.n, model.model.njoints - 1
    cols = 2 * nb + 1 + 3 * n
    b = np.zeros((10 * nb + 3 * n, cols))
    for i in range(nb):
        body = model.model.inertias[i + 1]
        whole = body.toDynamicParameters()
        name = model.model.names[i + 1]
        if parts is None:
            point, rot = split_inertia(body)
        elif name not in parts:
            raise IlcValueError(f"no links given for the body of {name!r}")
        else:
            point, rot = (np.asarray(x, dtype=float) for x in parts[name])
            if not np.allclose(point + rot, whole, rtol=1e-9, atol=1e-12):
                raise IlcValueError(f"the links given for {name!r} do not add up to the "
                                    "model's body (another URDF?)")
        b[10 * i:10 * i + 10, 2 * i] = point
        b[10 * i:10 * i + 10, 2 * i + 1] = rot
    if payload_frame is not None:
        if not model.model.existFrame(payload_frame):
            raise IlcValueError(f"payload frame {payload_frame!r} is not in the model")
        fr = model.model.frames[model.model.getFrameId(payload_frame)]
        unit = fr.placement.act(pin.Inertia(1.0, np.zeros(3), np.zeros((3, 3))))
        j = fr.parentJoint - 1
        b[10 * j:10 * j + 10, 2 * nb] = unit.toDynamicParameters()
    b[10 * nb:, 2 * nb + 1:] = np.eye(3 * n)
    x0 = np.concatenate([np.ones(2 * nb), [0.0],
                         model._from_pin(np.asarray(model.model.armature, float)),
                         np.zeros(2 * n)])
    return b, x0


def identify(model: RobotModel, q: FloatArray, tau: FloatArray, rate: float, *,
             cutoff_hz: float = 5.0, prior: float = 1e-3, coulomb_velocity: float = 0.02,
             trim: float = 0.25, payload_frame: str | None = None,
             parts: Mapping[str, tuple[FloatArray, FloatArray]] | None = None
             ) -> Identification:
    """Fit inertial parameters, armature and friction to one trial.

    A bounded linear least-squares fit (``scipy.optimize.lsq_linear``) of the family of
    :func:`basis` to the regressor, with a Tikhonov prior towards the nominal model.

    Parameters
    ----------
    model : RobotModel
        The nominal model (URDF and configured armature): the prior.
    q : (N, n) ndarray [rad]
        Measured joint positions on the trial's grid (NaN rows: missing samples).
    tau : (N, n) ndarray [N·m]
        The efforts applied at those samples (held until the next one).
    rate : float [Hz]
        Sample rate of ``q`` and ``tau``.
    cutoff_hz : float [Hz]
        Zero-phase low-pass applied to ``q`` and ``tau`` before differentiating.
    prior : float [N·m]
        Weight of the prior: moving a parameter by its spread (:data:`PAYLOAD_SPREAD`
        and its neighbours; 1 for a body's factors) costs as much as this much RMS torque
        residual, so what the trial does not excite stays at the nominal value.
    coulomb_velocity : float [rad/s]
    trim : float [s]
        Samples this close to the ends or to a gap are not fitted.
    payload_frame : str or None
        Frame whose origin may carry an unknown point mass; None: no payload.
    parts : mapping or None
        The bodies' links, as :func:`basis` takes them.

    Returns
    -------
    Identification

    Raises
    ------
    IlcShapeError, IlcValueError
        Bad shapes, a bad cut-off, too few samples, an unknown frame.
    """
    if not rate > 0 or not 0 < cutoff_hz < rate / 2:
        raise IlcValueError(f"cutoff {cutoff_hz} Hz must be in (0, {rate / 2}) Hz "
                            f"at {rate} Hz")
    if q.ndim != 2 or q.shape[1] != model.n:
        raise IlcShapeError(f"q: expected (N, {model.n}), got {q.shape}")
    if not prior >= 0:
        raise IlcValueError(f"prior weight {prior} must be >= 0")
    t, qs, vs, acc, ts = _prepare(np.asarray(q), np.asarray(tau), rate, cutoff_hz, trim)
    n, nb = model.n, model.model.njoints - 1
    y = regressor(model, qs, vs, acc, coulomb_velocity)
    b, x0 = basis(model, payload_frame, parts)
    a = y @ b
    # In units of each parameter's prior spread, the data term as an RMS over the rows:
    # a parameter moves one spread only if that lowers the RMS residual by ~prior N·m.
    spread = np.concatenate([np.ones(2 * nb), [PAYLOAD_SPREAD], np.full(n, ARMATURE_SPREAD),
                             np.full(2 * n, FRICTION_SPREAD)])
    a_u = a * spread / np.sqrt(a.shape[0])
    sv = np.linalg.svd(a_u, compute_uv=False)
    rank = int(np.sum(sv > sv[0] * 1e-8))
    aug = np.vstack([a_u, prior * np.eye(a.shape[1])])
    rhs = np.concatenate([ts.reshape(-1) / np.sqrt(a.shape[0]), prior * x0 / spread])
    lower = np.zeros(a.shape[1])
    lower[:2 * nb] = 1e-3  # a body keeps some mass and inertia
    upper = np.full(a.shape[1], np.inf)  # no payload frame: a zero column, kept at 0
    x = lsq_linear(aug, rhs, bounds=(lower / spread, upper), method="bvls").x * spread
    theta0, theta = b @ x0, b @ x
    pred0 = (y[:, :10 * nb + n] @ theta0[:10 * nb + n]).reshape(-1, n)
    pred = (y @ theta).reshape(-1, n)
    return Identification(
        joints=model.joints, bodies=tuple(model.model.names[1:]),
        nominal=theta0[:10 * nb].reshape(nb, 10),
        identified=theta[:10 * nb].reshape(nb, 10),
        mass_scale=x[0:2 * nb:2], inertia_scale=x[1:2 * nb:2], payload=float(x[2 * nb]),
        armature_nominal=theta0[10 * nb:10 * nb + n], armature=theta[10 * nb:10 * nb + n],
        viscous=theta[10 * nb + n:10 * nb + 2 * n], coulomb=theta[10 * nb + 2 * n:],
        residual_nominal=np.sqrt(np.mean((ts - pred0) ** 2, axis=0)),
        residual=np.sqrt(np.mean((ts - pred) ** 2, axis=0)),
        rank=rank, samples=int(ts.shape[0]),
        t=t, tau=ts, tau_nominal=pred0, tau_identified=pred,
    )
