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

Every method takes the time as an argument and returns the actions it decided, in
order (:class:`Command`, :class:`Fault`, :class:`Note`); the node carries them out.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.controllers import mix
from ilc_ros.core.errors import IlcError
from ilc_ros.core.safety import Watchdog

__all__ = ["Command", "Fault", "Note", "Action", "Mixer", "SOURCES"]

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


Action = Command | Fault | Note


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
    """

    def __init__(self, limit: FloatArray, hold_kp: FloatArray, hold_kd: FloatArray,
                 gravity: Callable[[FloatArray], FloatArray], timeout: float,
                 hold_off_trial: bool = False, names: Sequence[str] = SOURCES) -> None:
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

    # -- the trial's events ------------------------------------------------------------
    def prepare(self, start_ns: int) -> None:
        """A new phase starting at ``start_ns`` [ns] is announced (a repeat changes nothing).

        Contributions for it may already be here (events and efforts are not ordered
        across topics): those are kept, the old phase's dropped.
        """
        if start_ns == self.prepared_start:
            return  # or a sample could be answered twice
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
        trial starts."""
        self.keep_last = True

    def abort(self, why: str) -> list[Action]:
        """The trial is aborted: hold the arm (once)."""
        return self._begin_hold(why) if self.holding is None else []

    # -- samples and contributions -----------------------------------------------------
    def sample(self, ns: int, q: FloatArray, v: FloatArray, now: float) -> list[Action]:
        """An admitted ``/joint_states`` sample (real time and hardware only) at ``now`` [s]."""
        self.state = (ns, q, v)
        in_trial = self.window[0] <= ns < self.window[1]
        if in_trial != self.in_window and self.holding is None:
            # The window opens or closes: the next idle hold begins where the arm is then.
            # (A 'start' heard before the window held the arm meanwhile; that pose, kept,
            # pulled the arm back to where a homing move began once the move was over.)
            # The bias of a settled homing is cleared only once the next phase runs.
            self.in_window, self.hold_q = in_trial, None
            self.keep_last = self.keep_last and not in_trial
        if self.holding is not None or (self.hold_off_trial and not in_trial):
            return self._emit(ns, self.hold_effort()) if ns > self.last_ns else []
        if not in_trial or ns <= self.last_ns:
            return []
        # The sample now waits for every contributor that has not answered it yet (the
        # feedforward nodes usually have: they answer one sample ahead).
        slot = self.buf.get(ns)
        self.dog.arrived(now, [slot is not None and slot[k] is not None
                               for k in range(len(SOURCES))])
        return self.check(now)

    def contribution(self, k: int, ns: int, tau: FloatArray, now: float) -> list[Action]:
        """Contributor ``k``'s answer ``tau`` (n,) [N·m] for the sample stamped ``ns``."""
        out: list[Action] = []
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
        stalled itself meanwhile (:class:`~ilc_ros.core.safety.Watchdog`).
        """
        out: list[Action] = []
        for k, silent in self.dog.check(now):
            out.append(Fault(k, silent))
            if self.holding is None:
                out += self._begin_hold(f"{self.names[k]} silent for {1e3 * silent:.1f} ms "
                                        "while samples flow")
        return out

    # -- the hold ----------------------------------------------------------------------
    def hold_effort(self) -> FloatArray:
        """The hold law at the latest sample, saturated: (n,) [N·m] (0 before any sample)."""
        if self.state is None:
            return np.zeros(self.n)
        _, q, v = self.state
        if self.hold_q is None:
            self.hold_q = q.copy()
            self.hold_bias = self.last_tau - self.gravity(q) if self.keep_last \
                else np.zeros(self.n)
        tau = self.gravity(q) + self.hold_bias + self.hold_kp * (self.hold_q - q) \
            - self.hold_kd * v
        return np.asarray(np.clip(tau, -self.limit, self.limit))

    def _begin_hold(self, why: str) -> list[Action]:
        self.holding, self.hold_q, self.keep_last = why, None, False
        out: list[Action] = [Note("error", f"holding the arm (PD plus gravity): {why}")]
        if self.state is not None and self.state[0] > self.last_ns:
            out += self._emit(self.state[0], self.hold_effort())
        return out

    def _emit(self, ns: int, tau: FloatArray) -> list[Action]:
        self.last_tau = tau
        self.last_ns = ns
        for old in [t for t in self.buf if t <= ns]:
            del self.buf[old]
        return [Command(ns, tau)]
