"""What a trajectory controller is sent, as arrays: trials, homing moves, holds, learners.

An arm behind a JointTrajectoryController (JTC) is given one trajectory per trial and per
homing move, not a command per sample. This module builds their points (no ROS: the
transport turns :class:`Points` into a ``trajectory_msgs/JointTrajectory``) and holds the
two ways of learning through such a controller:

- :class:`ReferenceLearner` (position command interface only): the points carry
  ``q_ref = q_d + dq`` and :class:`~ilc_ros.core.laws.reference_ilc.ReferenceLaw` learns dq.
- :class:`EffortLearner` (position and effort): the points carry ``q_d + dq`` and, as
  effort, the inverse-dynamics feedforward tau_ID; dq is learned as above.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.config import Config
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.filters import QFilter
from ilc_ros.core.laws.reference_ilc import ReferenceLaw, design_reference_law, identify_servo
from ilc_ros.core.protocol.homing import QuinticMove
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.core.trajectory import Knots, hermite5

__all__ = ["Points", "run_up", "trial_points", "homing_points", "hold_points", "ReferenceLearner",
           "EffortLearner", "make_learner", "check_interfaces"]


@dataclass
class Points:
    """One trajectory for a JTC.

    Attributes
    ----------
    start_ns : int [ns]
        ``header.stamp``; 0 means "now" (the JTC starts it when it first samples it).
    t_ns : (K,) int64 ndarray [ns]
        ``time_from_start`` of each point, increasing.
    q, qd, qdd : (K, n) ndarray [rad, rad/s, rad/s²] (qd, qdd may be None: a hold)
    effort : (K, n) ndarray [N·m] or None
    kind : str
        ``trial``, ``homing`` or ``hold`` (for logs and tests).
    """

    start_ns: int
    t_ns: np.ndarray
    q: FloatArray
    qd: FloatArray | None
    qdd: FloatArray | None
    effort: FloatArray | None
    kind: str


def _on_knots(grid: FloatArray, period_ns: int, t_ns: np.ndarray) -> FloatArray:
    """A grid table (N, n) linearly interpolated at knot times ``t_ns``, held past its end."""
    tg = np.arange(grid.shape[0], dtype=np.float64) * period_ns
    return np.column_stack([np.interp(t_ns.astype(np.float64), tg, grid[:, j])
                            for j in range(grid.shape[1])])


def _stop_tail(q: FloatArray, v: FloatArray, a: FloatArray, stop_s: float, knot_ns: int,
               lower: FloatArray, upper: FloatArray) -> Knots:
    """Knots (from 0, excluding it) that bring (q, v, a) to rest in ``stop_s``.

    A Jazzy JTC rejects a trajectory whose last point moves
    (``allow_nonzero_velocity_at_trajectory_end`` is false by default), and after its
    last point it holds: a trial must end at rest. The quintic stops at ``q + v T / 2``
    (what a linear fall of the speed travels), kept inside the limits.
    """
    end = np.clip(q + v * stop_s / 2, lower, upper)
    zero = np.zeros_like(q)
    k = Knots(np.array([0, round(stop_s * 1e9)], dtype=np.int64), np.vstack([q, end]),
              np.vstack([v, zero]), np.vstack([a, zero]))
    t = np.arange(1, -(-k.t_ns[1] // knot_ns) + 1, dtype=np.int64) * knot_ns
    t[-1] = k.t_ns[1]
    qq, vv, aa = hermite5(k, t * 1e-9)
    vv[-1], aa[-1] = 0.0, 0.0  # exactly: the JTC compares the last velocity with float eps
    return Knots(t, qq, vv, aa)


def run_up(exp: Experiment, q0: FloatArray, v0: FloatArray, a0: FloatArray,
           run_s: float) -> Knots:
    """Knots from rest to the trial's first state (q0, v0, a0) over ``run_s``, from 0.

    Eq. 33 starts moving (q̇_d(0) = A ω): from rest at q_d(0) the first samples would carry
    a velocity step no learning can remove (it is causal). The arm instead comes to rest
    at ``q0 - v0 run_s / 2`` (homing goes there) and a quintic brings it to the trial's
    first state exactly at sample 0; the trial's stamp stays sample 0.
    """
    pre = np.clip(q0 - v0 * run_s / 2, exp.model.lower, exp.model.upper)
    zero = np.zeros_like(q0)
    k = Knots(np.array([0, round(run_s * 1e9)], dtype=np.int64), np.vstack([pre, q0]),
              np.vstack([zero, v0]), np.vstack([zero, a0]))
    knot_ns = int(exp.knots.t_ns[1] - exp.knots.t_ns[0])
    t = np.arange(0, -(-k.t_ns[1] // knot_ns), dtype=np.int64) * knot_ns
    qq, vv, aa = hermite5(k, t * 1e-9)
    vv[0], aa[0] = 0.0, 0.0
    return Knots(t, qq, vv, aa)


def trial_points(exp: Experiment, correction: FloatArray, start_ns: int, stop_s: float,
                 run_s: float, effort: FloatArray | None = None) -> Points:
    """A trial's trajectory: a run-up, ``q_d + correction`` at the reference knots, a stop.

    Parameters
    ----------
    exp : Experiment
        Its knots (``trial.reference_rate``) and grid (``trial.rate``).
    correction : (N, n) ndarray [rad]
        dq on the grid (zeros: the trajectory itself).
    start_ns : int [ns]
        Sample 0 of the trial, a little in the future; ``header.stamp`` is ``run_s``
        earlier (the run-up's start, see :func:`run_up`).
    stop_s, run_s : float [s]
        Length of the stop after the trial (``hardware.stop_time``) and of the run-up
        before it (``hardware.run_up``).
    effort : (N, n) ndarray [N·m] or None
        Feedforward on the grid (tau_ID), for a JTC with an effort interface.
    """
    kn = exp.knots
    dq = np.asarray(correction, dtype=np.float64)
    rate = 1e9 / exp.period_ns
    ddq = np.gradient(dq, axis=0) * rate
    dddq = np.gradient(ddq, axis=0) * rate
    q = kn.q + _on_knots(dq, exp.period_ns, kn.t_ns)
    qd = kn.qd + _on_knots(ddq, exp.period_ns, kn.t_ns)
    qdd = kn.qdd + _on_knots(dddq, exp.period_ns, kn.t_ns)
    knot_ns = int(kn.t_ns[1] - kn.t_ns[0])
    tail = _stop_tail(q[-1], qd[-1], qdd[-1], stop_s, knot_ns, exp.model.lower,
                      exp.model.upper)
    run = run_up(exp, q[0], qd[0], qdd[0], run_s)
    run_ns = round(run_s * 1e9)
    t_ns = np.concatenate([run.t_ns, run_ns + kn.t_ns, run_ns + kn.t_ns[-1] + tail.t_ns])
    eff = None
    if effort is not None:
        e = _on_knots(np.asarray(effort, dtype=np.float64), exp.period_ns, kn.t_ns)
        s = QuinticMove(np.zeros(exp.n), np.ones(exp.n), run_s).evaluate(run.t_ns * 1e-9)[0]
        grav = np.array([exp.model.gravity(qi) for qi in run.q])
        # At rest after the trial: gravity only.
        rest = np.array([exp.model.gravity(qi) for qi in tail.q])
        eff = np.vstack([(1.0 - s) * grav + s * e[0], e, rest])
    return Points(start_ns - run_ns, t_ns, np.vstack([run.q, q, tail.q]),
                  np.vstack([run.qd, qd, tail.qd]), np.vstack([run.qdd, qdd, tail.qdd]), eff,
                  "trial")


def homing_points(exp: Experiment, q_now: FloatArray, target: FloatArray, home_s: float,
                  start_ns: int, effort: FloatArray | None = None) -> Points:
    """A rest-to-rest quintic from ``q_now`` to ``target`` over ``home_s``, knots at the
    reference rate; ``effort`` (n,) [N·m] blends in along the move (the trial's first
    feedforward sample, as effort-mode homing does)."""
    move = QuinticMove(q_now, target, home_s)
    knot_ns = int(exp.knots.t_ns[1] - exp.knots.t_ns[0])
    kn = Knots.sample(move, round(home_s * 1e9), knot_ns)
    eff = None
    if effort is not None:
        n = len(target)
        s = QuinticMove(np.zeros(n), np.ones(n), home_s).evaluate(kn.t_ns * 1e-9)[0]
        grav = np.array([exp.model.gravity(qi) for qi in kn.q])
        eff = (1.0 - s) * grav + s * np.asarray(effort, dtype=np.float64)
    return Points(start_ns, kn.t_ns, kn.q, kn.qd, kn.qdd, eff, "homing")


def hold_points(q: FloatArray, n_effort: FloatArray | None = None) -> Points:
    """Hold ``q`` (n,) [rad] now: what the JTC itself sends on a cancel (stamp 0, one point
    at time 0, positions only; effort = gravity when the controller takes effort)."""
    qq = np.asarray(q, dtype=np.float64)[None, :]
    eff = None if n_effort is None else np.asarray(n_effort, dtype=np.float64)[None, :]
    return Points(0, np.zeros(1, dtype=np.int64), qq, None, None, eff, "hold")


def check_interfaces(cfg: Config) -> bool:
    """Whether the JTC takes effort too; raises IlcConfigError on a bad interface list."""
    ci = list(cfg.hardware.command_interfaces)
    if "position" not in ci or not set(ci) <= {"position", "effort"}:
        raise IlcConfigError("hardware.command_interfaces", ci,
                             "expected [position] or [position, effort]")
    topic = cfg.hardware.trajectory_topic
    if not topic.startswith("/") or " " in topic:
        raise IlcConfigError("hardware.trajectory_topic", topic, "expected an absolute name")
    return "effort" in ci


class ReferenceLearner:
    """Position-only JTC: memory dq (N, n) [rad]; :class:`ReferenceLaw` learns it.

    The law's L and lead are designed after trial 0 (fixed or identified, see
    :func:`~ilc_ros.core.laws.reference_ilc.design_reference_law`); its design check is kept in
    :attr:`design` for the run summary.
    """

    unit = "rad"

    def __init__(self, exp: Experiment) -> None:
        self.exp = exp
        lc, sc = exp.cfg.learning, exp.cfg.safety
        self.qfilter = QFilter(lc.q_cutoff, exp.rate, lc.q_order)
        margin = sc.limit_margin
        self.bounds = (exp.model.lower + margin, exp.model.upper - margin)
        self.law: ReferenceLaw | None = None
        self.design: dict[str, Any] = {}

    def points(self, memory: FloatArray, start_ns: int) -> Points:
        """The trial's trajectory for ``memory`` (dq)."""
        hw = self.exp.cfg.hardware
        return trial_points(self.exp, memory, start_ns, hw.stop_time, hw.run_up)

    def target(self, memory: FloatArray) -> FloatArray:
        """Where homing goes: the start of the run-up into q_ref(0) = q_d(0) + dq(0), so
        that no step starts the trial."""
        return np.asarray(self.points(memory, 0).q[0])

    def home_effort(self, memory: FloatArray) -> FloatArray | None:
        """No effort interface: None."""
        return None

    def update(self, memory: FloatArray, trial: int, q: FloatArray,
               v: FloatArray) -> FloatArray:
        """The next dq from the measured q, v on the grid (N, n) (NaN where missing)."""
        exp, lc = self.exp, self.exp.cfg.learning
        if self.law is None:
            model = identify_servo(exp.ref.q + memory, q, exp.period)
            self.law, rho = design_reference_law(
                exp.ref.q, exp.period, lc.gamma, lc.reference_lead,
                lc.reference_design, self.qfilter, lc.reference_limit,
                *self.bounds, model)
            self.design = {"trial": trial, "design": lc.reference_design,
                           "gain": self.law.gain.tolist(),
                           "lead_s": (self.law.lead * exp.period).tolist(),
                           # the servo's dead time, the stack's read-update-write cycle in it
                           "delay_s": (model.delay * exp.period).tolist(),
                           "rho": None if rho is None else rho.tolist(),
                           "model": model.as_dict()}
        return self.law.update(memory, exp.ref.q - q)


class EffortLearner(ReferenceLearner):
    """Position-and-effort JTC: the points carry ``q_d + dq`` and, as effort, tau_ID.

    The inverse-dynamics feedforward takes out most of what the servo loop would correct;
    what it leaves (model error, the servo's lag and the controller manager's
    read-update-write cycle) is learned as the reference correction dq [rad], with the law
    designed, like :class:`ReferenceLearner`'s, on the servo model fitted to trial 0 (its
    dead time includes the cycle; the lead compensates it; rho < 1 is checked). Learning a
    torque from the PD torque of the error instead, through a servo whose PID answers the
    same error, converged at 1.4-1.7x in five trials on the stand-in with that cycle.
    """

    def points(self, memory: FloatArray, start_ns: int) -> Points:
        """``q_d + dq`` with effort tau_ID."""
        hw = self.exp.cfg.hardware
        return trial_points(self.exp, memory, start_ns, hw.stop_time, hw.run_up,
                            self.exp.tau_id)

    def home_effort(self, memory: FloatArray) -> FloatArray | None:
        """The run-up's first effort (gravity at its start), blended in."""
        eff = self.points(memory, 0).effort
        assert eff is not None
        return np.asarray(eff[0])

    def update(self, memory: FloatArray, trial: int, q: FloatArray,
               v: FloatArray) -> FloatArray:
        """The next dq (N, n) [rad] from the measured q, v (NaN where missing)."""
        out = super().update(memory, trial, q, v)
        self.design.setdefault("effort", "tau_ID")
        return out


def make_learner(exp: Experiment) -> ReferenceLearner | EffortLearner:
    """The learner ``hardware.command_interfaces`` calls for."""
    return EffortLearner(exp) if check_interfaces(exp.cfg) else ReferenceLearner(exp)
