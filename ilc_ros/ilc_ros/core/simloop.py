"""The simulated arm's trial loops: when a sample is due, when the plant integrates.

lockstep (:class:`LockstepLoop`)
    Sample ``i`` is published, then the plant integrates one period only once the
    command for sample ``i`` has arrived (the mixer sends exactly one per sample); no
    command within the step timeout is fatal. A lost first sample is sent again.
realtime (:class:`RealtimeLoop`)
    A wall-clock loop: each deadline publishes the next sample, the last period
    integrated under the latest command (:class:`~ilc_ros.core.timing.HoldStepper`). A
    deadline late by whole periods integrates the periods it missed under the held
    command and publishes only the current sample.

Times are passed in: ``now`` [s] on a monotonic clock, ``due``/``wall`` [s] on
``time.perf_counter``'s.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ilc_ros.core.checks import FloatArray, as_vector
from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.plant import Plant
from ilc_ros.core.timing import HoldStepper

__all__ = ["LockstepLoop", "RealtimeLoop", "check_command"]

#: The first sample is sent again after this long [s] without a command, this many times.
FIRST_WAIT, FIRST_RESENDS = 1.0, 5


def check_command(values: tuple[float, ...], limit: FloatArray) -> FloatArray:
    """A command (n,) [N·m] the actuator may be given: finite, one value per joint, and
    within 10x the effort limit (no mixer sends more); the actuator model saturates it.

    Raises
    ------
    IlcShapeError, IlcValueError
    """
    tau = as_vector(values, limit.shape[0], "command")
    if np.any(np.abs(tau) > 10.0 * limit):
        raise IlcValueError(f"command {tau} N·m beyond 10x the effort limit")
    return tau


class LockstepLoop:
    """One lockstep trial of ``plant`` on the grid ``start_ns + i * period_ns``.

    Parameters
    ----------
    plant : Plant
        Reset for the trial already.
    start_ns, period_ns : int [ns]
    n_samples : int
    step_timeout : float [s]
        Longest wait for a sample's command.
    """

    def __init__(self, plant: Plant, start_ns: int, period_ns: int, n_samples: int,
                 step_timeout: float) -> None:
        self.plant, self.start_ns, self.period_ns = plant, start_ns, period_ns
        self.n_samples, self.step_timeout = n_samples, step_timeout
        self.i = -1  #: the sample published last
        self.waiting_since: float | None = None
        self.resent = 0
        self.true_q = np.full((n_samples, plant.n), np.nan)  #: (N, n) [rad], NaN: not run

    def publish(self, i: int, now: float) -> int:
        """Sample ``i`` goes out at ``now`` [s]: its true position is recorded; its stamp [ns]."""
        self.i = i
        self.true_q[i] = self.plant.q
        self.waiting_since = now
        return self.start_ns + i * self.period_ns

    def command(self, tau: FloatArray) -> int | None:
        """The command for the pending sample: one period under it. The next sample to
        publish, or None (no sample was pending, or the trial is over: see :attr:`done`).

        Raises
        ------
        IlcError
            The plant failed (non-finite state).
        """
        if self.waiting_since is None:
            return None  # a command for no pending sample (e.g. between trials)
        self.waiting_since = None
        self.plant.step(tau)
        return self.i + 1 if self.i + 1 < self.n_samples else None

    @property
    def done(self) -> bool:
        """The last sample's command is in."""
        return self.waiting_since is None and self.i == self.n_samples - 1

    def check(self, now: float) -> Literal["resend", "timeout"] | None:
        """At ``now`` [s]: send the first sample again, give up, or wait on."""
        since = self.waiting_since
        if since is None:
            return None
        if self.i == 0 and now - since > FIRST_WAIT and self.resent < FIRST_RESENDS:
            # The first sample can be lost while endpoints still match (slow discovery on
            # a loaded machine): the very same message goes again; nothing else changes.
            self.resent += 1
            self.waiting_since = now
            return "resend"
        return "timeout" if now - since > self.step_timeout else None


class RealtimeLoop:
    """One real-time trial: the deadlines of its samples and what each one publishes.

    Parameters
    ----------
    plant : Plant
        Reset for the trial already.
    start_ns, period_ns : int [ns]
    n_samples : int
    first_due : float [s]
        Deadline of sample 0 (perf_counter time of ``start_ns``).
    """

    def __init__(self, plant: Plant, start_ns: int, period_ns: int, n_samples: int,
                 first_due: float) -> None:
        self.stepper = HoldStepper(plant, start_ns, period_ns, n_samples)
        self.period = period_ns * 1e-9
        self.deadline: float | None = first_due  #: the next sample's [s]; None: over
        self.i = -1  #: the sample published last

    @property
    def true_q(self) -> FloatArray:
        """(N, n) [rad]: the true positions, filled by the stepper."""
        return self.stepper.true_q

    def due(self, wall: float) -> int | None:
        """The deadline has come (``wall`` [s]): the sample to publish, or None (over).

        Raises
        ------
        IlcError
            The plant failed.
        """
        due = self.deadline
        if due is None:
            return None
        if self.i < 0:
            self.deadline, self.i = due + self.period, 0
            return 0
        # Late by whole periods: the arm moved on under the held command meanwhile, and
        # those samples were never read, as on a hardware loop that overran. Publishing
        # them all back to back had the controllers answer samples already obsolete,
        # which kept them late for another 0.4x the stall.
        nxt = self.stepper.tick(wall - due)
        if nxt is None:
            self.deadline = None
            return None
        self.deadline = due + (nxt[1] + 1) * self.period
        self.i = nxt[0]
        return nxt[0]
