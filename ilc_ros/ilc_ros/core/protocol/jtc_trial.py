"""The trial protocol for an arm behind a JointTrajectoryController (no ROS here).

Per trial k: home the arm with a trajectory to the trial's first reference point and wait
until ``/joint_states`` shows it settled; announce ``prepare`` (the recorder opens the
bag and answers ``ready``); send the trial as one trajectory stamped a little in the
future and announce ``start``; take the samples as they come, checking each against the
safety envelope; after the last one, score the trial on the grid, let the monitor judge
it and the learner compute the next memory. Nothing runs per sample but bookkeeping:
the servo loop is the controller manager's.

Safety as in effort mode: a sample outside the envelope, or ``/joint_states`` silent for
longer than ``safety.watchdog_timeout``, sends a hold (the current position, now) at
once and aborts the trial; its memory plays again.

:class:`TrajectoryTrials` is driven by three calls (a sample, a timer tick, an answer
from the recorder) and returns what to do as typed actions, which the node turns into
messages: the sequencer's :class:`~ilc_ros.core.protocol.actions.Send` (a trial event),
:class:`~ilc_ros.core.protocol.actions.Log`,
:class:`~ilc_ros.core.protocol.actions.PublishPhase` and
:class:`~ilc_ros.core.protocol.actions.Finish`, and this protocol's own
:class:`SendPoints`, :class:`BuildTrial`, :class:`SendTrial` and :class:`TrialDone`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.laws.learning import MemoryBook
from ilc_ros.core.laws.reference_ilc import resample
from ilc_ros.core.metrics import score
from ilc_ros.core.protocol.actions import (
    BuildTrial,
    Finish,
    JtcAction,
    Log,
    PublishPhase,
    Send,
    SendPoints,
    SendTrial,
    TrialDone,
    TrialResult,
)
from ilc_ros.core.protocol.events import End, Prepare, Start
from ilc_ros.core.protocol.homing import SettleMonitor
from ilc_ros.core.protocol.jtc_plan import (
    EffortLearner,
    ReferenceLearner,
    hold_points,
    homing_points,
)
from ilc_ros.core.protocol.limits import HOMING_ATTEMPTS, RECORD_TIMEOUT, RESEND
from ilc_ros.core.sim.experiment import Experiment

__all__ = ["TrajectoryTrials"]

CLOCK_AGREE = 5.0  # s: the arm's stamps and the wall clock are one clock (see arm_now)




class TrajectoryTrials:
    """Trials 0..``iterations`` through a trajectory controller.

    Parameters
    ----------
    exp : Experiment
    learner : ReferenceLearner or EffortLearner
    book : MemoryBook
        Its memory is the first trial's (dq [rad], with either learner).
    iterations : int
    first : int
        The first trial's index.
    wait_recorder : bool
        Wait for the recorder's ``ready`` before a trial and ``recorded`` after it.
    clock : callable or None
        The wall clock now [ns] (what a controller manager on this host, or a synced one,
        stamps with); see :meth:`arm_now`. None: the stamps alone.
    """

    def __init__(self, exp: Experiment, learner: ReferenceLearner | EffortLearner,
                 book: MemoryBook, iterations: int, first: int = 0,
                 wait_recorder: bool = False, clock: Callable[[], int] | None = None) -> None:
        self.exp, self.learner, self.book = exp, learner, book
        self.clock = clock
        self.hw, self.cfg = exp.cfg.hardware, exp.cfg
        self.iterations, self.k, self.wait_recorder = iterations, first, wait_recorder
        self.envelope = exp.make_envelope()
        self.watchdog = exp.cfg.safety.watchdog_timeout
        self.phase = "wait"
        self.since = self.last_recv = self.last_send = self.checked = 0.0
        self.latest: tuple[int, FloatArray, FloatArray] | None = None
        self.start_ns = self.rest_ns = 0  # rest_ns: the trial's trajectory is over [ns]
        self.attempts = 0
        self.settle: SettleMonitor | None = None
        self.samples: list[tuple[int, FloatArray, FloatArray]] = []
        self.abort_reason: str | None = None
        self.end_ns = (exp.n_samples - 1) * exp.period_ns

    # -- inputs -----------------------------------------------------------------------------
    def on_sample(self, now: float, ns: int, q: FloatArray,
                  v: FloatArray | None) -> list[JtcAction]:
        """An admitted ``/joint_states`` sample: stamp [ns], q [rad], v [rad/s] (None: the
        arm reports none; differentiated from the last sample); ``now`` [s] is the
        receiver's monotonic clock (the watchdog's)."""
        if self.latest is not None and ns <= self.latest[0]:
            return []  # a repeat: nothing new
        if v is None:
            v = np.zeros_like(q) if self.latest is None else \
                (q - self.latest[1]) / ((ns - self.latest[0]) * 1e-9)
        self.latest, self.last_recv = (ns, q, v), now
        if self.phase == "wait" and ns >= self.rest_ns:
            return self._home(now)
        if self.phase == "homing" and ns >= self.start_ns:
            assert self.settle is not None
            t = (ns - self.start_ns) * 1e-9
            if t >= self.hw.home_time and self.settle.update(t, q, v):
                return self._prepare(now)
            if t > self.hw.home_time + self.hw.settle_window:
                err, speed = self.settle.worst(q, v)
                text = (f"trial {self.k}: homing did not settle (error {err:.4f} rad, "
                        f"speed {speed:.4f} rad/s)")
                return [Log("warn", text), *self._home(now)]
        if self.phase == "running" and ns < self.start_ns:
            self.samples = [(ns, q, v)]  # the last before sample 0: interpolation needs it
        elif self.phase == "running":
            why = self.envelope.check(self._q_des(ns), q) \
                if ns - self.start_ns <= self.end_ns else None  # the stop is not scored
            if why is not None:
                return self._abort(f"envelope at t = {(ns - self.start_ns) * 1e-9:.3f} s: {why}")
            self.samples.append((ns, q, v))
            if ns - self.start_ns >= self.end_ns:
                return self._end()
        return []

    def on_tick(self, now: float) -> list[JtcAction]:
        """The timer [s]: the watchdog, resends and timeouts."""
        if self.since == 0.0:  # the first tick: the clocks start now
            self.since = self.last_recv = now
        if now - self.checked > self.watchdog / 2:
            # This process stalled (building a trajectory, a VM pause): samples may be
            # queued behind the stall, so the wait starts again (the mixer's rule).
            self.last_recv = max(self.last_recv, now)
        self.checked = now
        silent = now - self.last_recv
        if self.phase in ("homing", "running") and silent > self.watchdog:
            why = f"/joint_states silent {1e3 * silent:.1f} ms (watchdog " \
                  f"{1e3 * self.watchdog:.1f} ms)"
            if self.phase == "running":
                return self._abort(why)
            self.phase = "wait"  # home again once samples are back
            return [self._hold(), Log("warn", f"homing stopped: {why}")]
        if self.phase == "preparing":
            limit = self.cfg.graph.ready_timeout
            if now - self.since > limit:
                return self._fail(f"trial {self.k}: no 'ready' from the recorder within "
                                  f"graph.ready_timeout = {limit:g} s")
            if now - self.last_send > RESEND:
                self.last_send = now
                return [self._prepare_event()]
        if self.phase == "recording" and now - self.since > RECORD_TIMEOUT:
            return self._fail(f"trial {self.k}: the recorder did not close its bag within "
                              f"{RECORD_TIMEOUT:g} s")
        if self.phase == "wait" and self.latest is None and \
                now - self.since > self.cfg.graph.ready_timeout:
            return self._fail("no /joint_states from the arm: cannot home it")
        return []

    def on_ready(self, now: float, trial: int) -> list[JtcAction]:
        """The recorder is ready for trial ``trial``."""
        return self._start(now) if self.phase == "preparing" and trial == self.k else []

    def on_recorded(self, now: float, trial: int) -> list[JtcAction]:
        """The recorder closed trial ``trial``'s bag."""
        return self._next(now) if self.phase == "recording" and trial == self.k else []

    # -- steps ------------------------------------------------------------------------------
    def _hold(self) -> SendPoints:
        assert self.latest is not None
        q = self.latest[1]
        grav = self.exp.model.gravity(q) if isinstance(self.learner, EffortLearner) else None
        return SendPoints(hold_points(q, grav))

    def _home(self, now: float) -> list[JtcAction]:
        self.attempts += 1
        if self.attempts > HOMING_ATTEMPTS:
            return self._fail(f"trial {self.k}: the arm did not settle at its start in "
                              f"{HOMING_ATTEMPTS} homing moves")
        assert self.latest is not None
        memory = self.book.memory
        target = self.learner.target(memory)
        self.start_ns = self.latest[0] + round(self.hw.start_lead * 1e9)
        self.settle = SettleMonitor(target, self.hw.settle_position,
                                    self.hw.settle_velocity, self.hw.settle_time)
        self.phase, self.since = "homing", now
        # Stamp 0 (start at the JTC's next update): a homing move can never be rejected
        # as ending in the past after a stall; settling is timed from our estimate.
        return [SendPoints(homing_points(self.exp, self.latest[1], target, self.hw.home_time,
                                         0, self.learner.home_effort(memory)))]

    def _prepare_event(self) -> Send:
        return Send(Prepare(self.k, n_samples=self.exp.n_samples,
                            period_ns=self.exp.period_ns))

    def _prepare(self, now: float) -> list[JtcAction]:
        self.phase, self.since, self.last_send = "preparing", now, now
        # Built now, stamped at the start: a 2,000-point message takes 70 ms to build
        # (seconds on a loaded machine), which must not eat the start's lead.
        out: list[JtcAction] = [BuildTrial(self.learner.points(self.book.memory, 0)),
                                self._prepare_event()]
        return out if self.wait_recorder else [*out, *self._start(now)]

    def _start(self, now: float) -> list[JtcAction]:
        assert self.latest is not None
        self.start_ns = self.arm_now(now) + round((self.hw.start_lead + self.hw.run_up)
                                                  * 1e9)
        self.samples, self.abort_reason = [], None
        self.phase, self.since = "running", now
        # Homing replaces the trial's trajectory: not before its stop is over.
        self.rest_ns = self.start_ns + self.end_ns + round(self.hw.stop_time * 1e9)
        return [SendTrial(self.start_ns - round(self.hw.run_up * 1e9)),
                PublishPhase(self.start_ns, self.exp.knots, self.book.memory),
                Send(Start(self.k, start_ns=self.start_ns, n_samples=self.exp.n_samples,
                           period_ns=self.exp.period_ns))]

    def arm_now(self, now: float) -> int:
        """The arm's clock now [ns]: the latest stamp plus the time since it came in, or
        the wall clock when it agrees within :data:`CLOCK_AGREE` (same host or synced: it
        also covers a sample this process took late, which the first does not)."""
        assert self.latest is not None
        est = self.latest[0] + round((now - self.last_recv) * 1e9)
        wall = self.clock() if self.clock is not None else est
        return max(wall, est) if abs(wall - est) < CLOCK_AGREE * 1e9 else est

    def _q_des(self, ns: int) -> FloatArray:
        """q_d at a stamp, linearly between grid samples, held after the last."""
        ref = self.exp.ref.q
        i, rem = divmod(ns - self.start_ns, self.exp.period_ns)
        if i >= len(ref) - 1:
            return np.asarray(ref[-1])
        return np.asarray(ref[i] + rem / self.exp.period_ns * (ref[i + 1] - ref[i]))

    def _abort(self, why: str) -> list[JtcAction]:
        self.abort_reason, self.rest_ns = why, 0
        return [self._hold(), Log("warn", f"trial {self.k} aborted: {why}; holding the arm"),
                *self._end()]

    def grid(self) -> tuple[FloatArray, FloatArray]:
        """The trial's measured q [rad] and v [rad/s] on the grid (N, n), NaN where none."""
        exp = self.exp
        if not self.samples:
            nan = np.full((exp.n_samples, exp.n), np.nan)
            return nan, nan.copy()
        ns = np.array([s[0] for s in self.samples], dtype=np.int64)
        gap = round(self.watchdog * 1e9)
        q = resample(ns, np.array([s[1] for s in self.samples]), self.start_ns,
                     exp.period_ns, exp.n_samples, gap)
        v = resample(ns, np.array([s[2] for s in self.samples]), self.start_ns,
                     exp.period_ns, exp.n_samples, gap)
        return q, v

    def _end(self) -> list[JtcAction]:
        q, v = self.grid()
        rmse, max_err, count = score(self.exp.ref.q, q, self.exp.scored_from)
        aborted = self.abort_reason is not None
        if not count and not aborted:
            return self._fail(f"trial {self.k}: no samples were received")
        decision = self.book.judge(self.k, rmse, aborted=aborted)
        extra: dict[str, Any] = {} if not aborted else {"abort_reason": self.abort_reason}
        update = None
        if decision.learn:
            update = self.learner.update(self.book.memory, self.k, q, v)
            if self.learner.design and self.learner.design.get("trial") == self.k:
                extra["design"] = self.learner.design
        memory = self.book.advance(update)
        result = TrialResult(self.k, rmse, max_err, count, decision.status, memory, extra)
        self.phase = "recording" if self.wait_recorder else "ended"
        self.since = self.last_recv
        out: list[JtcAction] = [TrialDone(result),
                                Send(End(self.k, status=decision.status, rmse=rmse.tolist(),
                                         samples=count))]
        return out if self.wait_recorder else out + self._next(self.last_recv)

    def _next(self, now: float) -> list[JtcAction]:
        if self.k >= self.iterations:
            self.phase = "done"
            return [Finish(0)]
        self.k, self.attempts = self.k + 1, 0
        self.phase, self.since = "wait", now  # homing starts at the next sample after rest
        return []

    def _fail(self, why: str) -> list[JtcAction]:
        self.phase = "done"
        hold = [self._hold()] if self.latest is not None else []
        return [*hold, Finish(1, why)]
