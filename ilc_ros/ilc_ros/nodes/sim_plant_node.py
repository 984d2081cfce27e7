"""Simulated arm: the core plant behind ``/joint_states`` and ``/effort_controller/commands``.

The lockstep and real-time loops are :mod:`ilc_ros.core.simloop`'s. The reset service
``/sim_plant/reset`` (std_srvs/Trigger) puts the arm at the prepared trial's q_d(0),
q̇_d(0) (assumption A2). At a trial's end ``/sim/true_trajectory`` carries the true
positions of all its samples, which the manager scores (one message, not one per sample
on the critical path). ``/clock`` is published in lockstep only.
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
from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.experiment import build_model, build_plant
from ilc_ros.core.simloop import LockstepLoop, RealtimeLoop, check_command
from ilc_ros.core.trial import Handshake
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode, run
from ilc_ros.transport.cdr import NS, JointStateWriter, cdr_stamp_ns, parse_float64_array
from ilc_ros.transport.messages import feedforward_msg, reference_from_msg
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
    """The plant of ``plant.*`` at ``trial.rate``; the loops are :mod:`ilc_ros.core.simloop`."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("sim_plant", ["plant", "trial", "graph", "seed"], **kwargs)
        if self.mode == "hardware":
            raise IlcConfigError("mode", self.mode, "sim_plant_node has no place in hardware mode")
        self.cfg["config_dir"] = str(Path.cwd())
        self.period_ns = round(1e9 / self.cfg["trial"]["rate"])
        self.plant = build_plant(self.cfg, build_model(self.cfg), self.period_ns * 1e-9)
        self.effort_limit = np.asarray(self.cfg["robot"]["effort_limit"], dtype=np.float64)
        self.handshake = Handshake()  # the prepared trial and its reference
        self.trial = self.started = -1
        self.loop: LockstepLoop | RealtimeLoop | None = None
        self.js_out = JointStateWriter(self.joints)
        self.js_pub = self.create_publisher(JointState, topics.JOINT_STATES, STATE_QOS)
        self.traj_pub = self.create_publisher(Float64MultiArray, topics.TRUE_TRAJECTORY,
                                              LATCHED_QOS)
        if self.mode == "lockstep":  # the contract's /clock: lockstep only
            self.clock = ClockMsg()
            self.clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, STATE_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        # raw=True on the per-sample topics: read from the CDR (see transport.cdr)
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
        try:
            self.handshake.offer_reference(*reference_from_msg(msg, self.joints))
        except IlcError as exc:
            self.handshake.reference = None
            self.get_logger().error(f"bad {topics.REFERENCE}: {exc}")

    def on_event(self, msg: String) -> None:
        ev = parse_event(msg)
        if isinstance(ev, Prepare):
            self.handshake.pending = ev
        elif isinstance(ev, Start) and ev.trial == self.trial != self.started:
            self.start_trial()
        elif isinstance(ev, Abort):
            self.end_trial("aborted")
        elif isinstance(ev, Shutdown):
            self.finish(0)

    def on_reset(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        try:
            found = self.handshake.candidate()
        except IlcError as exc:
            found, resp.message = None, f"bad reference: {exc}"
        if found is None:
            resp.success = False
            resp.message = resp.message or "no reference for the prepared trial yet"
            return resp
        self.trial, tr = found[0].trial, found[1]
        self.handshake.confirm(tr)
        self.plant.reset(tr.ref.q[0], tr.ref.qd[0], self.trial)
        self.loop = None
        resp.success, resp.message = True, f"trial {self.trial} reset at q_d(0)"
        return resp

    def start_trial(self) -> None:
        tr = self.handshake.trial
        if tr is None:
            return
        self.started = self.trial  # a repeated start (lost-event resend) is ignored
        self.events.publish(Started(self.trial).to_msg())
        if self.mode == "lockstep":
            self.loop = LockstepLoop(self.plant, tr.start_ns, tr.period_ns, tr.n_samples,
                                     float(self.cfg["graph"]["step_timeout"]))
            self.publish_sample(0)
        else:
            lead = (tr.start_ns - time.time_ns()) * 1e-9
            self.loop = RealtimeLoop(self.plant, tr.start_ns, tr.period_ns, tr.n_samples,
                                     time.perf_counter() + max(lead, 0.0))
            # A full collection can stall the 1 kHz loop for milliseconds; collect
            # between trials instead (messages are freed by reference counting).
            gc.collect()
            gc.disable()

    def publish_sample(self, i: int) -> None:
        loop, p, tr = self.loop, self.plant, self.handshake.trial
        ns = tr.start_ns + i * self.period_ns if tr is not None else 0
        q_m, v_m = p.measure()
        # /joint_states first: it starts the critical path.
        self.js_pub.publish(self.js_out.state(ns, q_m, v_m, p.last_effort))
        if isinstance(loop, RealtimeLoop):
            loop.stepper.sampled(i, time.perf_counter())
        elif isinstance(loop, LockstepLoop):
            loop.publish(i, time.monotonic())
            # lockstep: the simulated clock (in real time the clock is the wall clock)
            self.clock.clock.sec, self.clock.clock.nanosec = divmod(ns, NS)
            self.clock_pub.publish(self.clock)

    def on_command(self, data: bytes) -> None:
        try:
            tau = check_command(parse_float64_array(data), self.effort_limit)
        except IlcError as exc:
            self.reject(topics.COMMANDS, exc)
            return
        loop = self.loop
        if isinstance(loop, RealtimeLoop):
            self.guarded(lambda: loop.stepper.command(tau))
        elif isinstance(loop, LockstepLoop) and loop.waiting_since is not None:
            nxt = self.guarded(lambda: loop.command(tau))
            if nxt is not None:
                self.publish_sample(nxt)
            elif loop.done:
                self.end_trial("done")

    def on_total(self, data: bytes) -> None:
        wall = time.perf_counter()
        try:
            ns = cdr_stamp_ns(data)
        except IlcError:
            return  # (the mixer's own topic: a stampless message is not an answer)
        if isinstance(loop := self.loop, RealtimeLoop):
            self.guarded(lambda: loop.stepper.answer(ns, wall))

    def guarded(self, action: Callable[[], int | None]) -> int | None:
        """Run a step of the plant; its failure is fatal."""
        try:
            return action()
        except IlcError as exc:
            i = self.loop.i if self.loop is not None else -1
            self.get_logger().fatal(f"trial {self.trial} sample {i}: {exc}")
            self.loop = None
            self.finish(1)
            return None

    def end_trial(self, status: str) -> None:
        loop = self.loop
        if loop is None or loop.i < 0:
            return
        self.loop = None
        stats = loop.stepper.stats.report() if isinstance(loop, RealtimeLoop) else {}
        # The whole trial's truth in one message: the manager scores it without a
        # callback per sample on the critical path.
        self.traj_pub.publish(feedforward_msg(loop.true_q))
        self.events.publish(PlantDone(self.trial, status=status, stats=stats).to_msg())
        if self.mode == "realtime":
            gc.enable()

    # -- real time ------------------------------------------------------------------------
    def next_deadline(self) -> float | None:
        return self.loop.deadline if isinstance(self.loop, RealtimeLoop) else None

    def on_deadline(self) -> None:
        if isinstance(loop := self.loop, RealtimeLoop):
            i = self.guarded(lambda: loop.due(time.perf_counter()))
            if i is not None:
                self.publish_sample(i)
            elif self.loop is not None:
                self.end_trial("done")

    def check_timeout(self) -> None:
        if not isinstance(loop := self.loop, LockstepLoop):
            return
        verdict = loop.check(time.monotonic())
        if verdict == "resend":
            self.js_pub.publish(self.js_out.last)
        elif verdict == "timeout":
            t = loop.step_timeout
            self.get_logger().fatal(
                f"lockstep: no command for trial {self.trial} sample {loop.i} (t = "
                f"{loop.i * self.period_ns * 1e-9:.3f} s) within graph.step_timeout = {t:g} "
                "s; is the mixer running?")
            self.finish(1)


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros sim_plant_node``."""
    run(SimPlantNode)
