"""The design check run before anything moves: PD loop stability and the law's convergence.

Per joint, the arm is taken as decoupled along the reference: ``J q̈ + b q̇ + k q = u`` with
``J`` the diagonal of ``M(q_d)`` (armature included), ``k`` its gravity stiffness, and ``b``
unmodelled viscous friction. The stated uncertainty (``design.*``) gives the corners the
true arm may sit at: ``J`` and ``k`` scaled by ``1 + u`` or ``1 / (1 + u)``, ``b`` from 0 to
``design.friction``. Each corner is discretised exactly at the control rate with the
zero-order hold and the stated delay, closed with the PD through its velocity path, and

* the PD loop must be stable at every corner (spectral radius < 1); the gain margin is how
  far ``Kp, Kd`` could be scaled up before the worst corner loses stability;
* the law must contract the memory at every frequency, ``sup |Q (1 + gamma H G)| < 1``
  (Bristow et al. 2006, monotonic convergence), with ``G`` the true loop from feedforward
  to feedback effort and ``H`` what the law makes of the feedback (1 for the paper and
  robust laws; the nominal inverse model for the model law, whose Q cut-off is the highest
  one, up to ``learning.q_cutoff``, that meets the condition with ``design.margin`` to spare).

An unstable PD loop or a robust/model law that would not converge is refused with an
:class:`IlcConfigError` naming the keys to change. The paper law has no Q and does not
converge monotonically above the PD bandwidth (its error regrows over many trials): that
is reported, not refused, since it is the paper's law as written.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm
from scipy.signal import butter, sosfreqz

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.config import Config
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.filters import QFilter
from ilc_ros.core.laws.model_law import ModelLaw, linearise, pre_cutoff
from ilc_ros.core.model.robot import RobotModel
from ilc_ros.core.trajectory import ReferenceTable

__all__ = ["DesignReport", "LatencyBudget", "design_check", "latency_budget", "loop_matrices",
           "model_law"]

_W = np.pi * np.logspace(-3.5, 0, 200)  # rad/sample, up to Nyquist


def loop_matrices(j: float, b: float, k: float, kp: float, kd: float, period: float,
                  delay: float, velocity: str, alpha: float
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One joint's sampled PD loop: ``z+ = A z + B w``, feedback effort ``K z``.

    Parameters
    ----------
    j, b, k : float [kg·m², N·m·s/rad, N·m/rad]
        Inertia, viscous friction and stiffness of the joint.
    kp, kd : float
        PD gains; the PD acts on the sample and its output is held for a period.
    period, delay : float [s]
        Control period and extra delay from sample to actuation (fractions included).
    velocity : {"measured", "filtered"}
        The D term's velocity: the true one, or the low-passed backward difference.
    alpha : float
        That filter's pole, ``exp(-2 pi f_c T)``.

    Returns
    -------
    A : (nz, nz) ndarray, B : (nz,) ndarray, K : (nz,) ndarray
        State ``[q, v, (q_prev, v_f), u_{i-1}, ..., u_{i-m-1}]``.
    """
    ac = np.array([[0.0, 1.0, 0.0], [-k / j, -b / j, 1.0 / j], [0.0, 0.0, 0.0]])

    def zoh(t: float) -> tuple[FloatArray, FloatArray]:
        e = expm(ac * t)
        return e[:2, :2], e[:2, 2]

    m, f = divmod(delay, period)
    m = int(m)
    phi, b_new = zoh(period)
    b_old = np.zeros(2)
    if f > 1e-12:
        phi_rest, g_rest = zoh(period - f)
        b_old = phi_rest @ zoh(f)[1]
        b_new = g_rest
    filt = velocity == "filtered"
    nf = 2 if filt else 0
    nh = m + 1
    nz = 2 + nf + nh
    kz = np.zeros(nz)  # u_i - w_i = the feedback effort
    kz[0] = -kp
    vf_row = np.zeros(nz)
    if filt:
        vf_row[0], vf_row[2], vf_row[3] = (1 - alpha) / period, -(1 - alpha) / period, alpha
        kz += -kd * vf_row
    else:
        kz[1] = -kd
    a = np.zeros((nz, nz))
    bw = np.zeros(nz)
    h0 = 2 + nf
    # u_{i-m}: the current command when m = 0, else from the history
    if m == 0:
        u_cur, w_cur = kz, 1.0
    else:
        u_cur, w_cur = np.eye(nz)[h0 + m - 1], 0.0
    a[:2, :2] = phi
    a[:2] += np.outer(b_new, u_cur) + np.outer(b_old, np.eye(nz)[h0 + m])
    bw[:2] = b_new * w_cur
    if filt:
        a[2, 0] = 1.0
        a[3] = vf_row
    a[h0] = kz
    bw[h0] = 1.0
    for s in range(1, nh):
        a[h0 + s, h0 + s - 1] = 1.0
    return a, bw, kz


def _response(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    """``c (zI - a)^-1 b`` on :data:`_W`, complex (len(_W),)."""
    z = np.exp(1j * _W)[:, None, None] * np.eye(a.shape[0]) - a
    x = np.linalg.solve(z, np.broadcast_to(b, (len(_W), len(b)))[:, :, None])[:, :, 0]
    return np.asarray(x @ c)


def _q_gain(cutoff: float, rate: float, order: int) -> FloatArray:
    """|Q| of the zero-phase (forward-backward) Butterworth on :data:`_W`."""
    sos = butter(order, cutoff, btype="low", fs=rate, output="sos")
    return np.asarray(np.abs(sosfreqz(sos, worN=_W)[1]) ** 2)


@dataclass
class DesignReport:
    """What the check found; :attr:`lines` is what the runner prints.

    Attributes
    ----------
    rho : (n,) ndarray
        Worst spectral radius of each joint's PD loop over the uncertainty.
    gain_margin : (n,) ndarray
        Factor on ``Kp, Kd`` at which the worst corner becomes unstable (capped at 100).
    factor : float
        ``sup |Q (1 + gamma H G)|`` of the law, worst joint and corner.
    q_cutoff : float or None [Hz]
        The Q cut-off the law uses (the model law's is chosen here).
    """

    rho: FloatArray
    gain_margin: FloatArray
    factor: float = math.nan
    q_cutoff: float | None = None
    lines: list[str] = field(default_factory=list)


def _poses(ref: ReferenceTable, count: int = 12) -> ReferenceTable:
    idx = np.unique(np.linspace(0, ref.q.shape[0] - 1, count).round().astype(int))
    return ReferenceTable(ref.t[idx], ref.q[idx], ref.qd[idx], ref.qdd[idx])


@dataclass(frozen=True)
class _Loops:
    """One configuration's decoupled joint loops at poses along the reference (rows)."""

    rate: float  # trial.rate [Hz]
    period: float  # its inverse [s]
    delay: float  # design.delay [s]
    u: float  # design.mass_uncertainty
    velocity: str
    alpha: float  # the D term's velocity filter's pole
    modelled: FloatArray  # robot.viscous: the model's own, there at every corner
    fric_lo: FloatArray  # the least viscous friction stated, the model's included
    fric: FloatArray  # the most
    jd: FloatArray  # (poses, n) [kg·m²]: diagonal of M(q_d), armature included
    kdiag: FloatArray  # (poses, n) [N·m/rad]: of the gravity stiffness
    ddiag: FloatArray  # (poses, n) [N·m·s/rad]: of the damping, d tau / d qdot

    def stable(self, jn: int, kp: float, kd: float, delay: float, residual: bool = False
               ) -> bool:
        """Whether joint ``jn`` is stable at every pose and inertia scale, the least friction
        and the gravity stiffness (``residual``: the model's error in it, ``u`` times it)."""
        scales = (1.0 + self.u, 1.0 / (1.0 + self.u))
        for p, sc in itertools.product(range(self.jd.shape[0]), scales):
            k = self.kdiag[p, jn]
            for kk in [self.u * abs(k), -self.u * abs(k)] if residual else [float(k * sc)]:
                a = loop_matrices(self.jd[p, jn] * sc, self.fric_lo[jn], kk, kp, kd,
                                  self.period, delay, self.velocity, self.alpha)[0]
                if np.max(np.abs(np.linalg.eigvals(a))) >= 1.0:
                    return False
        return True

    def corners(self, n: int) -> Iterator[tuple[int, int, float, float]]:
        """Each joint, pose and corner (inertia scale, friction) checked, the model's first."""
        scales = (1.0 + self.u, 1.0 / (1.0 + self.u))
        for jn, p in itertools.product(range(n), range(self.jd.shape[0])):
            lo, hi = self.fric_lo[jn], self.fric[jn]
            yield from [(jn, p, 1.0, lo)] + [(jn, p, s, b) for s in scales for b in (lo, hi)]

    def margin(self, jn: int, kp: float, kd: float) -> float:
        """Factor on ``kp, kd`` at which joint ``jn`` loses stability (100 at most)."""
        # At the lightest corner: the one a stiffer PD destabilises first.
        p, u = int(np.argmin(self.jd[:, jn])), self.u
        for gm in np.geomspace(1.0, 100.0, 60):
            a = loop_matrices(self.jd[p, jn] / (1 + u), self.fric_lo[jn],
                              self.kdiag[p, jn] / (1 + u), kp * gm, kd * gm, self.period,
                              self.delay, self.velocity, self.alpha)[0]
            if np.max(np.abs(np.linalg.eigvals(a))) >= 1.0:
                return float(gm)
        return 100.0

    def law_h(self, kp: FloatArray, kd: FloatArray) -> FloatArray:
        """The model law's H per joint and pose on :data:`_W` (complex): what it makes of
        the feedback, through its nominal inverse model."""
        h = np.ones((self.jd.shape[1], self.jd.shape[0], len(_W)), complex)
        T, z1, d1 = self.period, np.exp(-1j * _W), 1j * np.sin(_W) / self.period  # noqa: N806
        if self.velocity == "filtered":
            a = self.alpha
            fb_of_e = kp[:, None] + kd[:, None] * (1 - a) * (1 - z1) / T / (1 - a * z1)
        else:
            fb_of_e = kp[:, None] + kd[:, None] * (1 - z1) / T
        lead = np.exp(1j * _W * (0.5 + self.delay * self.rate))
        for jn, p in np.ndindex(*h.shape[:2]):
            damp = self.ddiag[p, jn] + self.fric_lo[jn] + kd[jn]  # the law's, friction_min in
            inv = self.jd[p, jn] * d1**2 + damp * d1 + self.kdiag[p, jn] + kp[jn]
            h[jn, p] = inv / fb_of_e[jn] * lead
        return h

    @classmethod
    def of(cls, cfg: Config, model: RobotModel, ref: ReferenceTable, count: int) -> _Loops:
        """The loops of ``cfg`` with ``model`` (the nominal) at ``count`` poses along ``ref``."""
        c, dz, rate = cfg.controller, cfg.design, cfg.trial.rate
        T = 1.0 / rate  # noqa: N806
        modelled, fric = np.asarray(cfg.robot.viscous, float), np.asarray(dz.friction, float)
        lin = linearise(model, _poses(ref, count))
        return cls(rate, T, dz.delay, dz.mass_uncertainty, c.velocity,
                   math.exp(-2 * math.pi * c.velocity_cutoff * T), modelled,
                   np.minimum(np.asarray(dz.friction_min, float), fric) + modelled,
                   fric + modelled, np.einsum("tii->ti", lin.mass),
                   np.einsum("tii->ti", lin.stiffness), np.einsum("tii->ti", lin.damping))


def _pd_lines(cfg: Config, model: RobotModel, lp: _Loops, rho: FloatArray,
              margin: FloatArray) -> list[str]:
    """The check's heading and a line per joint: its inertia, spectral radius, gain margin."""
    u, modelled, arm = lp.u, lp.modelled, np.asarray(cfg.robot.armature, float)
    lines = [
        f"design check: PD at {lp.rate:g} Hz ({lp.velocity} velocity), delay "
        f"{lp.delay * 1e3:g} ms, inertia x/÷ {1 + u:g}, unmodelled viscous friction "
        f"{(lp.fric_lo - modelled).min():g}..{(lp.fric - modelled).max():g} N·m·s/rad"
        + (f" over the model's {'/'.join(f'{b:g}' for b in modelled)}" if modelled.any()
           else "")]
    for jn, name in enumerate(model.joints):
        jd = lp.jd[:, jn]
        lines.append(
            f"  {name}: J {jd.min():.3g}..{jd.max():.3g} kg·m² (armature "
            f"{arm[jn]:g}), spectral radius {rho[jn]:.4f}, gain margin "
            f"{'>100' if margin[jn] >= 100 else f'{margin[jn]:.2g}'}x")
    return lines


def design_check(cfg: Config, model: RobotModel, ref: ReferenceTable,
                 strict: bool = True, margins: bool = True) -> DesignReport:
    """Check the PD loop and the law of ``cfg`` along ``ref`` with ``model`` (the nominal).

    Raises
    ------
    IlcConfigError
        With ``strict``, if the PD loop is unstable at a corner of the stated uncertainty,
        or the robust or model law would not converge even on its own model.

    With ``margins=False`` the gain margins are not searched (the law only needs its Q).
    """
    c, lc, n, lp = cfg.controller, cfg.learning, model.n, _Loops.of(cfg, model, ref, 12)
    law, gamma = lc.law, lc.gamma
    kp, kd = np.asarray(c.kp, float), np.asarray(c.kd, float)
    rho = np.zeros(n)
    worst = np.zeros((n, len(_W)))  # max over poses and corners of |1 + gamma H G|
    nominal = np.zeros((n, len(_W)))  # the same for the model itself (friction_min)
    loops: list[tuple[FloatArray, bool]] = []  # model law: (gamma H G, nominal?) per corner
    # H: what the law makes of the feedback; 1 but for the model law
    h = lp.law_h(kp, kd) if law == "model" else np.ones((n, lp.jd.shape[0], len(_W)), complex)
    for jn, p, s, bb in lp.corners(n):
        a, bw, kz = loop_matrices(lp.jd[p, jn] * s, bb, lp.kdiag[p, jn] * s, kp[jn], kd[jn],
                                  lp.period, lp.delay, lp.velocity, lp.alpha)
        rho[jn] = max(rho[jn], float(np.max(np.abs(np.linalg.eigvals(a)))))
        hg = gamma * h[jn, p] * _response(a, bw, kz)
        if law == "model":
            loops.append((hg, s == 1.0 and bb == lp.fric_lo[jn]))
        val = np.abs(1 + hg)
        worst[jn] = np.maximum(worst[jn], val)
        if s == 1.0:
            nominal[jn] = np.maximum(nominal[jn], val)
    margin = np.array([lp.margin(jn, kp[jn], kd[jn]) if margins else 100.0
                       for jn in range(n)], dtype=float)
    rep = DesignReport(rho, margin, lines=_pd_lines(cfg, model, lp, rho, margin))
    bad = np.flatnonzero(rho >= 1.0)
    if strict and bad.size:
        j, rate = int(bad[0]), lp.rate
        raise IlcConfigError(
            "controller.kd", c.kd,
            f"PD loop unstable at {rate:g} Hz on {model.joints[j]} (spectral radius "
            f"{rho[j]:.3f} with J down to {lp.jd[:, j].min() / (1 + lp.u):.3g} kg·m²): lower "
            "controller.kp/kd, raise trial.rate, or state the gearbox's robot.armature")
    _law_lines(rep, cfg, worst.max(axis=0), nominal.max(axis=0), loops, lp.rate, strict)
    return rep


def _model_cutoff(loops: list[tuple[FloatArray, bool]], cap: float, rate: float, order: int,
                  target: float) -> tuple[float, FloatArray, FloatArray, bool]:
    """The model law's Q cut-off, its ``|1 + gamma Q H G|`` over the uncertainty and for the
    model, and whether that cut-off meets ``target`` over the whole uncertainty."""
    hgs, is_nom = np.array([hg for hg, _ in loops]), np.array([flag for _, flag in loops])

    def curves(f: float) -> tuple[FloatArray, FloatArray, float, float]:
        q = _q_gain(f, rate, order)
        vals = np.abs(1 + _q_gain(pre_cutoff(f, rate), rate, order) * hgs)
        w, w_nom = vals.max(axis=0), vals[is_nom].max(axis=0)
        return w, w_nom, float(np.max(q * w)), float(np.max(q * w_nom))

    # Highest cut-off first: the first to meet the target over the uncertainty wins,
    # else the first that meets it for the model itself, else the lowest candidate.
    cands = [float(f) for f in np.geomspace(0.2, cap, 40)[::-1]]
    found = fallback = None
    for f in cands:
        w, w_nom, f_all, f_model = curves(f)
        if f_all <= target:
            found = (f, w, w_nom)
            break
        if fallback is None and f_model <= target:
            fallback = (f, w, w_nom)
    fc, mx, nom = found or fallback or (cands[-1], *curves(cands[-1])[:2])
    return fc, mx, nom, found is not None


def _law_lines(rep: DesignReport, cfg: Config, mx: FloatArray, nom: FloatArray,
               loops: list[tuple[FloatArray, bool]], rate: float, strict: bool) -> None:
    """The law's convergence factor over the uncertainty (``mx``) and for the model (``nom``),
    each the worst joint's ``|1 + gamma H G|`` on :data:`_W`; for the model law, whose error
    estimate goes through Q too, ``|1 + gamma Q H G|`` from each corner's ``loops``."""
    lc = cfg.learning
    law, order = lc.law, int(lc.q_order)
    f_hz = _W * rate / (2 * np.pi)
    if law == "paper":
        over = f_hz[mx >= 1.0]
        rep.factor = float(mx.max())
        rep.lines.append(
            f"  law paper (gamma {lc.gamma:g}, no Q): sup|1 + gamma G| = {rep.factor:.3f}; "
            + (f"not monotonic above {over.min():.3g} Hz (the error regrows over many "
               "trials; learning.monitor guards it)" if over.size else "monotonic"))
        return
    if not lc.q_cutoff < rate / 2:  # the Q-filter's own rule, checked first
        raise IlcConfigError("learning.q_cutoff", lc.q_cutoff,
                             f"must be in (0, {rate / 2}) Hz (Nyquist)")
    cap = min(lc.q_cutoff, 0.45 * rate)
    fc, robust_ok = cap, True
    if law == "model":
        fc, mx, nom, robust_ok = _model_cutoff(loops, cap, rate, order,
                                               1.0 - cfg.design.margin)
    q = _q_gain(fc, rate, order)
    rep.factor, rep.q_cutoff = float(np.max(q * mx)), fc
    f_nom = float(np.max(q * nom))
    at = f_hz[int(np.argmax(q * mx))]
    rep.lines.append(
        f"  law {law} (gamma {lc.gamma:g}, Q {fc:.3g} Hz"
        + (f" of at most {lc.q_cutoff:g}" if law == "model" else "")
        + f"): sup|Q(1 + gamma H G)| = {f_nom:.3f} for the model, {rep.factor:.3f} over the "
        f"uncertainty (at {at:.3g} Hz): "
        + ("monotonic" if rep.factor < 1 else "monotonic for the model only"
           if f_nom < 1 else "NOT monotonic"))
    if not robust_ok:
        rep.lines.append("  (no Q cut-off keeps the model law monotonic over the whole stated "
                         "uncertainty; it is chosen for the model itself)")
    if strict and f_nom >= 1.0:
        raise IlcConfigError(
            "learning.q_cutoff", lc.q_cutoff,
            f"the {law} law diverges even on its own model (sup|Q(1 + gamma H G)| = "
            f"{f_nom:.3f}): lower learning.q_cutoff or learning.gamma, or state "
            "design.friction_min")


def model_law(cfg: Config, model: RobotModel,
              reference: Callable[[int], ReferenceTable]) -> ModelLaw:
    """The model law of a resolved configuration (``learning``, ``controller``, ``design``).

    Its Q cut-off is the design check's for the trial's reference (computed once per trial
    length, for ``trial.duration`` here); the correction leads by half a sample plus
    ``design.delay``.
    """
    lc, c, rate = cfg.learning, cfg.controller, cfg.trial.rate

    def qfilter(n: int) -> QFilter:
        fc = design_check(cfg, model, reference(n), strict=False, margins=False).q_cutoff
        return QFilter(float(fc if fc is not None else lc.q_cutoff), rate, lc.q_order)

    law = ModelLaw(model, reference, 1.0 / rate, c.kp, c.kd,
                   c.velocity, c.velocity_cutoff, qfilter, lc.gamma,
                   0.5 + cfg.design.delay * rate,
                   lc.feedforward_limit,
                   cfg.design.friction_min
                   + cfg.robot.viscous)
    # Linearise now, at start-up, not after trial 0: an update that takes seconds between
    # trials delays the next homing move (measured on the loaded machine: it then began
    # late and was judged failed at once, with the arm still moving from the trial).
    law.prepared(max(2, cfg.n_samples))
    return law


#: The share of the loops' delay tolerance the graph's latency budget takes in a moving
#: phase (between phases, the arm held at rest, the mixer brakes only past the whole of it)
LATENCY_MARGIN = 0.8


@dataclass(frozen=True)
class LatencyBudget:
    """How much delay the loops closed through the host tolerate, and the brake's gains.

    Attributes
    ----------
    tolerance : (n,) ndarray [s]
        Largest loop delay (sample to actuation, beyond the zero-order hold) at which the
        PD and the hold loops stay stable at every corner of the stated uncertainty.
    bound : float [s]
        The graph's state-to-command latency budget: ``safety.max_latency``, or 0.8 of
        ``tolerance`` less ``design.delay`` and one controller cycle (the stack's
        read-update-write: an answer to state k acts from cycle k+1 on).
    brake_kp : (n,) ndarray [N·m/rad]
    brake_kd : (n,) ndarray [N·m·s/rad]
        The brake's PD: the hold's, ``kp`` scaled by ``s**2`` and ``kd`` by ``s`` (the same
        damping ratio, ``s`` times the bandwidth), with the largest ``s`` that stays stable
        with ``safety.brake_delay`` of delay around gravity fed back at the measured pose.
    brake_scale : float
        That ``s``.
    lines : list of str
        What the runner prints.
    """

    tolerance: FloatArray
    bound: float
    brake_kp: FloatArray
    brake_kd: FloatArray
    brake_scale: float
    lines: list[str]


_BRAKE_SCALES = (1.0, 0.71, 0.5, 0.35, 0.25, 0.18, 0.125)


def _tolerance(lp: _Loops, jn: int, gains: list[tuple[FloatArray, FloatArray]]) -> float:
    """The largest delay [s] joint ``jn`` stays stable with under each of ``gains``."""
    worst = 0.1  # s: a search ceiling far above any PD through a graph
    for kp, kd in gains:
        if not lp.stable(jn, kp[jn], kd[jn], 0.0):
            return 0.0
        lo, hi = 0.0, worst
        if lp.stable(jn, kp[jn], kd[jn], hi):
            continue
        for _ in range(12):  # bisection on the spectral radius
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if lp.stable(jn, kp[jn], kd[jn], mid) else (lo, mid)
        worst = lo
    return worst


def latency_budget(cfg: Config, model: RobotModel, ref: ReferenceTable
                   ) -> LatencyBudget:
    """The delay the PD and hold loops of ``cfg`` tolerate along ``ref``, and the brake.

    Each joint is the decoupled loop of :func:`design_check` (inertia and gravity stiffness
    at the worst corner of ``design.mass_uncertainty``, the least friction stated), and the
    tolerance is found by bisection on its spectral radius.
    """
    c, s, lp = cfg.controller, cfg.safety, _Loops.of(cfg, model, ref, 6)
    gains = [(np.asarray(c.kp, float), np.asarray(c.kd, float)),
             (np.asarray(s.hold_kp, float), np.asarray(s.hold_kd, float))]
    tol = np.array([_tolerance(lp, jn, gains) for jn in range(model.n)], dtype=float)
    known = lp.delay + lp.period
    # LATENCY_MARGIN: the tolerance is the worst corner's already; a fifth more for what
    # the decoupled model leaves out (the coupling between joints, the arm's own transport).
    derived = LATENCY_MARGIN * max(0.0, float(tol.min()) - known)
    bound = s.max_latency if s.max_latency > 0 else derived
    (hkp, hkd), brake_delay = gains[1], s.brake_delay
    scale = _BRAKE_SCALES[-1]
    for cand in _BRAKE_SCALES:  # gravity fed back: only the model's error in it is left
        if all(lp.stable(jn, hkp[jn] * cand**2, hkd[jn] * cand, d, residual=True)
               for jn in range(model.n) for d in (0.0, brake_delay)):
            scale = cand
            break
    lines = [f"loop delay: the PD and hold loops at {lp.rate:g} Hz stay stable up to "
             + "/".join(f"{1e3 * t:.1f}" for t in tol) + " ms; less design.delay "
             f"{1e3 * cfg.design.delay:g} ms and one {1e3 * lp.period:g} ms controller cycle, "
             f"the graph may take {1e3 * bound:.2f} ms from a state to its command"
             + (" (safety.max_latency)" if s.max_latency > 0 else " (0.8 of the rest)")
             + f"; the brake: gravity plus {scale:g}x the hold's bandwidth (kp "
             + "/".join(f"{x:.3g}" for x in hkp * scale**2) + ", kd "
             + "/".join(f"{x:.3g}" for x in hkd * scale)
             + f"), stable with {1e3 * brake_delay:g} ms of delay"]
    if bound <= 0.0:
        lines.append("  warning: no latency is left for the graph: lower controller.kp/kd or "
                     "raise trial.rate")
    return LatencyBudget(tol, bound, hkp * scale**2, hkd * scale, scale, lines)
