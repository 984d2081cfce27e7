"""Safety rules: when a trial is aborted, when a contributor is dead, which samples are admitted.

A trial is aborted when the measured tracking error exceeds ``safety.max_tracking_error``
on a joint, or a joint comes closer to a position limit than ``safety.limit_margin``.
An aborted trial never updates the ILC memory; the arm is then held (PD plus gravity
at the position where the hold began), which the mixer does in real time and on
hardware. The offline runner and the PD node call the same :meth:`Envelope.check`, so
lockstep and offline abort at the same sample. :class:`StateGuard` admits a
``/joint_states`` sample only when a controller may act on it.
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ilc_ros.core.checks import FloatArray, as_vector
from ilc_ros.core.config import Config
from ilc_ros.core.control.joints import JointMap
from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.core.trajectory import RunUp, SampledTrajectory, SineTrajectory, Trajectory

__all__ = ["Envelope", "Watchdog", "LoopMonitor", "JointSample", "StateGuard",
           "check_reference"]


@dataclass(frozen=True)
class Envelope:
    """Bounds a running trial must stay inside.

    Parameters
    ----------
    lower, upper : (n,) ndarray [rad]
        Joint position limits.
    margin : float [rad]
        Required distance from a limit; 0 checks the limits themselves.
    max_error : (n,) ndarray [rad]
        Largest allowed ``|q_d - q|`` per joint.
    """

    lower: FloatArray
    upper: FloatArray
    margin: float
    max_error: FloatArray
    _lo: FloatArray = field(init=False, repr=False)
    _hi: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.lower)
        for name, v in (("upper", self.upper), ("max_error", self.max_error)):
            as_vector(v, n, f"safety envelope {name}")
        if not (self.margin >= 0.0 and np.isfinite(self.margin)):
            raise IlcConfigError("safety.limit_margin", self.margin, "must be finite and >= 0")
        if not np.all(np.asarray(self.max_error) > 0.0):
            raise IlcConfigError("safety.max_tracking_error", list(self.max_error),
                                 "must be > 0 on every joint")
        # Checked every sample: the bounds once, here.
        object.__setattr__(self, "_lo", np.asarray(self.lower) + self.margin)
        object.__setattr__(self, "_hi", np.asarray(self.upper) - self.margin)

    def check(self, q_des: FloatArray, q: FloatArray, limits: bool = True) -> str | None:
        """Why the sample breaks the envelope, or None when it does not.

        Parameters
        ----------
        q_des, q : (n,) ndarray [rad]
            Desired and measured positions of one sample.
        limits : bool
            Check the limit margin too. A homing move skips it: it starts wherever the
            arm is, possibly against a stop, and heads inside the limits.

        Returns
        -------
        str or None
            A one-line reason naming the joint index, the value and the bound.
        """
        err = np.abs(q_des - q)
        bad = err > self.max_error
        if bad.any():
            j = int(np.argmax(bad))
            return (f"tracking error {err[j]:.4f} rad on joint {j} exceeds "
                    f"{self.max_error[j]:.4f} rad")
        if not limits:
            return None
        lo, hi = q < self._lo, q > self._hi
        if lo.any() or hi.any():
            j = int(np.argmax(lo | hi))
            lim = self.lower[j] if lo[j] else self.upper[j]
            return (f"joint {j} at {q[j]:.4f} rad is within {self.margin:.4f} rad of its "
                    f"limit {lim:.4f} rad")
        return None


class Watchdog:
    """Which of ``n`` contributors went silent while samples flow (the mixer's rule).

    A contributor is *silent* when a sample has waited longer than ``timeout`` for its
    answer since the sample arrived, while another contributor has answered since: the
    quiet between trials marks nobody, and a stall of the whole process or machine
    (samples and answers late together) is not taken for a dead node. Nor is a stall of
    the watcher itself: when its checks come more than ``timeout / 2`` apart, the answers
    it has not yet seen may be queued behind it, so every wait starts again (seen here:
    an 85 ms pause of the whole VM let a feedforward answer be taken before the feedback
    answer queued ahead of it, and the feedback was called silent).

    Parameters
    ----------
    n : int
        Contributors, indexed 0..n-1.
    timeout : float [s]
        Longest wait for an answer, > 0.

    Raises
    ------
    IlcConfigError
        If ``n`` < 1 or ``timeout`` is not positive and finite.
    """

    def __init__(self, n: int, timeout: float) -> None:
        if n < 1:
            raise IlcConfigError("watchdog contributors", n, "at least one")
        if not (np.isfinite(timeout) and timeout > 0):
            raise IlcConfigError("safety.watchdog_timeout", timeout, "must be > 0 s")
        self.n, self.timeout = n, float(timeout)
        self.waiting: list[float | None] = [None] * n  # arrival of the oldest unanswered
        self.clock: list[float | None] = [None] * n  # its wait, restarted after a stall
        self.answered_at = [0.0] * n
        self.stale = [False] * n
        self.checked: float | None = None

    def reset(self) -> None:
        """A new phase: nobody waits, nobody is stale."""
        self.waiting = [None] * self.n
        self.clock = [None] * self.n
        self.stale = [False] * self.n

    def arrived(self, now: float, answered: list[bool]) -> None:
        """A sample arrived at ``now`` [s]; ``answered[k]``: contributor k answered it already."""
        for k, w in enumerate(self.waiting):
            if w is None and not answered[k]:
                self.waiting[k] = self.clock[k] = now

    def answer(self, k: int, now: float) -> bool:
        """Contributor ``k`` answered at ``now`` [s]; True if it had been stale (it is back)."""
        self.waiting[k] = self.clock[k] = None
        self.answered_at[k] = now
        back, self.stale[k] = self.stale[k], False
        return back

    def check(self, now: float) -> list[tuple[int, float]]:
        """Contributors newly found silent at ``now`` [s]; marks them stale.

        Returns
        -------
        list of (int, float)
            Each contributor and how long [s] its oldest unanswered sample has waited
            (since it arrived, a stall of the watcher included).
        """
        if self.checked is not None and now - self.checked > self.timeout / 2:
            self.clock = [None if c is None else now for c in self.clock]
        self.checked = now
        found = []
        for k, since in enumerate(self.clock):
            if since is None or self.stale[k] or now - since <= self.timeout:
                continue
            others = max((self.answered_at[j] for j in range(self.n) if j != k), default=0.0)
            if others > since:
                self.stale[k] = True
                first = self.waiting[k]
                found.append((k, now - (since if first is None else first)))
        return found


#: Two stalls within this long [s], or one lasting a quarter of it, are a slow loop.
STALL_REPEAT = 2.0


class LoopMonitor:
    """Is a loop closed through the host closed in time? The mixer's rule on hardware.

    Every admitted sample and every command is timed against the sample's stamp. The
    arm's clock need not be this host's: the offset is the least ``arrival - stamp`` seen
    (the fastest delivery), so a latency here is the time a sample took beyond the fastest
    one, to its command. Two verdicts, each with its cause in one line:

    * ``"slow"``: the median latency of the last ``window`` commands is above ``bound``,
      beyond which feedback through the graph is no longer stable with margin
      (:func:`ilc_ros.core.laws.design.latency_budget`);
    * ``"stall"``: one sample older than ``stall`` when it arrives or is answered, or a gap
      of more than ``stall`` between consecutive stamps: the arm held a stale command that
      long (the graph froze, or the arm's stream did). A stall is one event: the median
      starts again after it, so the backlog it leaves is not taken for a slow loop; but a
      second stall within :data:`STALL_REPEAT` s, or one lasting a quarter of that, is.

    Parameters
    ----------
    bound : float [s]
        Latency budget of the loop, > 0.
    stall : float [s]
        Longest tolerable age of one sample, or gap between two, > 0.
    window : int
        Commands the median runs over.
    """

    def __init__(self, bound: float, stall: float, window: int = 8) -> None:
        if not (np.isfinite(bound) and bound > 0):
            raise IlcConfigError("safety.max_latency", bound, "must be > 0 s (0 derives it; "
                                 "the design leaves no latency for the graph)")
        if not (np.isfinite(stall) and stall > 0):
            raise IlcConfigError("safety.stall", stall, "must be > 0 s")
        self.bound, self.stall, self.window = float(bound), float(stall), int(window)
        self.offset: float | None = None  # least arrival - stamp [s]
        self.last_stamp: int | None = None
        self.recent = np.zeros(self.window)
        self.count = 0
        self.latencies = array("d")  # every command's, for the run's figures [s]
        self.last_gap: float | None = None  # the least gap between two stamps [s]
        #: the current (latest) stall: from when to when the arm held a stale command [s]
        self.episode: tuple[float, float] | None = None
        self.episodes: list[float] = []  # when recent stalls began [s]

    def _age(self, ns: int, wall: float) -> float:
        return wall - ns * 1e-9 - (self.offset or 0.0)

    def _stalled(self, what: str, seconds: float, wall: float,
                 begun: float) -> tuple[str, str]:
        """A stall: the arm held a stale command from ``begun`` to ``wall`` [s, this host's
        clock]; ``slow`` if it is the loop's state (one lasting a quarter of
        :data:`STALL_REPEAT`, or the second within it).

        A stall that overlaps the one before is the same one, seen again: a 400 ms gap in
        the arm's stream is a gap when its next sample arrives, and then samples left
        unanswered as the backlog is worked off (counted twice, it braked a healthy run).
        """
        self.count = 0
        cause = f"{what} {1e3 * seconds:.0f} ms (safety.stall {1e3 * self.stall:g} ms)"
        slack = self.last_gap or 0.0
        if self.episode is not None and begun <= self.episode[1] + slack:
            start, end = self.episode[0], max(self.episode[1], wall)
            self.episode = (start, end)
            if end - start > STALL_REPEAT / 4:
                return "slow", f"the loop has been stalling for {end - start:.2f} s: {cause}"
            return "stall", cause
        self.episode = (begun, wall)
        self.episodes = [t for t in self.episodes if begun - t < STALL_REPEAT] + [begun]
        if len(self.episodes) >= 2:
            return "slow", f"the loop stalled again within {STALL_REPEAT:g} s: {cause}"
        return "stall", cause

    def state(self, ns: int, wall: float) -> tuple[str, str] | None:
        """A sample stamped ``ns`` [ns] arrived at ``wall`` [s, the wall clock]: a verdict."""
        seen = wall - ns * 1e-9
        if self.offset is None or seen < self.offset:
            self.offset = seen
        gap = 0.0 if self.last_stamp is None else (ns - self.last_stamp) * 1e-9
        self.last_stamp = ns if self.last_stamp is None else max(ns, self.last_stamp)
        if gap > 0:  # the arm's period, as it samples: the least gap seen
            self.last_gap = gap if self.last_gap is None else min(self.last_gap, gap)
        if gap > self.stall:
            return self._stalled("no sample of the arm for", gap, wall, wall - gap)
        if (age := self._age(ns, wall)) > self.stall:
            return self._stalled("a sample arrived late by", age, wall, wall - age)
        return None

    def command(self, ns: int, wall: float) -> tuple[str, str] | None:
        """The command answering the sample stamped ``ns`` [ns] left at ``wall`` [s]."""
        lat = self._age(ns, wall)
        if lat > self.stall:
            self.latencies.append(lat)
            return self._stalled("a command left its sample's time by", lat, wall, wall - lat)
        return self._push(lat)

    def _push(self, lat: float) -> tuple[str, str] | None:
        self.latencies.append(lat)
        self.recent[self.count % self.window] = lat
        self.count += 1
        if self.count >= self.window and (med := float(np.median(self.recent))) > self.bound:
            return "slow", (f"state-to-command latency {1e3 * med:.2f} ms (median of "
                            f"{self.window}) above the {1e3 * self.bound:.2f} ms the PD loop "
                            "tolerates at this rate with margin")
        return None

    def unanswered(self, ns: int, answered: int) -> tuple[str, str] | None:
        """A sample stamped ``ns`` [ns] arrived while the command in force answers the one
        stamped ``answered``: each sample left unanswered delays the loop by a period, on
        top of the last command's latency (a graph that answers too few samples is as slow
        for the arm as one that answers all of them late)."""
        gap = (ns - answered) * 1e-9
        # Two samples unanswered at least: the next sample may well come in before the
        # answer to the one before it (its contributions still on their way).
        if self.last_gap is None or gap <= 0 or gap < 2.5 * self.last_gap:
            return None
        behind = gap - self.last_gap
        if behind > self.stall:
            now = ns * 1e-9 + (self.offset or 0.0)
            return self._stalled("no command for", behind, now, now - behind)
        lat = behind + (self.recent[(self.count - 1) % self.window] if self.count else 0.0)
        return self._push(lat)

    def figures(self) -> dict[str, float]:
        """``latency_p50_ms``, ``latency_p99_ms``, ``latency_max_ms`` of every command."""
        if not self.latencies:
            return {}
        lat = 1e3 * np.asarray(self.latencies)
        return {"latency_p50_ms": float(np.percentile(lat, 50)),
                "latency_p99_ms": float(np.percentile(lat, 99)),
                "latency_max_ms": float(lat.max())}


class JointSample(Protocol):
    """One joint-state sample's fields (``transport.cdr.RawJointState`` is one)."""

    @property
    def ns(self) -> int:
        """Stamp [ns]."""

    @property
    def name(self) -> Sequence[str]:
        """Joint names, in the message's order."""

    @property
    def position(self) -> Sequence[float]:
        """[rad], one per name."""

    @property
    def velocity(self) -> Sequence[float]:
        """[rad/s], one per name or none."""

    @property
    def effort(self) -> Sequence[float]:
        """[N·m], one per name or none."""


class StateGuard:
    """Admits a ``/joint_states`` sample only when a controller may act on it.

    Parameters
    ----------
    joints : sequence of str
        Configured order; names are matched, so a broadcaster's own order is fine.
    lower, upper : (n,) ndarray [rad]
        Joint limits. A position beyond them by more than ``margin`` is not a reading a
        real arm can give, so it is rejected (an absurd value would otherwise wind up the
        PD's velocity filter for many samples).
    speed : (n,) ndarray [rad/s]
        Largest plausible ``|velocity|``; zeros or non-finite entries mean no bound.
    margin : float [rad]

    Notes
    -----
    Stamps may repeat (the simulated plant resends an unanswered sample) but never go
    backwards: a stamp older than the last admitted one is rejected, across trials too,
    since every trial's grid starts after the previous one ends.
    """

    def __init__(self, joints: Sequence[str], lower: FloatArray, upper: FloatArray,
                 speed: FloatArray, margin: float = 0.5) -> None:
        self.jmap = JointMap(joints)
        self.lo = np.asarray(lower, dtype=np.float64) - margin
        self.hi = np.asarray(upper, dtype=np.float64) + margin
        sp = np.asarray(speed, dtype=np.float64)
        self.speed = np.where(np.isfinite(sp) & (sp > 0), sp, np.inf)
        self.last_ns = -1

    def take(self, msg: JointSample, velocity: bool = True
             ) -> tuple[int, FloatArray, FloatArray | None]:
        """``(stamp [ns], q (n,) [rad], v (n,) [rad/s] or None)`` of an admissible sample.

        Raises
        ------
        IlcShapeError
            A configured joint is missing, or a field's length differs from the names'.
        IlcValueError
            Non-finite or implausible values, or a stamp older than the last admitted one.
        """
        ns = msg.ns
        if ns < self.last_ns:
            raise IlcValueError(f"stamp {ns} ns is older than the last sample's "
                                f"{self.last_ns} ns")
        q = self.jmap.take(msg.name, msg.position, "position")
        if np.any(q < self.lo) or np.any(q > self.hi):
            raise IlcValueError(f"position {np.array2string(q, precision=3)} rad outside "
                                f"the joint limits by more than the margin")
        # Every field present is checked, used or not: a message with inf in a field
        # this node ignores is still a malformed message.
        v = None
        if velocity or len(msg.velocity):
            v = self.jmap.take(msg.name, msg.velocity, "velocity")
            if np.any(np.abs(v) > self.speed):
                raise IlcValueError(f"velocity {np.array2string(v, precision=3)} rad/s "
                                    f"beyond the plausible {self.speed}")
        if len(msg.effort):
            self.jmap.take(msg.name, msg.effort, "effort")
        self.last_ns = ns
        return ns, q, v if velocity else None


def check_reference(cfg: Config, joints: Sequence[str], lower: FloatArray,
                    upper: FloatArray, traj: Trajectory, ref_q: FloatArray, rate: float
                    ) -> None:
    """Reject a trajectory that leaves the joint limits anywhere, not only in this trial.

    Whether a configuration is valid must not depend on the trial length (a short
    ``--duration`` smoke run would otherwise accept a sine that hits a limit later):
    a sine is checked over its whole swing ``offset ± |amplitude|``, a sampled
    trajectory over the whole time span of its file, both together with the trial's
    samples ``ref_q`` (N, n) [rad], and a run-up's first pose on its own.

    Parameters
    ----------
    cfg : dict
        The configuration (``trajectory``, ``trial.run_up``, ``safety.limit_margin``).
    joints : sequence of str
    lower, upper : (n,) ndarray [rad]
        The model's joint limits.
    traj : Trajectory
    ref_q : (N, n) ndarray [rad]
    rate : float [Hz]
        The control rate a sampled trajectory is checked at.

    Raises
    ------
    IlcConfigError
        Naming the key to change.
    """
    tr = cfg.trajectory
    key = "trajectory.amplitude" if tr.kind == "sine" else "trajectory.file"
    # The abort envelope's margin counts: a reference inside it would abort every trial.
    margin = cfg.safety.limit_margin
    lo, hi = lower + margin, upper - margin
    if isinstance(traj, RunUp):
        pre = traj.start
        for j, name in enumerate(joints):
            if not lo[j] <= pre[j] <= hi[j]:
                raise IlcConfigError(
                    "trial.run_up", cfg.trial.run_up,
                    f"{name} would start its run-up at {pre[j]:.4f} rad, outside its "
                    f"limits less safety.limit_margin [{lo[j]:.4f}, {hi[j]:.4f}] rad")
        traj = traj.inner
    qmin, qmax = ref_q.min(axis=0), ref_q.max(axis=0)
    if isinstance(traj, SineTrajectory):
        swing = np.abs(traj.amplitude)
        qmin = np.minimum(qmin, traj.offset - swing)
        qmax = np.maximum(qmax, traj.offset + swing)
    elif isinstance(traj, SampledTrajectory):
        span = traj.t1 - traj.t0
        t = np.linspace(traj.t0, traj.t1, max(2, round(span * rate) + 1))
        q_all = traj.evaluate(t)[0]
        qmin = np.minimum(qmin, q_all.min(axis=0))
        qmax = np.maximum(qmax, q_all.max(axis=0))
    for j, name in enumerate(joints):
        if qmin[j] < lo[j] or qmax[j] > hi[j]:
            raise IlcConfigError(
                key, getattr(tr, key.split(".")[1]),
                f"{name} reaches [{qmin[j]:.4f}, {qmax[j]:.4f}] rad, outside its limits "
                f"less safety.limit_margin [{lo[j]:.4f}, {hi[j]:.4f}] rad",
            )
