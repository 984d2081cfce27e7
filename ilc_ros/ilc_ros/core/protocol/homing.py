"""Homing a real arm between trials: the paper's reset assumption (each trial starts at
q_d(0), at rest) on an arm with no reset service.

A quintic move from where the arm is to the trial's first pose (q_d(0), or where its
run-up starts: ``trial.run_up``), with zero velocity and acceleration at
both ends, then a hold; the manager runs it as a trial the controllers track (PD plus
the ID feedforward, which includes gravity) and checks with :class:`SettleMonitor` that
the arm has settled before the real trial starts. :class:`HardwarePhase` holds the
homing phase's state and scores a real arm's samples, which are not on the control grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ilc_ros.core.checks import FloatArray, as_vector
from ilc_ros.core.config import Config
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.metrics import score
from ilc_ros.core.protocol.limits import HOMING_ATTEMPTS
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.core.trajectory import Knots
from ilc_ros.core.trial import interpolate, locate

__all__ = ["QuinticMove", "SettleMonitor", "HardwarePhase", "START_GUARD", "LATE_STARTS"]

#: A trial whose followers are ready less than this share of ``hardware.start_lead`` before
#: its start stamp is announced again, with twice the lead, at most this many times.
START_GUARD, LATE_STARTS = 0.25, 3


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


class HardwarePhase:
    """Homing to q_d(0) (the reset assumption, on an arm with no reset) and off-grid scoring.

    Parameters
    ----------
    exp : Experiment
        The experiment (reference on the control grid, rate).
    cfg : dict
        Its ``hardware`` section holds the homing times and tolerances.
    """

    def __init__(self, exp: Experiment, cfg: Config) -> None:
        self.exp = exp
        self.hw = cfg.hardware
        self.knot_ns = cfg.knot_ns
        self.latest: tuple[int, FloatArray, FloatArray] | None = None
        self.homing = False
        self.homed = False
        self.attempts = 0
        self.late_starts = 0  # this trial's announcements its followers were late for
        self.settle = SettleMonitor(exp.ref.q[0], self.hw.settle_position,
                                    self.hw.settle_velocity, self.hw.settle_time)
        self.samples: list[tuple[int, FloatArray]] = []
        self.n_home = 0
        # Static correction of the hold: Kp times the error of a homing move that ended at
        # rest outside the tolerance (gravity and payload the model lacks), added to the
        # next moves' hold so that they settle within a few encoder counts. The error is
        # that of the pose q_d(0), the same for every trial: kept for the whole run.
        self.kp = cfg.controller.kp
        self.offset = np.zeros(exp.n)

    def observe(self, ns: int, q: FloatArray, v: FloatArray) -> bool:
        """The arm's latest sample (stamp [ns], q [rad], v [rad/s]); False if not newer."""
        if self.latest is not None and ns <= self.latest[0]:
            return False  # a repeated stamp: nothing new
        self.latest = (ns, q, v)
        return True

    def next_trial(self) -> None:
        """A new trial of the run: it is homed for afresh, with every attempt again."""
        self.homed, self.attempts, self.late_starts = False, 0, 0

    def next_start_ns(self) -> int:
        """Stamp [ns] of the phase announced next: the latest sample's plus ``start_lead``,
        doubled per late announcement of this trial."""
        assert self.latest is not None  # a phase is planned from a sample
        return int(self.latest[0] + round(self.hw.start_lead * 1e9) * 2 ** self.late_starts)

    def late(self, k: int, start_ns: int) -> str | None:
        """Everyone is ready for phase k stamped ``start_ns`` [ns]: None to start it, or why
        it is too late (counted; it is then announced again), for a trial, not a homing move.

        The start must reach the mixer before that sample: a trial started late runs from
        the arm at rest while q_d has moved on (eq. 33 on the stand-in arm, 0.2 s late:
        198 mrad RMS in its first 0.25 s, a disturbed trial the monitor rolled back).
        """
        if self.latest is None or self.homing:  # (no sample: not on hardware)
            return None
        lead, short = round(self.hw.start_lead * 1e9), start_ns - self.latest[0]
        if short >= START_GUARD * lead:
            return None
        self.late_starts += 1
        return (f"trial {k}: the controllers were ready {1e-6 * short:.0f} ms before its "
                f"start, at least {1e-6 * START_GUARD * lead:.0f} ms needed")

    def gave_up(self, k: int) -> str | None:
        """Why trial k cannot go on (three homing moves, or too many late readies), or None."""
        if not self.homed and self.attempts >= HOMING_ATTEMPTS:
            return (f"trial {k}: the arm did not settle at the trial's first pose in "
                    f"{HOMING_ATTEMPTS} moves")
        if self.late_starts > LATE_STARTS:
            return (f"trial {k}: the controllers were ready too late for its start "
                    f"{LATE_STARTS + 1} times: raise hardware.start_lead")
        return None

    def begin_trial(self) -> None:
        """The arm is homed: the phase now prepared is the trial itself."""
        self.homing = False

    def end_homing(self, settled: bool) -> None:
        """The homing move is over; ``settled``: the arm rests at q_d(0)."""
        self.homed = settled

    def record(self, ns: int, q: FloatArray) -> None:
        """A trial's sample: stamp [ns] and q (n,) [rad], scored by :meth:`score`."""
        self.samples.append((ns, q))

    def plan_homing(self) -> tuple[Knots, int] | None:
        """Knots and sample count of a move from the latest sample to q_d(0), or None."""
        if self.latest is None:
            return None
        move = QuinticMove(self.latest[1], self.exp.ref.q[0], self.hw.home_time)
        self.n_home = round((self.hw.home_time + self.hw.settle_window) * self.exp.rate)
        knots = Knots.sample(move, (self.n_home - 1) * self.exp.period_ns, self.knot_ns)
        self.settle = SettleMonitor(self.exp.ref.q[0], self.hw.settle_position,
                                    self.hw.settle_velocity, self.hw.settle_time)
        self.homing, self.attempts = True, self.attempts + 1
        return knots, self.n_home

    def homing_feedforward(self) -> FloatArray:
        """The learned feedforward the homing phase plays: (n_home, n) [N·m].

        It blends from 0 to the static correction along the move's own quintic profile
        and holds it while the arm settles: the arm comes to rest at q_d(0) under ID, PD
        and the correction. Not the memory's first sample: that is the start of the
        learned trial, not a holding torque (eq. 33 starts at speed, so after trial 0 it
        holds the push that accelerates the arm from rest; held still it left the
        stand-in arms 40-45 mrad off q_d(0), and hunting by a velocity count, so no
        homing move settled within a few counts and none corrected the error).
        """
        blend = QuinticMove(np.zeros_like(self.offset), self.offset, self.hw.home_time)
        return blend.evaluate(np.arange(self.n_home) / self.exp.rate)[0]

    def homing_sample(self, t: float, q: FloatArray, v: FloatArray) -> str:
        """``settled``, ``moving`` or ``failed`` (window over) for a sample at trial time t [s]."""
        if t >= self.hw.home_time and self.settle.update(t, q, v):
            return "settled"
        if t > self.hw.home_time + self.hw.settle_window:
            err = self.exp.ref.q[0] - q
            if np.all(np.abs(v) <= self.hw.settle_velocity) and np.all(np.abs(err) < 0.1):
                self.offset = self.offset + self.kp * err  # at rest: a static error only
            return "failed"
        return "moving"

    def score(self, start_ns: int) -> tuple[FloatArray, FloatArray, int]:
        """RMSE and max error (n,) [rad] of the recorded samples against q_d at their stamps.

        Samples arrive at the arm's rate and stamps, not on the control grid, so q_d is
        linearly interpolated between grid samples at each stamp. Those of the run-up
        (``trial.run_up``) are left out, as :func:`~ilc_ros.core.metrics.score` does.
        """
        ref, period = self.exp.ref.q, self.exp.period_ns
        q_des, q_meas, first = [], [], 0
        for ns, q in self.samples:
            loc = locate(ns, start_ns, period, len(ref))
            if loc is None:
                continue
            q_des.append(interpolate(ref, *loc))
            q_meas.append(q)
            first += loc[0] < self.exp.scored_from
        self.samples = []
        n = self.exp.n
        return score(np.array(q_des).reshape(-1, n), np.array(q_meas).reshape(-1, n), first)
