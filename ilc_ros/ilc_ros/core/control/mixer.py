"""The effort mixer's rules: join the three contributions per stamp, saturate, hold the arm.

One command per sample: the inverse-dynamics, feedback and learned contributions that
answer the same ``/joint_states`` stamp are summed (eq. 3, :func:`controllers.mix`) and
saturated once all three are in. In real time and on hardware a contributor silent for
longer than the watchdog's timeout while samples flow (:class:`safety.Watchdog`), or an
abort, makes the mixer *hold* the arm for the rest of the trial::

    tau = gravity(q) + bias + Kp (q_hold - q) - Kd v

at the position ``q_hold`` where the hold began, never zero torque under gravity.
``bias`` is 0, except after a settled homing move, when the hold continues the last
command (``bias = tau_last - gravity(q_hold)``): PD plus gravity alone would let the arm
sag back by the static error the homing feedforward removed.

On hardware the mixer also guards the loop itself (:class:`Guard`): a
:class:`~ilc_ros.core.control.safety.LoopMonitor` times every sample and command, and a position
at or beyond a joint limit is a fault. Either *brakes* the arm for the rest of the run:
the hold's PD through the graph is itself a loop closed through the host, so the brake
replaces it with one whose stability does not need the host's timing::

    tau = gravity(q) + bias + s² Kp (q_brake - q) - s Kd v      (ramped in from the last)

gravity fed back at the measured pose (it needs no bandwidth), ``bias`` the static error
the last settled homing measured, and the hold's gains scaled by the ``s`` that keeps it
stable with ``safety.brake_delay`` of delay (:func:`ilc_ros.core.laws.design.latency_budget`).
The trip is reported (:class:`Trip`) and the manager stops the run. No command is sent
before an admitted sample and the manager's first phase (the graph is up: a process still
starting answers late), the first commands ramp in from gravity at the pose, and an arm
found at a limit
before the first command is never commanded. :meth:`Mixer.final` is the command
left for the arm to hold when the graph exits (a forwarding controller keeps it forever).

Every method takes the time as an argument and returns the actions it decided, in
order (:class:`Command`, :class:`Fault`, :class:`Trip`, :class:`Note`); the node carries
them out.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.control.controllers import mix
from ilc_ros.core.control.guard import Guard
from ilc_ros.core.control.safety import Watchdog
from ilc_ros.core.errors import IlcError
from ilc_ros.core.laws.design import LATENCY_MARGIN

__all__ = ["Command", "Fault", "Trip", "Note", "Action", "Guard", "Mixer", "SOURCES",
           "STOP_TIMEOUT"]

#: An arm below this speed on every joint for :data:`REST_TIME` is at rest [rad/s, s]: a
#: run that stops keeps braking it until then (at most :data:`STOP_TIMEOUT`), so the command
#: left for it to keep is a static one, not one frozen in the middle of a move.
REST_SPEED, REST_TIME, STOP_TIMEOUT = 0.05, 0.2, 1.5
#: At rest this long [s], the command in force gives the model's static error (the brake
#: adds it): sooner than REST_TIME, for a loop that went slow just after the arm settled.
BIAS_REST_TIME = 0.05

#: The contributions, in the order of their index k.
SOURCES = ("inverse_dynamics", "feedback", "learning")
_ID, _FB, _ILC = range(3)


@dataclass(frozen=True)
class Command:
    """Publish ``tau`` (n,) [N·m] as the command for the sample stamped ``ns``."""

    ns: int
    tau: FloatArray


@dataclass(frozen=True)
class Fault:
    """Contributor ``source`` has been silent ``silent`` [s] while samples flow."""

    source: int
    silent: float


@dataclass(frozen=True)
class Note:
    """A line for the log: ``level`` is ``info`` or ``error``."""

    level: str
    text: str


@dataclass(frozen=True)
class Trip:
    """``brake``: the arm is braked for the rest of the run; else the loop stalled once in
    a trial, which is aborted (held). ``cause`` says why, in one line."""

    cause: str
    brake: bool = True

    @property
    def reason(self) -> str:
        """The ``fault`` event's reason: ``brake: ...`` stops the run, ``stall: ...`` aborts."""
        return f"{'brake' if self.brake else 'stall'}: {self.cause}"


Action = Command | Fault | Trip | Note


class Mixer:
    """Join, saturation, hold law and watchdog of the effort mixer.

    Parameters
    ----------
    limit : (n,) ndarray [N·m]
        Symmetric effort limit.
    hold_kp : (n,) ndarray [N·m/rad]
    hold_kd : (n,) ndarray [N·m·s/rad]
        Gains of the hold law.
    gravity : callable
        ``gravity(q)``: (n,) [N·m] gravity torque at q (n,) [rad] (the nominal model).
    timeout : float [s]
        The watchdog's longest wait for an answer.
    hold_off_trial : bool
        Hold the arm between trials too (a real arm: PD plus gravity where it stopped,
        not the last command left in force).
    names : sequence of str
        The contributors' names in the log (the node passes its topics).
    guard : Guard, optional
        Hardware: the loop's timing and the joint limits (the brake); None elsewhere.
    """

    def __init__(self, limit: FloatArray, hold_kp: FloatArray, hold_kd: FloatArray,
                 gravity: Callable[[FloatArray], FloatArray], timeout: float,
                 hold_off_trial: bool = False, names: Sequence[str] = SOURCES,
                 guard: Guard | None = None) -> None:
        self.limit = np.asarray(limit, dtype=np.float64)
        self.n = self.limit.shape[0]
        self.hold_kp = np.asarray(hold_kp, dtype=np.float64)
        self.hold_kd = np.asarray(hold_kd, dtype=np.float64)
        self.gravity = gravity
        self.hold_off_trial = hold_off_trial
        self.names = list(names)
        self.dog = Watchdog(len(SOURCES), timeout)
        self.holding: str | None = None  #: why the arm is held this trial
        self.keep_last = False  # an idle hold continues the last command (after homing)
        self.in_window = False  # the latest sample was inside the running phase's window
        self.hold_bias = np.zeros(self.n)
        self.hold_q: FloatArray | None = None
        self.last_tau = np.zeros(self.n)
        self.last_ns = -1  #: stamp of the last command [ns]
        self.buf: dict[int, list[FloatArray | None]] = {}
        self.state: tuple[int, FloatArray, FloatArray] | None = None
        self.window = (0, 0)  #: [start, end) stamps of the running trial [ns]
        self.prepared_start: int | None = None
        self.guard = guard
        self.braking: str | None = None  #: why the arm is braked (for the rest of the run)
        self.brake_q = np.zeros(self.n)
        self.brake_from = np.zeros(self.n)
        self.brake_at = 0.0
        #: the model's static error [N·m]: the command that held the arm at rest, less the
        #: model's gravity there (the latest rest, or a settled homing)
        self.static_bias = np.zeros(self.n)
        self.engaged_at: float | None = None  # wall time of the first command [s]
        self.armed = guard is None  # hardware: commands only once the manager runs phases
        self.homing = False  # the phase prepared is a homing move
        self.rest_since: float | None = None  # wall time since which the arm is still [s]
        self.stopping: float | None = None  # when the run began to stop [s, monotonic]
        self.wall = 0.0  # the latest wall time an input came with [s]

    # -- the trial's events ------------------------------------------------------------
    def prepare(self, start_ns: int, homing: bool = False) -> None:
        """A new phase starting at ``start_ns`` [ns] is announced (a repeat changes nothing);
        ``homing``: a homing move (whose settling the manager checks).

        Contributions for it may already be here (events and efforts are not ordered
        across topics): those are kept, the old phase's dropped.
        """
        if start_ns == self.prepared_start:
            return  # or a sample could be answered twice
        if not self.armed and self.guard is not None:
            self.guard.monitor.last_stamp = None  # gaps count from here
        self.armed, self.homing = True, homing
        self.prepared_start = start_ns
        self.buf = {t: v for t, v in self.buf.items() if t >= start_ns}
        self.last_ns = -1
        self.window = (0, 0)  # the previous phase is over, whatever its length
        self.dog.reset()
        self.hold_q = None
        self.holding = None

    def start(self, window: tuple[int, int]) -> None:
        """The phase runs: ``window`` = [first, last + 1) grid stamps [ns] (every stamp
        the controllers answer, so none in it goes unanswered by design)."""
        self.window = window

    def homed(self) -> None:
        """The arm settled at q_d(0) under the homing law: hold that command until the
        trial starts. The homing phase is over: its window closes (the arm is at rest, and
        the next phase's preparation, a burst of the nodes' work, is no stall of a moving
        arm's loop; measured: 54 + 19 + 190 + 60 ms of callbacks after a settle)."""
        self.keep_last = True
        self.window = (0, 0)
        if self.state is not None:
            self.static_bias = self.last_tau - self.gravity(self.state[1])

    def abort(self, why: str) -> list[Action]:
        """The trial is aborted: hold the arm (once; a braked arm stays braked)."""
        return self._begin_hold(why) if self.holding is None and self.braking is None else []

    # -- samples and contributions -----------------------------------------------------
    def sample(self, ns: int, q: FloatArray, v: FloatArray, now: float,
               wall: float | None = None) -> list[Action]:
        """An admitted ``/joint_states`` sample (real time and hardware only) at ``now`` [s]
        (the monotonic clock; ``wall`` [s]: the wall clock the stamps are compared with)."""
        self.state = (ns, q, v)
        out: list[Action] = []
        if self.guard is not None:
            self.wall = time_of(wall, now)
            still = bool(np.all(np.abs(v) < REST_SPEED))
            self.rest_since = (self.rest_since or self.wall) if still else None
            if self.braking is None and self.engaged_at is not None and \
                    self.at_rest(hold=BIAS_REST_TIME):
                # At rest, the command in force is what holds the arm where it is: its
                # difference from the model's gravity is the model's static error, which
                # the brake adds (a soft brake on gravity alone let an arm 20 % heavier
                # than its model sag 0.5-0.85 rad, once onto a stop).
                self.static_bias = self.last_tau - self.gravity(q)
            if self.braking is not None:
                return self._emit(ns, self.brake_effort()) if ns > self.last_ns else []
            late = self.guard.monitor.state(ns, self.wall)  # (the offset learns from all)
            if (cause := self._limits(q)) is not None:
                return self._trip(cause)
            if late is not None and self.armed:
                return self._timing(late, ns)  # a stale sample: never answered
            if self.armed and self.engaged_at is not None and self.last_ns >= 0 and \
                    (behind := self.guard.monitor.unanswered(ns, self.last_ns)) is not None:
                out = self._timing(behind, ns)  # a fresh sample after missing answers
                if self.braking is not None:
                    return out
        in_trial = self.window[0] <= ns < self.window[1]
        if in_trial != self.in_window and self.holding is None:
            # The window opens or closes: the next idle hold begins where the arm is then.
            # (A 'start' heard before the window held the arm meanwhile; that pose, kept,
            # pulled the arm back to where a homing move began once the move was over.)
            # The bias of a settled homing is cleared only once the next phase runs.
            self.in_window, self.hold_q = in_trial, None
            self.keep_last = self.keep_last and not in_trial
        if self.holding is not None or (self.hold_off_trial and not in_trial):
            return out + (self._emit(ns, self.hold_effort()) if ns > self.last_ns else [])
        if not in_trial or ns <= self.last_ns:
            return out
        # The sample now waits for every contributor that has not answered it yet (the
        # feedforward nodes usually have: they answer one sample ahead).
        slot = self.buf.get(ns)
        self.dog.arrived(now, [slot is not None and slot[k] is not None
                               for k in range(len(SOURCES))])
        return out + self.check(now)

    def contribution(self, k: int, ns: int, tau: FloatArray, now: float,
                     wall: float | None = None) -> list[Action]:
        """Contributor ``k``'s answer ``tau`` (n,) [N·m] for the sample stamped ``ns``."""
        out: list[Action] = []
        if self.guard is not None:
            self.wall = time_of(wall, now)
            if self.braking is not None:
                return out
        # Liveness first: while the arm is held every sample is answered by the hold, so
        # a late answer must still count as a sign of life or the hold would never end.
        if self.dog.answer(k, now):
            out.append(Note("info", f"{self.names[k]} is back; the arm stays held this trial"))
        if ns <= self.last_ns or self.holding is not None:
            return out
        slot = self.buf.setdefault(ns, [None, None, None])
        slot[k] = tau
        if any(p is None for p in slot):
            return out
        try:
            total = mix(slot[_ILC], slot[_ID], slot[_FB], self.limit)  # type: ignore[arg-type]
        except IlcError as exc:
            out.append(Note("error", f"sample {ns}: {exc}; holding"))
            total = self.hold_effort()
        return out + self._emit(ns, total)

    def check(self, now: float) -> list[Action]:
        """The watchdog at ``now`` [s]: a silent contributor is a fault; the arm is held.

        A sample waited longer than the timeout since it *arrived here* with no answer
        from a contributor, while another has answered since, and the mixer was not
        stalled itself meanwhile (:class:`~ilc_ros.core.control.safety.Watchdog`).
        """
        out: list[Action] = []
        for k, silent in self.dog.check(now):
            out.append(Fault(k, silent))
            if self.holding is None and self.braking is None:
                out += self._begin_hold(f"{self.names[k]} silent for {1e3 * silent:.1f} ms "
                                        "while samples flow")
        return out

    # -- the hold ----------------------------------------------------------------------
    def hold_effort(self) -> FloatArray:
        """The hold law at the latest sample, saturated: (n,) [N·m] (0 before any sample)."""
        if self.state is None:
            return np.zeros(self.n)
        _, q, v = self.state
        hold_q = self._anchor_hold(q)
        tau = self.gravity(q) + self.hold_bias + self.hold_kp * (hold_q - q) \
            - self.hold_kd * v
        return np.asarray(np.clip(tau, -self.limit, self.limit))

    def _anchor_hold(self, q: FloatArray) -> FloatArray:
        """The hold begins at ``q`` (n,) [rad] unless it has begun; after a settled homing it
        continues the last command (the static error the homing feedforward removed)."""
        if self.hold_q is None:
            self.hold_q = q.copy()
            self.hold_bias = self.last_tau - self.gravity(q) if self.keep_last \
                else np.zeros(self.n)
        return self.hold_q

    def _begin_hold(self, why: str, emit: bool = True) -> list[Action]:
        self.holding, self.hold_q, self.keep_last = why, None, False
        out: list[Action] = [Note("error", f"holding the arm (PD plus gravity): {why}")]
        if emit and self.state is not None and self.state[0] > self.last_ns:
            out += self._emit(self.state[0], self.hold_effort())
        return out

    # -- the brake (hardware) ----------------------------------------------------------
    def brake_effort(self, at_rest: bool = False) -> FloatArray:
        """The brake at the latest sample, ramped in from the last command (n,) [N·m];
        ``at_rest``: its static part, fully in (what the arm is left holding)."""
        assert self.guard is not None and self.state is not None
        g = self.guard
        _, q, v = self.state
        tau = self.gravity(q) + self.static_bias + g.brake_kp * (self.brake_q - q)
        if not at_rest:
            tau = tau - g.brake_kd * v
            w = min(1.0, (self.wall - self.brake_at) / g.brake_ramp) if g.brake_ramp > 0 \
                else 1.0
            tau = w * tau + (1.0 - w) * self.brake_from
        return np.asarray(np.clip(tau, -self.limit, self.limit))

    def brake(self, cause: str) -> list[Action]:
        """Brake the arm now for ``cause`` (the run is being stopped: Ctrl-C, a shutdown),
        unless it is braked already or was never commanded."""
        if self.guard is None or self.braking is not None or self.state is None \
                or self.engaged_at is None:
            return []
        return [a for a in self._trip(cause) if not isinstance(a, Trip)]

    def begin_stop(self, why: str, now: float) -> list[Action]:
        """The run stops at ``now`` [s, monotonic]: an arm in motion is braked (:meth:`brake`)
        until :meth:`may_finish`; one at rest keeps the hold, whose static part
        (:meth:`final`) carries the error the hold's spring has taken up."""
        self.stopping = now if self.stopping is None else self.stopping
        return [] if self.at_rest() else self.brake(why)

    def may_finish(self, now: float) -> bool:
        """Stopping, and the arm at rest or :data:`STOP_TIMEOUT` s gone by."""
        return self.stopping is not None and (self.at_rest()
                                              or now - self.stopping > STOP_TIMEOUT)

    def at_rest(self, speed: float = REST_SPEED, hold: float = REST_TIME) -> bool:
        """Whether the arm has stayed below ``speed`` [rad/s] on every joint for ``hold`` [s]
        (or was never commanded): then the command it is left with holds it still."""
        if self.engaged_at is None:
            return True
        return self.rest_since is not None and self.wall - self.rest_since >= hold

    def final(self) -> FloatArray | None:
        """The command to leave the arm holding when the graph exits, (n,) [N·m], or None
        when the arm was never commanded (then nothing is sent).

        Braked: the brake's static part at the latest pose. Otherwise the hold's static
        part: gravity and the bias a settled homing measured, plus the hold's spring (no
        velocity term: a damping command frozen at a moving sample would push on).
        """
        if self.engaged_at is None or self.state is None:
            return None
        if self.braking is not None and self.guard is not None:
            return self.brake_effort(at_rest=True)
        _, q, _ = self.state
        hold_q = self._anchor_hold(q)
        tau = self.gravity(q) + self.hold_bias + self.hold_kp * (hold_q - q)
        return np.asarray(np.clip(tau, -self.limit, self.limit))

    def final_text(self, tau: FloatArray | None) -> str:
        """The log line of the final command ``tau`` (:meth:`final`), with the loop's
        latency figures."""
        if tau is None:
            return "final command: none, the arm was never commanded"
        figures = self.guard.monitor.figures() if self.guard is not None else {}
        return (f"final command {np.array2string(tau, precision=4)} N·m; loop latency "
                + ", ".join(f"{k} {v:.2f}" for k, v in figures.items()))

    def _limits(self, q: FloatArray) -> str | None:
        assert self.guard is not None
        g = self.guard
        out = np.flatnonzero((q <= g.lower) | (q >= g.upper))
        if not out.size:
            return None
        j = int(out[0])
        return (f"{g.joints[j]} at {q[j]:.3f} rad, at or beyond its limit "
                f"[{g.lower[j]:.3f}, {g.upper[j]:.3f}] rad"
                + ("" if self.engaged_at is not None else
                   ": the arm rests at its stop; move it inside its limits, then start again"))

    def _trip(self, cause: str) -> list[Action]:
        """Brake for the rest of the run (once)."""
        assert self.state is not None
        self.braking = cause
        self.brake_q = self.state[1].copy()
        self.brake_from = self.last_tau.copy()
        self.brake_at = self.wall
        out: list[Action] = [Note("error", f"braking the arm (gravity plus a soft PD): {cause}"),
                             Trip(cause)]
        if self.engaged_at is not None and self.state[0] > self.last_ns:
            out += self._emit(self.state[0], self.brake_effort())
        return out

    def _emit(self, ns: int, tau: FloatArray) -> list[Action]:
        timing = None
        if self.guard is not None:
            if self.state is None or not self.armed:
                return []  # no effort before an admitted sample and the manager's first phase
            if self.engaged_at is None:
                if self.braking is not None:
                    return []  # never engaged: an arm found at a fault is left alone
                self.engaged_at = self.wall
            if self.guard.engage_ramp > 0 and (w := min(1.0, (self.wall - self.engaged_at)
                                                       / self.guard.engage_ramp)) < 1.0:
                # Gravity at the pose in full from the first command (an arm its servos or
                # brakes held would drop), the rest ramped in from it.
                g = self.gravity(self.state[1])
                tau = g + w * (tau - g)
            if self.braking is None:
                timing = self.guard.monitor.command(ns, self.wall)
        self.last_tau = tau
        self.last_ns = ns
        for old in [t for t in self.buf if t <= ns]:
            del self.buf[old]
        out: list[Action] = [Command(ns, tau)]
        return out + self._timing(timing, ns) if timing is not None else out

    def _timing(self, verdict: tuple[str, str], ns: int) -> list[Action]:
        """A slow loop brakes the arm; a one-off stall in a trial aborts it (its data are
        disturbed), and outside one (at rest, or homing, which the manager checks) is let be."""
        kind, cause = verdict
        in_window = self.window[0] <= ns < self.window[1]
        if kind == "slow" and "stall" in cause and not in_window and self.guard is not None:
            # Repeated stalls between phases, the arm at rest: the nodes' work as phases are
            # prepared (measured: two within 0.5 s after a homing settled), not a loop that
            # went slow under the arm's feet; they count only while a phase moves the arm.
            self.guard.monitor.episodes.clear()
            return []
        if kind == "slow" and not in_window and self.guard is not None \
                and float(np.median(self.guard.monitor.recent)) \
                <= self.guard.monitor.bound / LATENCY_MARGIN:
            # Between phases the arm is held at rest while the nodes prepare the next phase
            # (the learning update, the next reference: measured 16-68 ms each on the loop's
            # thread; once they put the median at 1.05 times the budget, braking a healthy
            # run in CI). At rest the coupling the margin is for is absent: only a median
            # past the loops' whole tolerance brakes there.
            return []
        if kind == "slow":
            return self._trip(cause)
        if self.holding is None and not self.homing and self.window[0] <= ns < self.window[1]:
            # The hold begins at the next fresh sample, not this stale one: a hold at where
            # the arm was before the stall would yank it back at full stiffness.
            return [Trip(f"the loop stalled: {cause}", brake=False),
                    *self._begin_hold(f"the loop stalled: {cause}", emit=False)]
        return []  # (a stale sample is never answered: the next fresh one is)


def time_of(wall: float | None, now: float) -> float:
    """The wall time an input came with: ``wall``, or the wall clock read now."""
    return time.time() if wall is None else wall
