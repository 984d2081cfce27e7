"""The iteration manager's hardware phase: homing between trials and scoring at any rate.

Kept apart from the manager node so that it stays a thin state machine; no ROS here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.experiment import Experiment
from ilc_ros.core.homing import QuinticMove, SettleMonitor
from ilc_ros.core.metrics import score
from ilc_ros.core.trajectory import Knots

__all__ = ["HardwarePhase"]


class HardwarePhase:
    """Homing to q_d(0) (assumption A2 on an arm with no reset) and off-grid scoring.

    Parameters
    ----------
    exp : Experiment
        The experiment (reference on the control grid, rate).
    cfg : dict
        Its ``hardware`` section holds the homing times and tolerances.
    """

    def __init__(self, exp: Experiment, cfg: dict[str, Any]) -> None:
        self.exp = exp
        self.hw = cfg["hardware"]
        self.knot_ns = round(1e9 / float(cfg["trial"]["reference_rate"]))
        self.latest: tuple[int, FloatArray, FloatArray] | None = None
        self.homing = False
        self.homed = False
        self.attempts = 0
        self.settle = SettleMonitor(exp.ref.q[0], self.hw["settle_position"],
                                    self.hw["settle_velocity"], self.hw["settle_time"])
        self.samples: list[tuple[int, FloatArray]] = []
        self.n_home = 0
        # Static correction of the hold: after a homing move that did not settle, Kp times
        # its remaining error (gravity and payload the model lacks), so that the next move
        # settles within a few encoder counts; cleared once one settles (the memory's first
        # sample then holds the arm, see homing_feedforward).
        self.kp = np.asarray(cfg["controller"]["kp"], dtype=np.float64)
        self.offset = np.zeros(exp.n)

    def plan_homing(self) -> tuple[Knots, int] | None:
        """Knots and sample count of a move from the latest sample to q_d(0), or None."""
        if self.latest is None:
            return None
        move = QuinticMove(self.latest[1], self.exp.ref.q[0], self.hw["home_time"])
        self.n_home = round((self.hw["home_time"] + self.hw["settle_window"]) * self.exp.rate)
        knots = Knots.sample(move, (self.n_home - 1) * self.exp.period_ns, self.knot_ns)
        self.settle = SettleMonitor(self.exp.ref.q[0], self.hw["settle_position"],
                                    self.hw["settle_velocity"], self.hw["settle_time"])
        self.homing, self.attempts = True, self.attempts + 1
        return knots, self.n_home

    def homing_feedforward(self, tau0: FloatArray) -> FloatArray:
        """The learned feedforward the homing phase plays: (n_home, n) [N·m].

        It blends from 0 to ``tau0`` (the memory's first sample) along the move's own
        quintic profile and holds it while the arm settles. The arm then comes to rest
        under the very law that starts the trial (ID + PD + learned sample 0), not under
        PD plus gravity alone, whose static error from unmodelled payload and friction
        (about 0.04 rad on the stand-in arm, measured) no feedforward in the trial can
        undo: it is the trial's initial condition.
        """
        tau0 = np.asarray(tau0, dtype=np.float64) + self.offset
        blend = QuinticMove(np.zeros_like(tau0), tau0, self.hw["home_time"])
        return blend.evaluate(np.arange(self.n_home) / self.exp.rate)[0]

    def homing_sample(self, t: float, q: FloatArray, v: FloatArray) -> str:
        """``settled``, ``moving`` or ``failed`` (window over) for a sample at trial time t [s]."""
        if t >= self.hw["home_time"] and self.settle.update(t, q, v):
            self.offset = np.zeros_like(self.offset)
            return "settled"
        if t > self.hw["home_time"] + self.hw["settle_window"]:
            err = self.exp.ref.q[0] - q
            if np.all(np.abs(v) <= self.hw["settle_velocity"]) and np.all(np.abs(err) < 0.1):
                self.offset = self.offset + self.kp * err  # at rest: a static error only
            return "failed"
        return "moving"

    def score(self, start_ns: int) -> tuple[FloatArray, FloatArray, int]:
        """RMSE and max error (n,) [rad] of the recorded samples against q_d at their stamps.

        Samples arrive at the arm's rate and stamps, not on the control grid, so q_d is
        linearly interpolated between grid samples at each stamp.
        """
        ref, period = self.exp.ref.q, self.exp.period_ns
        q_des, q_meas = [], []
        for ns, q in self.samples:
            i, rem = divmod(ns - start_ns, period)
            if not 0 <= i < len(ref) or (i == len(ref) - 1 and rem):
                continue
            frac = rem / period
            q_des.append(ref[i] if rem == 0 else ref[i] + frac * (ref[i + 1] - ref[i]))
            q_meas.append(q)
        self.samples = []
        n = self.exp.n
        return score(np.array(q_des).reshape(-1, n), np.array(q_meas).reshape(-1, n))
