"""Simulated arm: the core plant behind ``/joint_states`` and ``/effort_controller/commands``.

lockstep
    Publishes ``/clock`` and sample ``i``, then integrates only once the command for
    sample ``i`` has arrived (the mixer sends exactly one per sample); no command
    within ``graph.step_timeout`` is a fatal error.
realtime
    A 1 kHz wall-clock loop: each tick publishes the next sample, the last period
    integrated under the latest command (zero-order hold; ahead of the tick once the
    command for the sample is in). It measures how many commands arrived in time and the
    period jitter. A tick late by whole periods (a stall of the process or the machine)
    integrates the periods it missed under the held command and publishes only the
    current sample: the arm moved on meanwhile, and the missed samples count as late.
    The rule is :class:`ilc_ros.core.timing.HoldStepper`.

The reset service ``/sim_plant/reset`` (std_srvs/Trigger) puts the arm at the trial's
q_d(0), q̇_d(0) (assumption A2). At a trial's end ``/sim/true_trajectory`` carries the true
positions of all its samples, which the manager scores (one message, not one per sample
on the critical path).
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import topics
from ilc_ros.core.checks import FloatArray, as_vector
from ilc_ros.core.errors import IlcConfigError, IlcError, IlcValueError
from ilc_ros.core.experiment import build_model, build_plant
from ilc_ros.core.timing import HoldStepper
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode, run
from ilc_ros.transport.cdr import NS, JointStateWriter, cdr_stamp_ns, parse_float64_array
from ilc_ros.transport.messages import feedforward_msg, reference_table, stamp_ns
from ilc_ros.transport.protocol import (
    Abort,
    PlantDone,
    Prepare,
    Shutdown,
    Start,
    Started,
    parse_event,
)


class SimPlantNode(IlcNode):
    """The plant of ``plant.*`` at ``trial.rate``."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("sim_plant", ["plant", "trial", "graph", "seed"], **kwargs)
        if self.mode == "hardware":
            raise IlcConfigError("mode", self.mode, "sim_plant_node has no place in hardware mode")
        self.cfg["config_dir"] = str(Path.cwd())
        self.period_ns = round(1e9 / self.cfg["trial"]["rate"])
        self.plant = build_plant(self.cfg, build_model(self.cfg), self.period_ns * 1e-9)
        self.step_timeout = float(self.cfg["graph"]["step_timeout"])
        self.ref_msg: JointTrajectory | None = None
        self.prepared: Prepare | None = None
        self.trial = -1
        self.started = -1
        self.resent = 0
        self.start_ns = 0
        self.n_samples = 0
        self.i = -1  # sample published last; -1 when no trial runs
        self.waiting_since: float | None = None
        self.deadline: float | None = None
        self.rt: HoldStepper | None = None
        self.absurd = 10.0 * np.asarray(self.cfg["robot"]["effort_limit"], dtype=np.float64)
        self.true_q = np.zeros((0, len(self.joints)))
        self.js_out = JointStateWriter(self.joints)
        self.js_pub = self.create_publisher(JointState, topics.JOINT_STATES, STATE_QOS)
        self.traj_pub = self.create_publisher(Float64MultiArray, topics.TRUE_TRAJECTORY,
                                              LATCHED_QOS)
        if self.mode == "lockstep":  # the contract's /clock: lockstep only
            self.clock = ClockMsg()
            self.clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, STATE_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        # raw=True on the per-sample topics: read from the CDR (see parse_joint_state)
        self.create_subscription(Float64MultiArray, topics.COMMANDS, self.on_command, STATE_QOS,
                                 raw=True)
        self.create_subscription(JointTrajectory, topics.REFERENCE, self.on_reference,
                                 LATCHED_QOS)
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)
        self.create_service(Trigger, topics.RESET_SERVICE, self.on_reset)
        if self.mode == "realtime":  # stamped commands, to time each sample's answer
            self.create_subscription(JointState, topics.EFFORT_TOTAL, self.on_total, STATE_QOS,
                                     raw=True)
        self.create_timer(0.2, self.check_timeout, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_reference(self, msg: JointTrajectory) -> None:
        self.ref_msg = msg

    def on_event(self, msg: String) -> None:
        ev = parse_event(msg)
        if isinstance(ev, Prepare):
            self.prepared = ev
        elif isinstance(ev, Start) and ev.trial == self.trial != self.started:
            self.start_trial()
        elif isinstance(ev, Abort):
            self.end_trial("aborted")
        elif isinstance(ev, Shutdown):
            self.finish(0)

    def on_reset(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        ev, msg = self.prepared, self.ref_msg
        if ev is None or msg is None or stamp_ns(msg.header.stamp) != ev.start_ns:
            resp.success, resp.message = False, "no reference for the prepared trial yet"
            return resp
        try:
            start, ref = reference_table(msg, self.joints, ev.n_samples, self.period_ns)
        except IlcError as exc:
            resp.success, resp.message = False, f"bad reference: {exc}"
            return resp
        self.trial, self.start_ns, self.n_samples = ev.trial, start, ref.q.shape[0]
        self.plant.reset(ref.q[0], ref.qd[0], self.trial)
        self.i, self.waiting_since = -1, None
        resp.success, resp.message = True, f"trial {self.trial} reset at q_d(0)"
        return resp

    def start_trial(self) -> None:
        self.started = self.trial  # a repeated start (lost-event resend) is ignored
        self.resent = 0
        self.events.publish(Started(self.trial).to_msg())
        if self.mode == "lockstep":
            self.true_q = np.full((self.n_samples, len(self.joints)), np.nan)
            self.publish_sample(0)
        else:
            self.rt = HoldStepper(self.plant, self.start_ns, self.period_ns, self.n_samples)
            self.true_q = self.rt.true_q  # filled by the stepper
            lead = (self.start_ns - time.time_ns()) * 1e-9
            self.deadline = time.perf_counter() + max(lead, 0.0)
            # A full collection can stall the 1 kHz loop for milliseconds; collect
            # between trials instead (messages are freed by reference counting).
            gc.collect()
            gc.disable()

    def publish_sample(self, i: int) -> None:
        ns = self.start_ns + i * self.period_ns
        p = self.plant
        q_m, v_m = p.measure()
        # /joint_states first: it starts the critical path.
        self.js_pub.publish(self.js_out.state(ns, q_m, v_m, p.last_effort))
        self.i = i
        if self.rt is not None:
            self.rt.sampled(i, time.perf_counter())
            return
        self.true_q[i] = p.q
        # lockstep: the simulated clock (in real time the clock is the wall clock)
        self.clock.clock.sec, self.clock.clock.nanosec = divmod(ns, NS)
        self.clock_pub.publish(self.clock)
        self.waiting_since = time.monotonic()

    def on_command(self, data: bytes) -> None:
        # Non-finite, wrong-length and absurd (beyond 10x the effort limit: no mixer sends
        # that) commands are rejected; anything else is saturated by the actuator model.
        try:
            tau = as_vector(parse_float64_array(data), len(self.joints), "command")
            if np.any(np.abs(tau) > self.absurd):
                raise IlcValueError(f"command {tau} N·m beyond 10x the effort limit")
        except IlcError as exc:
            self.reject(topics.COMMANDS, exc)
            return
        if self.mode != "lockstep":
            self.realtime(lambda rt: rt.command(tau))
            return
        if self.waiting_since is None:
            return  # a command for no pending sample (e.g. between trials)
        self.waiting_since = None
        self.step(tau)

    def on_total(self, data: bytes) -> None:
        wall = time.perf_counter()
        try:
            ns = cdr_stamp_ns(data)
        except IlcError:
            return  # (the mixer's own topic: a stampless message is not an answer)
        self.realtime(lambda rt: rt.answer(ns, wall))

    def realtime(self, action: Callable[[HoldStepper], None]) -> None:
        """Apply ``action`` to the running real-time trial; a plant failure is fatal."""
        if self.rt is None:
            return
        try:
            action(self.rt)
        except IlcError as exc:
            self.plant_failed(exc)

    def plant_failed(self, exc: IlcError) -> None:
        self.get_logger().fatal(f"trial {self.trial} sample {self.i}: {exc}")
        self.finish(1)

    def step(self, tau: FloatArray) -> None:
        """Lockstep: one period under ``tau`` (n,) [N·m], then the next sample."""
        try:
            self.plant.step(tau)
        except IlcError as exc:
            self.plant_failed(exc)
            return
        if self.i + 1 < self.n_samples:
            self.publish_sample(self.i + 1)
        else:
            self.end_trial("done")

    def end_trial(self, status: str) -> None:
        if self.i < 0:
            return
        stats = self.rt.stats.report() if self.rt is not None else {}
        self.i, self.deadline, self.waiting_since, self.rt = -1, None, None, None
        # The whole trial's truth in one message: the manager scores it without a
        # callback per sample on the critical path.
        self.traj_pub.publish(feedforward_msg(self.true_q))
        self.events.publish(PlantDone(self.trial, status=status, stats=stats).to_msg())
        if self.mode == "realtime":
            gc.enable()

    # -- real time ------------------------------------------------------------------------
    def next_deadline(self) -> float | None:
        return self.deadline

    def on_deadline(self) -> None:
        if self.deadline is None or self.rt is None:
            return
        period, due = self.period_ns * 1e-9, self.deadline
        if self.i < 0:
            self.deadline = due + period
            self.publish_sample(0)
            return
        # Late by whole periods: the arm moved on under the held command meanwhile, and
        # those samples were never read, as on a hardware loop that overran. Publishing
        # them all back to back (as this loop did) had the controllers answer samples
        # already obsolete, which kept them late for another 0.4x the stall.
        try:
            nxt = self.rt.tick(time.perf_counter() - due)
        except IlcError as exc:
            self.plant_failed(exc)
            return
        if nxt is None:
            self.end_trial("done")
            return
        self.deadline = due + (nxt[1] + 1) * period
        self.publish_sample(nxt[0])

    def check_timeout(self) -> None:
        since = self.waiting_since
        if since is not None and self.i == 0 and time.monotonic() - since > 1.0 \
                and self.resent < 5:
            # The first sample can be lost while endpoints still match (slow discovery on
            # a loaded machine): send the very same message again; nothing else changes.
            self.resent += 1
            self.js_pub.publish(self.js_out.last)
            self.waiting_since = time.monotonic()
            return
        if since is not None and time.monotonic() - since > self.step_timeout:
            self.get_logger().fatal(
                f"lockstep: no command for trial {self.trial} sample {self.i} "
                f"(t = {self.i * self.period_ns * 1e-9:.3f} s) within "
                f"graph.step_timeout = {self.step_timeout:g} s; is the mixer running?")
            self.finish(1)


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros sim_plant_node``."""
    run(SimPlantNode)
