"""The simulated arm's trial loops: when a sample is due, when the plant integrates.

lockstep (:class:`LockstepLoop`)
    Sample ``i`` is published, then the plant integrates one period only once the
    command for sample ``i`` has arrived (the mixer sends exactly one per sample); no
    command within the step timeout is fatal. A lost first sample is sent again.
realtime (:class:`RealtimeLoop`)
    A wall-clock loop: each deadline publishes the next sample, the last period
    integrated under the latest command (:class:`~ilc_ros.core.sim.timing.HoldStepper`). A
    deadline late by whole periods integrates the periods it missed under the held
    command and publishes only the current sample.

Times are passed in: ``now`` [s] on a monotonic clock, ``due``/``wall`` [s] on
``time.perf_counter``'s. :class:`SimSession` holds the trial protocol around them (reset
at q_d(0), start, steps, end) for the plant node, which only converts and publishes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from ilc_ros.core.checks import FloatArray, as_vector
from ilc_ros.core.config import Config
from ilc_ros.core.errors import IlcError, IlcTimeoutError, IlcValueError
from ilc_ros.core.sim.experiment import build_model, build_plant
from ilc_ros.core.sim.plant import Plant
from ilc_ros.core.sim.timing import HoldStepper
from ilc_ros.core.trial import Handshake, unmatched

__all__ = ["DONE", "LockstepLoop", "RealtimeLoop", "SimSession", "Step", "check_command"]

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


#: What a step of :class:`SimSession` asks of its node: publish this sample (int), end the
#: trial (:data:`DONE`), or nothing (None).
DONE: Literal["done"] = "done"
Step = int | Literal["done"] | None


class SimSession:
    """The simulated arm's trials: the prepare/reset handshake, start, steps and end.

    The node converts and publishes; what each input means is decided here. Times are
    passed in (see the module notes); every stamp is ``start_ns + i * period_ns``.

    Parameters
    ----------
    plant : Plant
    period_ns : int [ns]
        The grid period of ``trial.rate``.
    lockstep : bool
        Lockstep (:class:`LockstepLoop`) or real time (:class:`RealtimeLoop`).
    step_timeout : float [s]
        Lockstep's longest wait for a sample's command.
    """

    def __init__(self, plant: Plant, period_ns: int, lockstep: bool,
                 step_timeout: float) -> None:
        self.plant, self.period_ns, self.lockstep = plant, period_ns, lockstep
        self.step_timeout = step_timeout
        self.handshake = Handshake()  # the prepared trial and its reference
        self.trial = self.started = -1  #: the trial reset last, and started last
        self.loop: LockstepLoop | RealtimeLoop | None = None
        #: (n,) [N·m]: the actuators' limits, which :func:`check_command` checks against
        self.effort_limit = np.full(plant.n, np.inf)
        #: the host's CPU quota counters for a real-time trial's figures
        #: (:attr:`ilc_ros.core.sim.timing.TickStats.throttling`)
        self.throttling: Callable[[], tuple[int, int]] | None = None

    @classmethod
    def from_config(cls, cfg: Config, lockstep: bool,
                    throttling: Callable[[], tuple[int, int]] | None = None) -> SimSession:
        """The arm of ``plant.*`` at ``trial.rate``, ``robot.effort_limit`` and
        ``graph.step_timeout`` of a validated config (relative paths from
        ``cfg.config_dir``), with the host's ``throttling`` counters (see
        :attr:`throttling`)."""
        period_ns = cfg.period_ns
        plant = build_plant(cfg, build_model(cfg), cfg.period)
        sim = cls(plant, period_ns, lockstep, cfg.graph.step_timeout)
        sim.effort_limit = cfg.robot.effort_limit
        sim.throttling = throttling
        return sim

    @property
    def sample(self) -> int:
        """The sample published last (-1 with no trial running)."""
        return self.loop.i if self.loop is not None else -1

    def reset(self, readers: int = 3, writers: int = 1) -> str | None:
        """The reset service: the plant at the prepared trial's q_d(0), q̇_d(0) (its start).

        Parameters
        ----------
        readers, writers : int
            The readers ``/joint_states`` has matched (PD, ID and ILC are needed; the
            recorder and the real-time mixer may add to them) and the writers the
            commands' subscription has (the mixer): no trial starts before its first
            sample and command can get through (:func:`~ilc_ros.core.trial.unmatched`).

        Returns
        -------
        str or None
            Why it cannot be reset (links not connected, no reference for the prepared
            trial yet, or a bad one); None when it was.
        """
        if missing := unmatched([("/joint_states readers", readers, 3),
                                 ("command writers", writers, 1)]):
            return f"waiting for {', '.join(missing)}"
        try:
            found = self.handshake.candidate()
        except IlcError as exc:
            return f"bad reference: {exc}"
        if found is None:
            return "no reference for the prepared trial yet"
        self.trial, tr = found[0].trial, found[1]
        self.handshake.confirm(tr)
        self.plant.reset(tr.ref.q[0], tr.ref.qd[0], self.trial)
        self.loop = None
        return None

    def start(self, trial: int, wall_ns: int, now: float) -> bool:
        """The manager's ``start`` of ``trial`` at ``wall_ns`` [ns] (wall clock), ``now``
        [s]: whether the trial starts (it is the one reset last, not started yet, and its
        reference is in). A repeated start (a lost-event resend) is ignored."""
        tr = self.handshake.trial
        if trial != self.trial or trial == self.started or tr is None:
            return False
        self.started = self.trial
        if self.lockstep:
            self.loop = LockstepLoop(self.plant, tr.start_ns, tr.period_ns, tr.n_samples,
                                     self.step_timeout)
        else:
            lead = (tr.start_ns - wall_ns) * 1e-9
            self.loop = RealtimeLoop(self.plant, tr.start_ns, tr.period_ns, tr.n_samples,
                                     now + max(lead, 0.0))
            self.loop.stepper.stats.throttling = self.throttling
        return True

    def stamp(self, i: int) -> int:
        """Stamp [ns] of sample ``i`` of the trial reset last (0 before any)."""
        tr = self.handshake.trial
        return tr.start_ns + i * self.period_ns if tr is not None else 0

    def published(self, i: int, now: float) -> None:
        """Sample ``i`` went out at ``now`` [s]."""
        loop = self.loop
        if isinstance(loop, RealtimeLoop):
            loop.stepper.sampled(i, now)
        elif isinstance(loop, LockstepLoop):
            loop.publish(i, now)

    def command(self, tau: FloatArray) -> Step:
        """A checked command (:func:`check_command`). Raises IlcError: the plant failed."""
        loop = self.loop
        if isinstance(loop, RealtimeLoop):
            loop.stepper.command(tau)
        elif isinstance(loop, LockstepLoop) and loop.waiting_since is not None:
            nxt = loop.command(tau)
            if nxt is not None:
                return nxt
            if loop.done:
                return DONE
        return None

    def answer(self, ns: int, now: float) -> None:
        """Real time: sample ``ns`` [ns]'s command was confirmed at ``now`` [s] (raises
        IlcError: the plant failed)."""
        if isinstance(loop := self.loop, RealtimeLoop):
            loop.stepper.answer(ns, now)

    @property
    def deadline(self) -> float | None:
        """Real time: when [s] the next sample is due; None otherwise."""
        return self.loop.deadline if isinstance(self.loop, RealtimeLoop) else None

    def due(self, now: float) -> Step:
        """Real time: the deadline came at ``now`` [s]. Raises IlcError: the plant failed."""
        if not isinstance(loop := self.loop, RealtimeLoop):
            return None
        i = loop.due(now)
        return DONE if i is None else i

    def check(self, now: float) -> bool:
        """Lockstep at ``now`` [s]: whether to send the first sample again (True).

        Raises
        ------
        IlcTimeoutError
            No command for the pending sample within the step timeout.
        """
        if not isinstance(loop := self.loop, LockstepLoop):
            return False
        verdict = loop.check(now)
        if verdict == "timeout":
            i, t = loop.i, loop.step_timeout
            raise IlcTimeoutError(
                f"no command for trial {self.trial} sample {i} (t = "
                f"{i * self.period_ns * 1e-9:.3f} s) within graph.step_timeout = {t:g} s")
        return verdict == "resend"

    def fail(self) -> None:
        """The plant failed: the trial is dropped, nothing is reported for it."""
        self.loop = None

    def end(self) -> tuple[FloatArray, dict[str, object]] | None:
        """The trial ends (done or aborted): its true positions (N, n) [rad] (NaN where not
        run) and, in real time, its timing report; None when none had begun."""
        loop = self.loop
        if loop is None or loop.i < 0:
            return None
        self.loop = None
        stats = loop.stepper.stats.report() if isinstance(loop, RealtimeLoop) else {}
        return loop.true_q, stats
