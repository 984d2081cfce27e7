"""Reference-update ILC for arms behind a position-only trajectory controller.

The arm's own servo loop closes position; what ilc_ros can change is the reference it is
given. Trial k plays ``q_ref = q_d + dq[k]`` and the correction learns from the measured
error ``e[k] = q_d - q[k]`` on the trial grid::

    dq[k+1] = Q(dq[k] + L e[k] advanced by m samples)

(the ``:ref`` variant of IterativeLearningControl2.jl). ``Q`` is the zero-phase Q-filter
of the effort laws, ``L`` a per-joint gain and ``m`` a per-joint phase lead that makes up
for the servo's lag. Both are configured, or chosen from a per-joint first-order model of
the servo loop fitted to trial 0 (:func:`identify_servo`). :meth:`ReferenceLaw.design_check`
gives the contraction factor ``rho = max_w |Q(w)| |1 - L e^{jwm} G(w)|`` of that model: the
correction converges monotonically (in frequency) when ``rho < 1``.

Also here: :func:`resample`, which puts samples that arrive at the arm's own stamps onto
the trial grid (scoring, learning and the bag reader use the same one).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter, sosfreqz

from ilc_ros.core.checks import FloatArray, as_vector, check_finite
from ilc_ros.core.errors import IlcConfigError, IlcShapeError, IlcValueError
from ilc_ros.core.filters import QFilter, fill_gaps

__all__ = ["resample", "ServoModel", "identify_servo", "ReferenceLaw", "design_reference_law"]

#: Largest phase lead tried by the identified design [samples].
MAX_LEAD = 12
#: Halvings of L tried when a design does not contract, before that joint stops learning.
MAX_HALVINGS = 4


def resample(stamps_ns: np.ndarray, values: FloatArray, start_ns: int, period_ns: int,
             n_samples: int, max_gap_ns: int) -> FloatArray:
    """Values measured at their own stamps, linearly interpolated onto the trial grid.

    Parameters
    ----------
    stamps_ns : (M,) int array [ns]
        Sample stamps, increasing.
    values : (M, n) ndarray
        One row per stamp (positions [rad] or velocities [rad/s]).
    start_ns, period_ns : int [ns]
        Grid point ``i`` is at ``start_ns + i * period_ns``.
    n_samples : int
        Grid points, N.
    max_gap_ns : int [ns]
        A grid point farther than this from the nearest sample on either side (before the
        first, after the last, or inside a silence) is left NaN: not invented.

    Returns
    -------
    (N, n) ndarray, NaN rows where no sample covers the grid point.
    """
    t = np.asarray(stamps_ns, dtype=np.int64)
    v = np.asarray(values, dtype=np.float64).reshape(len(t), -1)
    out = np.full((n_samples, v.shape[1]), np.nan)
    if len(t) == 0:
        return out
    if np.any(np.diff(t) <= 0):
        raise IlcValueError("resample: stamps must increase")
    grid = start_ns + np.arange(n_samples, dtype=np.int64) * period_ns
    after = np.searchsorted(t, grid, side="left")  # first sample at or after each point
    prev = np.clip(after - 1, 0, len(t) - 1)
    nxt = np.clip(after, 0, len(t) - 1)
    exact = (after < len(t)) & (t[nxt] == grid)
    ok = exact | ((after > 0) & (after < len(t)) & (grid - t[prev] <= max_gap_ns)
                  & (t[nxt] - grid <= max_gap_ns))
    # Relative times in float: int64 ns differences are exact, their ratios need float.
    tt = (t - start_ns).astype(np.float64)
    gg = (grid - start_ns).astype(np.float64)
    for j in range(v.shape[1]):
        out[ok, j] = np.interp(gg[ok], tt, v[:, j])
    return out


@dataclass(frozen=True)
class ServoModel:
    """Per-joint discrete first-order lag with a dead time, on the trial grid.

    ``y[i] = a y[i-1] + b u[i-d] + c``: u the reference, y the measured position [rad],
    ``c`` a constant offset (gravity sag of a servo without gravity compensation).

    Attributes
    ----------
    a, b, c : (n,) ndarray
    delay : (n,) int ndarray [samples]
    period : float [s]
    fit : (n,) ndarray
        Residual RMS of the fit [rad].
    """

    a: FloatArray
    b: FloatArray
    c: FloatArray
    delay: np.ndarray
    period: float
    fit: FloatArray

    def response(self, w: FloatArray) -> FloatArray:
        """Frequency response G(e^{jw}) at normalised frequencies ``w`` (M,) [rad/sample]:
        (M, n) complex."""
        z = np.exp(1j * np.asarray(w, dtype=np.float64))[:, None]
        return np.asarray(self.b * z ** (-self.delay.astype(np.float64))
                          / (1.0 - self.a / z))

    def dc_gain(self) -> FloatArray:
        """G(1) per joint, (n,) [-]."""
        return np.asarray(self.b / (1.0 - self.a))

    def as_dict(self) -> dict[str, list[float]]:
        """JSON-ready summary (summary.json ``design.model``)."""
        return {"a": self.a.tolist(), "b": self.b.tolist(), "c": self.c.tolist(),
                "delay_samples": self.delay.astype(int).tolist(), "fit_rms_rad": self.fit.tolist()}


def identify_servo(u: FloatArray, y: FloatArray, period: float,
                   max_delay: int = MAX_LEAD) -> ServoModel:
    """Fit :class:`ServoModel` per joint to trial 0 by its simulation error.

    For each dead time d and pole a on a grid, the reference is run through the unit-gain
    lag and the gain b/(1-a) and offset c follow by least squares; the (d, a) whose
    simulated output is closest to the measurement wins. An output-error fit: the
    encoder's 1.5 mrad steps, which bias a one-step-ahead (equation-error) fit towards
    noise, are averaged out over the trial.

    Parameters
    ----------
    u, y : (N, n) ndarray [rad]
        Reference played and position measured on the grid (NaN rows are filled by
        interpolation first).
    period : float [s]
    max_delay : int [samples]

    Raises
    ------
    IlcShapeError
        Shapes differ, or fewer than ``max_delay + 10`` samples.
    """
    uu, _ = fill_gaps(np.asarray(u, dtype=np.float64))
    yy, _ = fill_gaps(np.asarray(y, dtype=np.float64))
    if uu.shape != yy.shape or uu.ndim != 2 or uu.shape[0] < max_delay + 10:
        raise IlcShapeError(f"identify_servo: u {uu.shape}, y {yy.shape}: need equal (N, n) "
                            f"with N >= {max_delay + 10}")
    n_s, n = uu.shape
    a, b, c, fit = (np.zeros(n) for _ in range(4))
    delay = np.zeros(n, dtype=np.int64)
    poles = np.linspace(0.0, 0.95, 39)
    for j in range(n):
        best: tuple[float, float, float, float, int] | None = None
        for d in range(max_delay + 1):
            shifted = np.concatenate([np.full(d, uu[0, j]), uu[:n_s - d, j]])
            for p in poles:
                # unit-DC-gain lag started at rest at u[0]: x[i] = p x[i-1] + (1-p) u[i-d]
                x = lfilter([1.0 - p], [1.0, -p], shifted - uu[0, j]) + uu[0, j]
                phi = np.column_stack([x, np.ones(n_s)])
                (g, off), *_ = np.linalg.lstsq(phi, yy[:, j], rcond=None)
                res = float(np.sqrt(np.mean((phi @ np.array([g, off]) - yy[:, j]) ** 2)))
                if best is None or res < best[0]:
                    best = (res, float(p), float(g), float(off), d)
        assert best is not None
        fit[j], a[j], g, c[j], delay[j] = best
        b[j] = g * (1.0 - a[j])
    return ServoModel(a, b, c, delay, float(period), fit)


class ReferenceLaw:
    """``dq[k+1] = Q(dq[k] + L e[k] advanced by m)``, bounded (see the module notes).

    Parameters
    ----------
    q_des : (N, n) ndarray [rad]
        The desired trajectory on the grid (the joint-limit bound applies to q_d + dq).
    gain : (n,) array_like [-]
        L per joint, >= 0 (0: that joint does not learn).
    lead : (n,) array_like of int [samples]
        Phase lead m per joint, >= 0.
    qfilter : QFilter
        At the grid's rate.
    limit : (n,) array_like [rad]
        Bound on ``|dq|``.
    lower, upper : (n,) array_like [rad]
        Joint limits less the safety margin: ``q_d + dq`` stays inside.
    """

    def __init__(self, q_des: FloatArray, gain: FloatArray, lead: np.ndarray, qfilter: QFilter,
                 limit: FloatArray, lower: FloatArray, upper: FloatArray) -> None:
        self.q_des = np.asarray(q_des, dtype=np.float64)
        n = self.q_des.shape[1]
        self.gain = as_vector(gain, n, "learning.gamma")
        self.lead = np.asarray(lead, dtype=np.int64).reshape(n)
        if np.any(self.gain < 0) or np.any(self.lead < 0):
            raise IlcConfigError("learning.gamma", self.gain.tolist(), "L and lead must be >= 0")
        self.qfilter = qfilter
        self.limit = as_vector(limit, n, "learning.reference_limit")
        self.lower = as_vector(lower, n, "joint lower limits")
        self.upper = as_vector(upper, n, "joint upper limits")

    def update(self, dq: FloatArray, e: FloatArray) -> FloatArray:
        """The next trial's correction from this trial's ``dq`` and error ``e`` (N, n) [rad].

        Rows of ``e`` that are NaN (samples never received) are filled by interpolation.

        Raises
        ------
        IlcShapeError, IlcValueError
        """
        d = np.asarray(dq, dtype=np.float64)
        if d.shape != self.q_des.shape or np.shape(e) != d.shape:
            raise IlcShapeError(f"dq {d.shape} and e {np.shape(e)} must be {self.q_des.shape}")
        check_finite(d, "dq")
        err, _ = fill_gaps(np.asarray(e, dtype=np.float64))
        n_s = d.shape[0]
        idx = np.minimum(np.arange(n_s)[:, None] + self.lead[None, :], n_s - 1)
        ahead = np.take_along_axis(err, idx, axis=0)  # e[i + m], the last value held
        out = self.qfilter(d + self.gain * ahead)
        out = np.clip(out, -self.limit, self.limit)
        return np.asarray(np.clip(self.q_des + out, self.lower, self.upper) - self.q_des)

    def design_check(self, model: ServoModel, points: int = 512) -> FloatArray:
        """``rho`` per joint (n,) [-]: ``max_w |Q(w)| |1 - L e^{jwm} G(w)|`` over [0, pi]."""
        return _rho(model, self.gain, self.lead, self.qfilter, points)


def _rho(model: ServoModel, gain: FloatArray, lead: np.ndarray, qfilter: QFilter,
         points: int = 512, mean: bool = False) -> FloatArray:
    w, h = sosfreqz(qfilter.sos, worN=points)
    q_mag = np.abs(h) ** 2  # the forward-backward pair: |H|^2, zero phase
    g = model.response(w)
    adv = np.exp(1j * w[:, None] * lead[None, :].astype(np.float64))
    r = q_mag[:, None] * np.abs(1.0 - gain * adv * g)
    if mean:  # |Q|-weighted mean over the band
        return np.asarray(np.sum(r, axis=0) / np.sum(q_mag))
    return np.asarray(np.max(r, axis=0))


def design_reference_law(q_des: FloatArray, period: float, gamma: float, lead_s: float,
                         design: str, qfilter: QFilter, limit: FloatArray, lower: FloatArray,
                         upper: FloatArray, model: ServoModel | None
                         ) -> tuple[ReferenceLaw, FloatArray | None]:
    """The law for the next trials, and its design check (None without a model).

    ``fixed``: L = gamma and a lead of ``lead_s`` on every joint. ``identify`` (needs
    ``model``): L = gamma / G(1) per joint and the lead that minimises rho. Either way, a
    joint whose rho is not below 1 has its L halved up to :data:`MAX_HALVINGS` times, and
    stops learning (L = 0) if that does not help: a law that cannot contract is not run.
    """
    n = np.shape(q_des)[1]
    if design == "identify" and model is None:
        raise IlcValueError("an identified design needs the servo model of trial 0")
    if design not in ("fixed", "identify"):
        raise IlcConfigError("learning.reference_design", design, "expected fixed or identify")
    gain = np.full(n, float(gamma))
    lead = np.full(n, round(lead_s / period), dtype=np.int64)
    if model is None:
        return ReferenceLaw(q_des, gain, lead, qfilter, limit, lower, upper), None
    if design == "identify":
        gain = float(gamma) / model.dc_gain()
        # The lead that contracts best over the band Q passes (the max is 1 - gamma at DC
        # for every lead; the mean tells them apart).
        cands = np.array([_rho(model, gain, np.full(n, m), qfilter, mean=True)
                          for m in range(MAX_LEAD + 1)])
        lead = np.argmin(cands, axis=0).astype(np.int64)
    rho = _rho(model, gain, lead, qfilter)
    for _ in range(MAX_HALVINGS):
        bad = rho >= 1.0
        if not bad.any():
            break
        gain = np.where(bad, gain / 2, gain)
        rho = _rho(model, gain, lead, qfilter)
    gain = np.where(rho >= 1.0, 0.0, gain)
    rho = _rho(model, gain, lead, qfilter)
    return ReferenceLaw(q_des, gain, lead, qfilter, limit, lower, upper), rho
