"""Hard stops for the stand-in arm: the core's plant with joint stops as inelastic contacts.

:class:`StoppedPlant` is the plant of :mod:`ilc_ros.testing.standin_hardware` (its
``--hard-stops``): stops ``STOP_MARGIN`` beyond an OpenManipulator-X URDF's joint limits,
what the arm went through at them per period in a :class:`StepReport`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from ilc_ros.core.config.schema import validate_config
from ilc_ros.core.sim.experiment import build_model, build_plant
from ilc_ros.core.sim.plant import Plant

JOINTS = ["joint1", "joint2", "joint3", "joint4"]

#: The OpenManipulator-X's joint limits [rad], as its URDF gives them.
URDF_LOWER = np.array([-math.pi, -1.5, -1.5, -1.7])
URDF_UPPER = np.array([math.pi, 1.5, 1.4, 1.97])
#: The hard stops sit this far beyond the URDF's limits [rad]: the URDF's limits are the
#: software ones, the metal is a little further, and a safety envelope that works stops
#: the arm at the URDF's limit before it touches.
STOP_MARGIN = 0.05
STOP_LOWER = URDF_LOWER - STOP_MARGIN
STOP_UPPER = URDF_UPPER + STOP_MARGIN
#: A joint closer than this to a stop [rad] at a period's start is integrated in chunks
#: with the contact; farther, the period is one plain plant step, bit for bit the arm
#: without stops (reaching a stop from 0.05 rad away within 5 ms needs 10 rad/s, twice
#: the XM430's no-load speed; a period that did is clamped at its end, see StoppedPlant).
GUARD = 0.05
CHUNK = 1e-3  # s: the contact's integration chunk near a stop (see StoppedPlant)
ON_STOP = 1e-4  # rad: a joint this close to its stop and
ON_STOP_SPEED = 0.01  # rad/s this slow rests on it (StoppedPlant._side)


@dataclass
class StepReport:
    """What one period of the plant did at the stops."""

    #: (time [s], joint index, speed into the stop [rad/s], -1 lower stop / +1 upper) of
    #: each joint reaching a stop
    impacts: list[tuple[float, int, float, int]] = field(default_factory=list)
    contact_time: float = 0.0  # s of the period with any joint on a stop
    peak: np.ndarray = field(default_factory=lambda: np.zeros(4))  # max |v| [rad/s]


class StoppedPlant:
    """The core's plant, optionally with hard stops at ``stops = (lower, upper)`` [rad].

    A stop is a stiff, fully damped (inelastic) contact: after an integration substep
    that took a joint past its stop, the joint is put on the stop and its velocity into
    the stop is zeroed; the velocity it had then is the impact speed. While a joint rests
    on its stop and is pushed into it, the stop's reaction torque (what holds that joint's
    acceleration at 0, from M(q)) is added to its effort, so the rest of the arm moves as
    it does beside a locked joint, not beside one falling into the stop and put back; a
    reaction the plant's effort limit clips leaves a little excursion, clamped as above.
    q never passes a stop.

    Far from the stops a period is one step of the plain plant. Near one it is integrated
    in chunks of about ``CHUNK`` s by copies of the same arm with the same substep length
    (so the same numbers until a contact); a chunk in which a free joint passed a stop is
    done again one substep at a time, so an impact is found within one substep (0.25 ms
    at 200 Hz) and its speed is overstated by at most that substep's acceleration. The
    chunks keep an arm lying on its stops at 200 Hz to about a tenth of a core, where
    substep by substep took a quarter.
    """

    def __init__(self, plant: dict[str, Any], period: float,
                 stops: tuple[np.ndarray, np.ndarray] | None) -> None:
        cfg = validate_config({"plant": plant})
        model = build_model(cfg)
        self.period = period
        self.plant = build_plant(cfg, model, period)
        self.stops = stops
        if stops is None:
            return  # the plain plant: what the stand-in always was
        n = self.plant.substeps
        h = period / n
        # the largest divisor of the substeps that keeps a chunk within CHUNK
        k = max(d for d in range(1, n + 1) if n % d == 0 and (d == 1 or d * h <= CHUNK))
        self.n_chunks = n // k
        if self.plant.disturbance.active:
            # the copies would draw the disturbance per chunk, not per period
            raise ValueError("hard stops need a plant without disturbances")

        def copy(substeps: int) -> Plant:
            c = validate_config({"plant": dict(plant, substeps=substeps)})
            return build_plant(c, model, substeps * h)

        self.chunk = copy(k)
        self.single = copy(1)
        pm = self.plant.model
        if list(pm.model.names)[1:] == JOINTS:  # Pinocchio's order is ours: skip the checks
            self._aba = lambda q, v, f: pin.aba(pm.model, pm.data, q, v, f)
        else:
            self._aba = pm.aba

    @property
    def q(self) -> np.ndarray:
        """True joint positions [rad]."""
        return self.plant.q

    @property
    def v(self) -> np.ndarray:
        """True joint velocities [rad/s]."""
        return self.plant.v

    def reset(self, q0: Sequence[float]) -> None:
        """At rest at ``q0``."""
        self.plant.reset(np.asarray(q0, dtype=np.float64), np.zeros(4))

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """The sensor's reading."""
        return self.plant.measure()

    @property
    def last_effort(self) -> np.ndarray:
        """The effort applied over the last period (saturated) [N·m]."""
        return self.plant.last_effort

    def contact(self) -> np.ndarray:
        """Per joint: -1 resting on its lower stop, +1 on its upper, 0 free."""
        if self.stops is None:
            return np.zeros(4, dtype=int)
        return self._side(self.q, self.v).astype(int)

    def _side(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Per joint: -1.0 resting on its lower stop, +1.0 on its upper, 0.0 free.

        Resting: within ``ON_STOP`` of it and slower than ``ON_STOP_SPEED``. A held
        joint is put back on its stop at each chunk's start (``_hold``); the speed keeps
        a joint that arrives fast and ends a chunk just short of its stop a free one, so
        its impact in the next chunk counts.
        """
        assert self.stops is not None
        lo, hi = self.stops
        # the stops are far apart: at most one of the two holds
        up = (hi - q <= ON_STOP).astype(np.float64) - (q - lo <= ON_STOP)
        return up * (np.abs(v) < ON_STOP_SPEED)

    def step(self, tau: np.ndarray, t0: float) -> StepReport:
        """One period of ``tau`` starting at time ``t0`` [s]; what happened at the stops."""
        p = self.plant
        rep = StepReport()
        if self.stops is None:
            p.step(tau)
            rep.peak = np.abs(p.v)
            return rep
        lo, hi = self.stops
        if np.all(p.q - lo > GUARD) and np.all(hi - p.q > GUARD):
            p.step(tau)
            rep.peak = np.abs(p.v)
            # only a joint over 10 rad/s gets here: clamped at the period's end
            self._clamp(p.q, p.v, np.zeros(4, dtype=bool), t0 + self.period, rep)
            return rep
        c, s = self.chunk, self.single
        tau = np.clip(tau, -p.effort_limit, p.effort_limit)
        # Plant.step makes new arrays for q and v: the chunk's start stays as it was
        q, v, t = p.q.copy(), p.v.copy(), t0
        on = self._side(q, v) != 0
        for _ in range(self.n_chunks):
            q, v, lam = self._hold(q, v, tau, on)
            c.q, c.v = q, v
            c.step(tau + lam)
            if np.any(((c.q < lo) | (c.q > hi)) & ~on):  # a free joint hit: find when
                s.q, s.v = q, v
                for i in range(1, c.substeps + 1):
                    s.q, s.v, lam = self._hold(s.q, s.v, tau, on)
                    s.step(tau + lam)
                    on = self._clamp(s.q, s.v, on, t + i * s.period, rep)
                    rep.contact_time += s.period if on.any() else 0.0
                q, v = s.q, s.v
            else:
                q, v = c.q, c.v
                on = self._clamp(q, v, on, t + c.period, rep)
                rep.contact_time += c.period if on.any() else 0.0
            t += c.period
        # the motor's effort: the stops' reaction is not on the bus
        p.q, p.v, p.last_effort = q, v, tau
        p.t += self.period
        return rep

    def _hold(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, on: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The joints ``on`` a stop that ``tau`` (saturated) pushes into it, held there:
        ``(q, v, lam)`` with those joints on the stop at rest (a move of < ``ON_STOP``,
        so a held joint does not creep off it) and the stops' torque [N·m] that keeps
        their acceleration at 0 (a stop only pushes)."""
        lam = np.zeros(4)
        if not on.any():
            return q, v, lam
        side = self._side(q, v)
        f = tau - self.plant.friction(v)
        a = self._aba(q, v, f)
        r = np.flatnonzero(side * a > 0)
        if r.size == 0:
            return q, v, lam
        assert self.stops is not None
        q, v = q.copy(), v.copy()
        q[r] = np.where(side[r] < 0, self.stops[0][r], self.stops[1][r])
        v[r] = 0.0
        # a and f from before this (< ON_STOP, < ON_STOP_SPEED) snap: what is left of the
        # held joints' acceleration is put back by the clamp
        return q, v, self._reaction(q, v, f, a, side, r)

    def _reaction(self, q: np.ndarray, v: np.ndarray, f: np.ndarray, a: np.ndarray,
                  side: np.ndarray, r: np.ndarray) -> np.ndarray:
        """The stops' torque [N·m] on joints ``r`` (on the side ``side``) that keeps their
        acceleration ``a`` under the net torque ``f`` at 0; a joint the stop would have to
        pull is let go."""
        lam = np.zeros(4)
        if r.size == 1:  # the usual case, without the linear algebra's overhead
            j = int(r[0])
            e = np.zeros(4)
            e[j] = 1.0
            lam[j] = -a[j] / (self._aba(q, v, f + e)[j] - a[j])
            if side[j] * lam[j] > 0:  # pulled off the stop after all
                lam[j] = 0.0
            return lam
        # the columns r of M(q)^-1, from ABA (linear in the torque): cheaper than M's inverse
        cols = np.empty((4, r.size))
        for i, j in enumerate(r):
            e = np.zeros(4)
            e[j] = 1.0
            cols[:, i] = self._aba(q, v, f + e) - a
        keep = np.ones(r.size, dtype=bool)
        while keep.any():  # a small active set: drop a joint the stop would have to pull
            rk = r[keep]
            lam_r = -np.linalg.solve(cols[np.ix_(rk, np.flatnonzero(keep))], a[rk])
            pull = side[rk] * lam_r > 0
            if not pull.any():
                lam[rk] = lam_r
                break
            keep[np.flatnonzero(keep)[pull]] = False
        return lam

    def _clamp(self, q: np.ndarray, v: np.ndarray, was_on: np.ndarray, t: float,
               rep: StepReport) -> np.ndarray:
        """Put joints past a stop on it, in place, at time ``t``; which are on one now.

        Also keeps ``rep.peak``: the speed after the clamp, and a free joint's impact
        speed, never a resting joint's push into its stop (it does not move).
        """
        assert self.stops is not None
        lo, hi = self.stops
        below, above = q < lo, q > hi
        past = below | above
        if past.any():
            new = past & ~was_on  # a joint resting on its stop is not hitting it again
            if new.any():
                for j in np.flatnonzero(new):
                    speed = float(abs(v[j]))
                    rep.impacts.append((t, int(j), speed, -1 if below[j] else 1))
                    rep.peak[j] = max(rep.peak[j], speed)
            q[below], q[above] = lo[below], hi[above]
            # past the stop means moving into it (semi-implicit Euler: q moved by h * v)
            v[past] = 0.0
        np.maximum(rep.peak, np.abs(v), out=rep.peak)
        return self._side(q, v) != 0


