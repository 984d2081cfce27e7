"""Iteration manager: runs trials 0..N, scores them, owns and stores the ILC memory.

Per trial k: publish the reference (stamp = trial start) and the memory to play, announce
``prepare`` until the controllers are ``ready``, reset the plant, ``start``, collect the
true (sim) or measured (hardware) positions, ``end`` with the RMSE, let the monitor
decide, take the ILC node's update from ``/ilc/feedforward_next``, store everything under
``manager.out_dir`` (atomically) and go on. Nothing here computes control: the RMSE,
monitor and reference come from the core.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import topics
from ilc_ros.core.config import SCHEMA
from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.experiment import Experiment
from ilc_ros.core.homing import HardwarePhase
from ilc_ros.core.learning import MemoryBook
from ilc_ros.core.metrics import score
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode, run
from ilc_ros.summary import RunSummary, load_memory, resume_point, save_memory
from ilc_ros.transport.cdr import NS
from ilc_ros.transport.messages import (
    array_crc,
    feedforward_from_msg,
    feedforward_msg,
    ns_time,
    reference_msg,
)
from ilc_ros.transport.protocol import (
    Abort,
    End,
    Event,
    Fault,
    PlantDone,
    Prepare,
    Ready,
    Recorded,
    Shutdown,
    Start,
    Started,
    parse_event,
)

CONTROLLERS = ("id_controller", "pd_controller", "ilc_controller")
RESEND = 1.0  # s between repeats of an unanswered prepare/start/end (volatile events)
RECORD_TIMEOUT = 30.0  # s for the recorder to close a trial's bag (it waits 10 s at most)


class IterationManagerNode(IlcNode):
    """The experiment of every config section, written to ``manager.out_dir``."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("iteration_manager", [s for s in SCHEMA if s != "robot"], **kwargs)
        out = self.declare_parameter("manager.out_dir", "", ParameterDescriptor(
            description="run directory: summary.json, memory/ (required)")).value
        if not out:
            raise IlcConfigError("manager.out_dir", out, "a run directory is required")
        self.wait_recorder = bool(self.declare_parameter(
            "manager.wait_recorder", False, ParameterDescriptor(
                description="wait for the recorder's 'recorded' event after each trial")).value)
        self.out = Path(str(out))
        resume = bool(self.declare_parameter("manager.resume", False, ParameterDescriptor(
            description="continue the run in out_dir from its last complete trial")).value)
        self.needed = set(CONTROLLERS) | ({"bag_recorder"} if self.wait_recorder else set())
        self.cfg["config_dir"] = str(Path.cwd())
        self.exp = Experiment(self.cfg)
        self.iterations = int(self.cfg["trial"]["iterations"])
        self.book = MemoryBook(self.exp.make_monitor(), self.exp.zero_memory())
        self.summary = RunSummary(self.out, self.mode, self.cfg, duration=self.exp.duration,
                                  iterations=self.iterations)
        self.ref_msg = reference_msg(self.exp.knots, self.joints, 0)
        self.k = 0
        self.state = "idle"
        self.since = time.monotonic()
        self.last_send = 0.0
        self.ready: set[str] = set()
        self.start_ns = 0
        self.q = np.full_like(self.book.memory, np.nan)
        self.t_wall = 0.0
        self.rt_stats: dict[str, object] = {}
        self.guard = self.state_guard(self.exp.model)
        self.abort_reason: str | None = None
        self.ref_pub = self.create_publisher(JointTrajectory, topics.REFERENCE, LATCHED_QOS)
        self.ff_pub = self.create_publisher(Float64MultiArray, topics.FEEDFORWARD, LATCHED_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)
        self.create_subscription(Float64MultiArray, topics.FEEDFORWARD_NEXT, self.on_next,
                                 LATCHED_QOS)
        if self.mode == "hardware":
            self.create_subscription(JointState, topics.JOINT_STATES, self.on_sample, STATE_QOS)
        else:
            self.create_subscription(Float64MultiArray, topics.TRUE_TRAJECTORY,
                                     self.on_true_trajectory, LATCHED_QOS)
        self.plant_done = self.got_truth = self.plant_started = False
        self.hw = HardwarePhase(self.exp, self.cfg)
        self.phase_n, self.phase_crc = self.exp.n_samples, 0
        self.phase_ref, self.ref_sent = self.ref_msg, 0.0
        self.reset_cli = self.create_client(Trigger, topics.RESET_SERVICE)
        self.create_timer(0.05, self.tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        if resume:
            self.resume()
        else:
            save_memory(self.out, 0, self.book.memory)
        self.get_logger().info(f"{self.iterations + 1} trials of {self.exp.duration:g} s; "
                               f"run directory {self.out}; starting at trial {self.k}")

    def resume(self) -> None:
        """Pick up after a crash: completed trials, monitor state and the next memory.

        Trial k is complete when summary.json holds it and the memory for trial k + 1 is
        stored (it is written as soon as the update is in); otherwise trial k runs again.
        """
        try:
            k, done = resume_point(self.out)
        except (OSError, ValueError, KeyError) as exc:
            raise IlcConfigError("manager.resume", str(self.out), f"no run to resume: {exc}") \
                from exc
        monitor = self.book.monitor
        for t in done:
            if t["status"] != "aborted":  # as in the run: aborted trials are not judged
                monitor.observe(int(t["index"]), np.asarray(t["rmse"]))
        if k:
            self.book.memory = load_memory(self.out, k)
        if monitor.best_trial >= 0:
            self.book.best = load_memory(self.out, monitor.best_trial)
        self.summary.resume_from(done)
        if self.mode == "lockstep" and k:  # the same simulated clock as an unbroken run
            for _ in range(k):
                self.start_ns = self.next_sim_start()
        self.k = k

    def next_sim_start(self) -> int:
        """Lockstep: the next trial's start [ns], a whole second 1 s after this one's end."""
        end = self.start_ns + self.exp.n_samples * self.exp.period_ns
        return (math.ceil(end / NS) + 1) * NS

    # -- state machine --------------------------------------------------------------------
    def goto(self, state: str) -> None:
        self.state, self.since, self.last_send = state, time.monotonic(), 0.0

    def tick(self) -> None:
        now = time.monotonic()
        if self.state == "idle":
            self.prepare()
        elif self.state == "preparing":
            needed = set(CONTROLLERS) if self.hw.homing else self.needed
            if self.ready >= needed:
                self.reset_plant() if self.mode != "hardware" else self.start()
            elif now - self.since > self.cfg["graph"]["ready_timeout"]:
                missing = sorted(needed - self.ready)
                self.fail(f"trial {self.k}: no 'ready' from {missing} within "
                          f"graph.ready_timeout = {self.cfg['graph']['ready_timeout']:g} s")
            elif now - self.last_send > RESEND:
                self.send_prepare()
        elif self.state == "running" and now - self.last_send > RESEND and \
                self.mode != "hardware" and not self.plant_started:
            self.send(Start(self.k, start_ns=self.start_ns, n_samples=self.phase_n,
                            period_ns=self.exp.period_ns))
        elif self.state == "learning" and now - self.last_send > 3 * RESEND:
            self.send(End(self.k, status="learning", resend=True))
        elif self.state == "recording" and now - self.since > RECORD_TIMEOUT:
            self.fail(f"trial {self.k}: the recorder did not close its bag within "
                      f"{RECORD_TIMEOUT:g} s")
        elif self.state == "closing" and now - self.since > 0.5:
            self.finish(0)

    def send_prepare(self) -> None:
        self.send(Prepare(self.k, start_ns=self.start_ns, n_samples=self.phase_n,
                          period_ns=self.exp.period_ns, feedforward_crc=self.phase_crc,
                          homing=self.hw.homing))

    def send(self, ev: Event) -> None:
        self.events.publish(ev.to_msg())
        self.last_send = time.monotonic()

    def prepare(self) -> None:
        self.abort_reason = None
        if self.mode == "hardware" and not self.hw.homed:
            self.prepare_homing()
            return
        self.hw.homing = False
        if self.mode == "hardware":
            if self.hw.latest is None:
                return
            self.start_ns = self.hw.latest[0] + round(self.cfg["hardware"]["start_lead"] * NS)
        elif self.mode == "realtime":
            self.start_ns = time.time_ns() + round(self.cfg["graph"]["realtime_lead"] * NS)
        else:
            self.start_ns = self.next_sim_start()
        self.ref_msg.header.stamp = ns_time(self.start_ns)
        self.publish_phase(self.ref_msg, self.book.memory)
        self.ready.clear()
        self.q[:] = np.nan
        self.plant_done = self.got_truth = self.plant_started = False
        self.goto("preparing")

    def publish_phase(self, ref: JointTrajectory, memory: np.ndarray) -> None:
        self.phase_ref, self.ref_sent = ref, time.monotonic()
        self.ref_pub.publish(ref)
        self.ff_pub.publish(feedforward_msg(memory))
        self.phase_n, self.phase_crc = memory.shape[0], array_crc(memory)

    def prepare_homing(self) -> None:
        """Hardware: a quintic move to q_d(0) and a hold, run as a trial (A2)."""
        plan = self.hw.plan_homing()
        if plan is None:
            if time.monotonic() - self.since > self.cfg["graph"]["ready_timeout"]:
                self.fail(f"no {topics.JOINT_STATES} from the arm: cannot home it")
            return
        if self.hw.attempts > 3:
            self.fail(f"trial {self.k}: the arm did not settle at q_d(0) in 3 homing moves")
            return
        knots, _ = plan
        self.start_ns = self.hw.latest[0] + round(  # type: ignore[index]
            self.cfg["hardware"]["start_lead"] * NS)
        self.publish_phase(reference_msg(knots, self.joints, self.start_ns),
                           self.hw.homing_feedforward(self.book.memory[0]))
        self.ready.clear()
        self.goto("preparing")

    def reset_plant(self) -> None:
        if not self.reset_cli.service_is_ready():
            return
        self.goto("resetting")
        self.reset_cli.call_async(Trigger.Request()).add_done_callback(self.on_reset_done)

    def on_reset_done(self, fut: object) -> None:
        resp = fut.result()  # type: ignore[attr-defined]
        if resp is None or not resp.success:
            self.get_logger().warn(f"plant reset refused: {getattr(resp, 'message', '')}",
                                   throttle_duration_sec=1.0)
            if time.monotonic() - self.ref_sent > 1.0:
                # The controllers may all be ready before the plant's subscriptions
                # matched: it then missed the (volatile) 'prepare', which is not resent
                # once everyone else is ready, and maybe the reference. Send both again.
                self.ref_pub.publish(self.phase_ref)
                self.send_prepare()
                self.ref_sent = time.monotonic()
            self.goto("preparing")
            return
        self.start()

    def start(self) -> None:
        self.t_wall = time.perf_counter()
        self.goto("running")
        self.send(Start(self.k, start_ns=self.start_ns, n_samples=self.phase_n,
                        period_ns=self.exp.period_ns))

    def on_sample(self, msg: JointState) -> None:
        """Hardware: homing progress, and the samples a trial is scored on."""
        if (state := self.admit_state(self.guard, msg)) is None:
            return
        ns, q, v = state
        if self.hw.latest is not None and ns <= self.hw.latest[0]:
            return  # a repeated stamp: nothing new
        self.hw.latest = (ns, q, v)
        if self.state != "running" or ns < self.start_ns:
            return
        if self.hw.homing:
            verdict = self.hw.homing_sample((ns - self.start_ns) * 1e-9, q, v)
            if verdict != "moving":
                self.send(End(self.k, status="homing", settled=verdict == "settled"))
                err, speed = self.hw.settle.worst(q, v)
                self.get_logger().info(f"trial {self.k}: homing {verdict} (error {err:.4f} "
                                       f"rad, speed {speed:.4f} rad/s)")
                self.hw.homed = verdict == "settled"
                self.goto("idle")
            return
        self.hw.samples.append((ns, q))
        if ns - self.start_ns >= (self.exp.n_samples - 1) * self.exp.period_ns:
            self.end_trial()

    def on_true_trajectory(self, msg: Float64MultiArray) -> None:
        if self.state != "running":
            return
        try:
            q = feedforward_from_msg(msg)
        except IlcError as exc:
            self.get_logger().warn(f"bad true trajectory: {exc}")
            return
        if q.shape == self.q.shape:
            self.q[:] = q
            self.got_truth = True
            if self.plant_done:
                self.end_trial()

    def on_event(self, msg: String) -> None:
        ev = parse_event(msg)
        if isinstance(ev, Ready) and ev.trial == self.k and self.state == "preparing":
            self.ready.add(ev.node)
        elif isinstance(ev, Started) and ev.trial == self.k:
            self.plant_started = True
        elif isinstance(ev, PlantDone) and ev.trial == self.k and self.state == "running":
            self.rt_stats = dict(ev.stats)
            self.plant_done = True
            if ev.status == "aborted" and self.abort_reason is None:
                self.abort_reason = "the plant ended the trial early"
            if self.got_truth or self.mode == "hardware":
                self.end_trial()
        elif isinstance(ev, Abort | Fault) and ev.source and self.state == "running" \
                and not self.hw.homing and self.abort_reason is None \
                and (isinstance(ev, Fault) or ev.trial == self.k):
            self.on_abort(ev)
        elif isinstance(ev, Recorded) and ev.trial == self.k and self.state == "recording":
            self.next_trial()

    def end_trial(self) -> None:
        r, max_err, count = self.hw.score(self.start_ns) if self.mode == "hardware" \
            else score(self.exp.ref.q, self.q)
        if not count:
            self.fail(f"trial {self.k}: no samples were received")
            return
        extra: dict[str, object] = dict(self.rt_stats)
        if self.abort_reason is not None:
            extra["abort_reason"] = self.abort_reason
        decision = self.book.judge(self.k, r, aborted=self.abort_reason is not None)
        self.summary.add_trial(
            self.k, r, decision.status, max_error=max_err, samples=count,
            wall_s=round(time.perf_counter() - self.t_wall, 3), **extra)
        self.get_logger().info(f"trial {self.k}/{self.iterations} rmse "
                               f"{np.array2string(r, precision=5)} rad {decision.status}")
        self.goto("learning")
        self.send(End(self.k, status=decision.status, rmse=r.tolist(), samples=count))
        if self.abort_reason is not None:
            self.advance(None)  # the ILC node does not update after an aborted trial

    def on_abort(self, ev: Abort | Fault) -> None:
        """A trip of the safety envelope (``abort``) or a dead contributor (``fault``)."""
        # A fault aborts the trial but not the run: a stalled node that recovers answers
        # the next 'prepare'; a dead one does not, and the runner, which sees the process
        # die, names it and stops the graph.
        self.abort_reason = f"{ev.source}: {ev.reason}"
        if isinstance(ev, Fault):
            self.abort_reason += f" (silent {ev.silent_ms:.1f} ms)"
        self.get_logger().error(f"trial {self.k} aborted by {self.abort_reason}; "
                                "the mixer holds the arm")
        if self.mode == "hardware":
            self.end_trial()
        else:  # the simulated plant ends its trial; the recorder closes the bag
            self.send(Abort(self.k, reason=self.abort_reason))

    def on_next(self, msg: Float64MultiArray) -> None:
        if self.state != "learning":
            return
        try:
            nxt = feedforward_from_msg(msg)
        except IlcError as exc:
            self.fail(f"bad /ilc/feedforward_next: {exc}")
            return
        if nxt.shape != self.book.memory.shape:
            return
        self.advance(nxt)

    def advance(self, update: np.ndarray | None) -> None:
        """Settle the next trial's memory (``update``: the ILC node's), store it, go on."""
        memory = self.book.advance(update)
        if self.k < self.iterations:  # stored now: what --resume continues from
            save_memory(self.out, self.k + 1, memory)
        if self.wait_recorder:
            self.goto("recording")
        else:
            self.next_trial()

    def next_trial(self) -> None:
        if self.k >= self.iterations:
            self.summary.write(finished=True)
            self.send(Shutdown(self.k))
            self.goto("closing")
            return
        self.k += 1
        self.hw.homed, self.hw.attempts = False, 0
        self.goto("idle")

    def fail(self, reason: str) -> None:
        self.get_logger().fatal(reason)
        self.summary.write(finished=False, error=reason)
        self.send(Abort(self.k, reason=reason))
        self.send(Shutdown(self.k))
        self.finish(1)


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros iteration_manager_node``."""
    run(IterationManagerNode)
