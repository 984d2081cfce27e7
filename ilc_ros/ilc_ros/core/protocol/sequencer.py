"""The trial protocol the iteration manager runs: an Enum state machine, clock passed in.

Per trial k: publish the reference (stamp = trial start) and the memory to play, announce
``prepare`` until the controllers are ``ready``, reset the simulated plant, ``start``,
collect the true (sim) or measured (hardware) positions, ``end`` with the RMSE, let the
monitor decide, take the ILC node's update, store it and go on. A real arm is homed to
q_d(0) first (:class:`~ilc_ros.core.protocol.homing.HardwarePhase`), as a phase of its own.

Typed events and inputs come in through the ``on_*`` methods and :meth:`Sequencer.tick`;
what the node must do comes out as actions (:mod:`ilc_ros.core.protocol.actions`), in order.
The run's files are written through the :class:`~ilc_ros.core.protocol.actions.RunStore` passed in.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ilc_ros.core.checks import FloatArray, array_crc
from ilc_ros.core.config import Config
from ilc_ros.core.laws.learning import MemoryBook
from ilc_ros.core.metrics import score
from ilc_ros.core.protocol import actions as act
from ilc_ros.core.protocol import events as evt
from ilc_ros.core.protocol.actions import Action, Clock, RunStore, State
from ilc_ros.core.protocol.homing import HardwarePhase
from ilc_ros.core.protocol.limits import RECORD_TIMEOUT, RESEND
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.core.trajectory import Knots

#: A ``fault`` whose reason starts so is the mixer's brake: the run stops.
BRAKED = "brake"

__all__ = ["Sequencer", "CONTROLLERS", "FOLLOWERS"]

NS = 1_000_000_000
CONTROLLERS = ("id_controller", "pd_controller", "ilc_controller")
#: Who must answer 'ready' (the recorder too, when waited for), once its per-sample topics
#: are connected (core.trial.unmatched); the mixer's commands close the loop.
FOLLOWERS = (*CONTROLLERS, "effort_mixer")


class Sequencer:
    """The iteration manager's rules.

    Parameters
    ----------
    exp : Experiment
    cfg : dict
        The validated configuration (``graph``, ``hardware``, ``trial``).
    mode : str
        ``lockstep``, ``realtime`` or ``hardware``.
    store : RunStore
    clock : Clock
    wait_recorder : bool
        Wait for the recorder's ``ready`` and ``recorded`` too.
    """

    def __init__(self, exp: Experiment, cfg: Config, mode: str, store: RunStore,
                 clock: Clock, wait_recorder: bool = False) -> None:
        self.exp, self.cfg, self.mode, self.store, self.clock = exp, cfg, mode, store, clock
        self.wait_recorder = wait_recorder
        self.needed = set(FOLLOWERS) | ({"bag_recorder"} if wait_recorder else set())
        self.iterations = cfg.trial.iterations
        self.book = MemoryBook(exp.make_monitor(), exp.zero_memory())
        self.hw = HardwarePhase(exp, cfg)
        self.k = 0
        self.state = State.IDLE
        self.since = clock.monotonic()
        self.last_send = self.ref_sent = self.t_wall = 0.0
        self.ready: set[str] = set()
        self.start_ns = 0
        self.q = np.full_like(self.book.memory, np.nan)
        self.rt_stats: dict[str, Any] = {}
        self.abort_reason: str | None = None
        #: what went wrong on the way, though the run went on: the run exits non-zero
        self.incidents: list[str] = []
        self.plant_done = self.got_truth = self.plant_started = False
        self.phase_n, self.phase_crc = exp.n_samples, 0
        self.out: list[Action] = []

    # -- set-up ----------------------------------------------------------------------
    def begin(self) -> list[Action]:
        """A fresh run: trial 0's memory is stored."""
        self.store.save_memory(0, self.book.memory)
        return self._take()

    def resume(self, k: int, done: list[dict[str, Any]],
               load: Callable[[int], FloatArray]) -> None:
        """Continue a run at trial ``k`` after the completed trials ``done`` (summary entries);
        ``load(j)`` reads trial j's stored memory. Monitor state and the simulated clock
        are those of an unbroken run."""
        for t in done:
            if t["status"] != "aborted":  # as in the run: aborted trials are not judged
                self.book.monitor.observe(int(t["index"]), np.asarray(t["rmse"]))
        if k:
            self.book.memory = load(k)
        if self.book.monitor.best_trial >= 0:
            self.book.best = load(self.book.monitor.best_trial)
        if self.mode == "lockstep":
            for _ in range(k):
                self.start_ns = self.next_sim_start()
        self.k = k

    def next_sim_start(self) -> int:
        """Lockstep: the next trial's start [ns], a whole second 1 s after this one's end."""
        end = self.start_ns + self.exp.n_samples * self.exp.period_ns
        return (math.ceil(end / NS) + 1) * NS

    # -- inputs ------------------------------------------------------------------------
    def tick(self, can_reset: bool = True) -> list[Action]:
        """The periodic check (every 50 ms); ``can_reset``: the reset service is up."""
        now, s = self.clock.monotonic(), self.state
        if s is State.IDLE:
            self._prepare()
        elif s is State.PREPARING:
            needed = set(FOLLOWERS) if self.hw.homing else self.needed
            if self.ready >= needed:
                if (late := self.hw.late(self.k, self.start_ns)) is not None:  # hardware
                    self.out.append(act.Log("warn", f"{late}: announced again, later"))
                    self._prepare()
                elif self.mode == "hardware":
                    self._start()
                elif can_reset:
                    self._goto(State.RESETTING)
                    self.out.append(act.CallReset())
            elif now - self.since > self.cfg.graph.ready_timeout:
                timeout = self.cfg.graph.ready_timeout
                self._fail(f"trial {self.k}: no 'ready' from {sorted(needed - self.ready)} "
                           f"within graph.ready_timeout = {timeout:g} s")
            elif now - self.last_send > RESEND:
                self._send_prepare()
        elif s is State.RUNNING and now - self.last_send > RESEND and \
                self.mode != "hardware" and not self.plant_started:
            self._send(self._start_event())
        elif s is State.LEARNING and now - self.last_send > 3 * RESEND:
            self._send(evt.End(self.k, status="learning", resend=True))
        elif s is State.RECORDING and now - self.since > RECORD_TIMEOUT:
            self._fail(f"trial {self.k}: the recorder did not close its bag within "
                       f"{RECORD_TIMEOUT:g} s")
        elif s is State.CLOSING and now - self.since > 0.5:
            self._goto(State.DONE)
            self.out.append(act.Finish(0))
        return self._take()

    def on_event(self, ev: evt.Event) -> list[Action]:
        """A trial event from another node."""
        k, s = self.k, self.state
        if isinstance(ev, evt.Ready) and ev.trial == k and s is State.PREPARING:
            self.ready.add(ev.node)
        elif isinstance(ev, evt.Started) and ev.trial == k:
            self.plant_started = True
        elif isinstance(ev, evt.PlantDone) and ev.trial == k and s is State.RUNNING:
            self.rt_stats = dict(ev.stats)
            self.plant_done = True
            if ev.status == "aborted" and self.abort_reason is None:
                self.abort_reason = "the plant ended the trial early"
            if self.got_truth or self.mode == "hardware":
                self._end_trial()
        elif isinstance(ev, evt.Fault) and (ev.reason or "").startswith(BRAKED) \
                and s is not State.DONE:
            self._braked(ev.reason or "")
        elif isinstance(ev, evt.Fault) and ev.source == "bag_recorder" and self.wait_recorder \
                and s is not State.DONE and s is not State.CLOSING:
            self._fail(ev.reason or "the recorder stopped")  # its line names the cause
        elif isinstance(ev, evt.Abort | evt.Fault) and ev.source and s is State.RUNNING \
                and not self.hw.homing and self.abort_reason is None \
                and (isinstance(ev, evt.Fault) or ev.trial == k):
            self._abort(ev)
        elif isinstance(ev, evt.Recorded) and ev.trial == k and s is State.RECORDING:
            self._next_trial()
        return self._take()

    def on_reset(self, success: bool, message: str) -> list[Action]:
        """The plant's answer to :class:`CallReset`."""
        if not success:
            self.out.append(act.Log("warn", f"plant reset refused: {message}"))
            now = self.clock.monotonic()
            if now - self.ref_sent > 1.0:
                # All may be ready before the plant matched: it then missed the (volatile,
                # not resent) 'prepare', and maybe the reference. Send both again.
                self.out.append(act.ResendReference())
                self._send_prepare()
                self.ref_sent = now
            self._goto(State.PREPARING)
        else:
            self._start()
        return self._take()

    def on_truth(self, q: FloatArray) -> list[Action]:
        """Simulation: the trial's true positions (N, n) [rad], NaN rows never run."""
        if self.state is State.RUNNING and q.shape == self.q.shape:
            self.q[:] = q
            self.got_truth = True
            if self.plant_done:
                self._end_trial()
        return self._take()

    def on_sample(self, ns: int, q: FloatArray, v: FloatArray) -> list[Action]:
        """Hardware: an admitted sample (homing progress, and what a trial is scored on)."""
        if not self.hw.observe(ns, q, v) or self.state is not State.RUNNING \
                or ns < self.start_ns:
            return self._take()
        if self.hw.homing:
            verdict = self.hw.homing_sample((ns - self.start_ns) * 1e-9, q, v)
            if verdict != "moving":
                self._send(evt.End(self.k, status="homing", settled=verdict == "settled"))
                err, speed = self.hw.settle.worst(q, v)
                self.out.append(act.Log("info", f"trial {self.k}: homing {verdict} (error "
                                            f"{err:.4f} rad, speed {speed:.4f} rad/s)"))

                self.hw.end_homing(verdict == "settled")
                self._goto(State.IDLE)
        else:
            self.hw.record(ns, q)
            if ns - self.start_ns >= (self.exp.n_samples - 1) * self.exp.period_ns:
                self._end_trial()
        return self._take()

    def on_update(self, update: FloatArray) -> list[Action]:
        """The ILC node's update (the next trial's memory, (N, n) [N·m])."""
        if self.state is State.LEARNING and update.shape == self.book.memory.shape:
            self._advance(update)
        return self._take()

    def on_bad_update(self, why: str) -> list[Action]:
        """An update that cannot be read: the run fails (while one is awaited)."""
        if self.state is State.LEARNING:
            self._fail(f"bad /ilc/feedforward_next: {why}")
        return self._take()

    # -- the protocol ------------------------------------------------------------------
    def _take(self) -> list[Action]:
        out, self.out = self.out, []
        return out

    def _goto(self, state: State) -> None:
        self.state, self.since, self.last_send = state, self.clock.monotonic(), 0.0

    def _send(self, ev: evt.Event) -> None:
        self.out.append(act.Send(ev))
        self.last_send = self.clock.monotonic()

    def _start_event(self) -> evt.Start:
        return evt.Start(self.k, start_ns=self.start_ns, n_samples=self.phase_n,
                     period_ns=self.exp.period_ns)

    def _send_prepare(self) -> None:
        self._send(evt.Prepare(self.k, start_ns=self.start_ns, n_samples=self.phase_n,
                           period_ns=self.exp.period_ns, feedforward_crc=self.phase_crc,
                           homing=self.hw.homing))

    def _publish_phase(self, knots: Knots, memory: FloatArray) -> None:
        self.ref_sent = self.clock.monotonic()
        self.out.append(act.PublishPhase(self.start_ns, knots, memory))
        self.phase_n, self.phase_crc = memory.shape[0], array_crc(memory)
        self.ready.clear()

    def _lead_ns(self, key: str, section: str = "hardware") -> int:
        return round(float(getattr(getattr(self.cfg, section), key)) * NS)

    def _prepare(self) -> None:
        self.abort_reason = None
        if self.mode == "hardware" and (why := self.hw.gave_up(self.k)) is not None:
            self._fail(why)
            return
        if self.mode == "hardware" and not self.hw.homed:
            self._prepare_homing()
            return
        self.hw.begin_trial()
        if self.mode == "hardware":
            if self.hw.latest is None:
                return
            self.start_ns = self.hw.next_start_ns()
        elif self.mode == "realtime":
            self.start_ns = self.clock.wall_ns() + self._lead_ns("realtime_lead", "graph")
        else:
            self.start_ns = self.next_sim_start()
        self._publish_phase(self.exp.knots, self.book.memory)
        self.q[:] = np.nan
        self.plant_done = self.got_truth = self.plant_started = False
        self._goto(State.PREPARING)

    def _prepare_homing(self) -> None:
        """Hardware: a quintic move to q_d(0) and a hold, run as a phase of its own (the reset)."""
        plan = self.hw.plan_homing()
        if plan is None:
            if self.clock.monotonic() - self.since > self.cfg.graph.ready_timeout:
                self._fail("no /joint_states from the arm: cannot home it")
            return
        self.start_ns = self.hw.next_start_ns()
        self._publish_phase(plan[0], self.hw.homing_feedforward())
        self._goto(State.PREPARING)

    def _start(self) -> None:
        self.t_wall = self.clock.perf()
        self._goto(State.RUNNING)
        self._send(self._start_event())

    def _end_trial(self) -> None:
        r, max_err, count = self.hw.score(self.start_ns) if self.mode == "hardware" \
            else score(self.exp.ref.q, self.q, self.exp.scored_from)
        if not count:
            self._fail(f"trial {self.k}: no samples were received")
            return
        extra: dict[str, Any] = dict(self.rt_stats)
        if self.abort_reason is not None:
            extra["abort_reason"] = self.abort_reason
        decision = self.book.judge(self.k, r, aborted=self.abort_reason is not None)
        self.store.add_trial(self.k, r, decision.status, max_error=max_err, samples=count,
                             wall_s=round(self.clock.perf() - self.t_wall, 3), **extra)
        self.out.append(act.Log("info", f"trial {self.k}/{self.iterations} rmse "
                                    f"{np.array2string(r, precision=5)} rad {decision.status}"))
        self._goto(State.LEARNING)
        self._send(evt.End(self.k, status=decision.status, rmse=r.tolist(), samples=count))
        if self.abort_reason is not None:
            self._advance(None)  # the ILC node does not update after an aborted trial

    def _abort(self, ev: evt.Abort | evt.Fault) -> None:
        """A trip of the safety envelope (``abort``) or a dead contributor (``fault``)."""
        # A fault aborts the trial, not the run: a stalled node that recovers answers the
        # next 'prepare'; a dead one does not, and the runner names it and stops the graph.
        self.abort_reason = f"{ev.source}: {ev.reason}"
        if isinstance(ev, evt.Fault):
            self.abort_reason += f" (silent {ev.silent_ms:.1f} ms)"
        self.incidents.append(f"trial {self.k} aborted by {self.abort_reason}")
        self.out.append(act.Log("error", f"trial {self.k} aborted by {self.abort_reason}; "
                                     "the mixer holds the arm"))
        if self.mode == "hardware":
            self._end_trial()
        else:  # the simulated plant ends its trial; the recorder closes the bag
            self._send(evt.Abort(self.k, reason=self.abort_reason))

    def _advance(self, update: FloatArray | None) -> None:
        """Settle the next trial's memory (``update``: the ILC node's), store it, go on."""
        memory = self.book.advance(update)
        if self.k < self.iterations:  # stored now: what a resumed run continues from
            self.store.save_memory(self.k + 1, memory)
        if self.wait_recorder:
            self._goto(State.RECORDING)
        else:
            self._next_trial()

    def _next_trial(self) -> None:
        if self.k >= self.iterations:
            self.store.write(finished=True, incidents=self.incidents)
            self._send(evt.Shutdown(self.k))
            self._goto(State.CLOSING)
            return
        self.k += 1
        self.hw.next_trial()
        self._goto(State.IDLE)

    def _braked(self, reason: str) -> None:
        """The mixer braked the arm (a loop not closed in time, a joint at its limit): the
        running trial is aborted and the run stops, since the brake holds for the rest of it."""
        cause = f"the arm was braked: {reason[len(BRAKED):].lstrip(': ')}"
        if self.state is State.RUNNING and self.mode == "hardware" and not self.hw.homing:
            r, max_err, count = self.hw.score(self.start_ns)
            if count:
                self.store.add_trial(self.k, r, "aborted", max_error=max_err, samples=count,
                                     abort_reason=cause,
                                     wall_s=round(self.clock.perf() - self.t_wall, 3))
        self._fail(cause)

    def _fail(self, reason: str) -> None:
        self.out.append(act.Log("fatal", reason))
        self.store.write(finished=False, error=reason, incidents=self.incidents)
        self._send(evt.Abort(self.k, reason=reason))
        self._send(evt.Shutdown(self.k))
        self._goto(State.DONE)
        self.out.append(act.Finish(1))
