"""Simulated arm: the core plant behind ``/joint_states`` and ``/effort_controller/commands``.

The trial protocol and its loops are :class:`ilc_ros.core.sim.loop.SimSession`'s; this node
converts and publishes, with ``/clock`` (lockstep), ``/sim_plant/reset``, the true trajectory.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.sim.loop import DONE, SimSession, Step, check_command
from ilc_ros.host import realtime
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode, run
from ilc_ros.transport import protocol, topics
from ilc_ros.transport.cdr import NS, JointStateWriter, cdr_stamp_ns, parse_float64_array
from ilc_ros.transport.messages import feedforward_msg, reference_from_msg


class SimPlantNode(IlcNode):
    """The plant of ``plant.*`` at ``trial.rate``; the protocol is :class:`SimSession`'s."""
    def __init__(self, **kwargs: object) -> None:
        super().__init__("sim_plant", **kwargs)
        if self.mode == "hardware":
            raise IlcConfigError("mode", self.mode, "sim_plant_node has no place in hardware mode")
        self.sim = SimSession.from_config(self.cfg, self.mode == "lockstep",
                                          realtime.cpu_throttling)  # a starved CPU quota
        self.js_out = JointStateWriter(self.joints)
        self.js_pub = self.create_publisher(JointState, topics.JOINT_STATES, STATE_QOS)
        self.truth = self.create_publisher(Float64MultiArray, topics.TRUE_TRAJECTORY, LATCHED_QOS)
        if self.mode == "lockstep":  # the contract's /clock: lockstep only
            self.clock = ClockMsg()
            self.clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, STATE_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        sub = self.create_subscription  # raw=True: the per-sample topics' CDR is read
        self.cmds = sub(Float64MultiArray, topics.COMMANDS, self.on_command, STATE_QOS, raw=True)
        sub(JointTrajectory, topics.REFERENCE, self.on_reference, LATCHED_QOS)
        sub(String, topics.EVENTS, self.on_event, EVENT_QOS)
        self.create_service(Trigger, topics.RESET_SERVICE, self.on_reset)
        if self.mode == "realtime":  # stamped commands, to time each sample's answer
            sub(JointState, topics.EFFORT_TOTAL, self.on_total, STATE_QOS, raw=True)
        self.steady_timer(0.2, self.check_timeout)

    def on_reference(self, msg: JointTrajectory) -> None:
        try:
            self.sim.handshake.offer_reference(*reference_from_msg(msg, self.joints))
        except IlcError as exc:
            self.sim.handshake.reference = None
            self.get_logger().error(f"bad {topics.REFERENCE}: {exc}")

    def on_event(self, msg: String) -> None:
        ev = protocol.parse_event(msg)
        if isinstance(ev, protocol.Prepare):
            self.sim.handshake.pending = ev
        elif isinstance(ev, protocol.Start) and self.sim.start(ev.trial, time.time_ns(),
                                                          time.perf_counter()):
            self.events.publish(protocol.to_msg(protocol.Started(ev.trial)))
            if self.mode == "lockstep":
                self.publish_sample(0)
            else:  # (collected at the reset); sample 0 is due: end the executor's wait
                gc.disable()
                self.wake_spin()
        elif isinstance(ev, protocol.Abort):
            self.end_trial("aborted")
        elif isinstance(ev, protocol.Shutdown):
            self.finish(0)

    def on_reset(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        why = self.sim.reset(self.js_pub.get_subscription_count(), self.cmds.get_publisher_count())
        if self.mode == "realtime":  # a 30 ms collection, here, not at the start
            gc.collect()
        resp.success, resp.message = why is None, why or f"trial {self.sim.trial} reset at q_d(0)"
        return resp

    def publish_sample(self, i: int) -> None:
        ns, plant = self.sim.stamp(i), self.sim.plant
        # /joint_states first: it starts the critical path.
        self.js_pub.publish(self.js_out.state(ns, *plant.measure(), plant.last_effort))
        self.sim.published(i, time.perf_counter())
        if self.mode == "lockstep":  # the simulated clock (in real time: the wall clock)
            self.clock.clock.sec, self.clock.clock.nanosec = divmod(ns, NS)
            self.clock_pub.publish(self.clock)

    def on_command(self, data: bytes) -> None:
        try:
            tau = check_command(parse_float64_array(data), self.sim.effort_limit)
        except IlcError as exc:
            self.reject(topics.COMMANDS, exc)
            return
        self.step(lambda: self.sim.command(tau))

    def on_total(self, data: bytes) -> None:
        wall = time.perf_counter()
        try:
            ns = cdr_stamp_ns(data)
        except IlcError:
            return  # (the mixer's own topic: a stampless message is not an answer)
        self.step(lambda: self.sim.answer(ns, wall))

    def step(self, action: Callable[[], Step]) -> None:
        """Run a step of the plant and do what it asks; its failure is fatal."""
        try:
            step = action()
        except IlcError as exc:
            self.get_logger().fatal(f"trial {self.sim.trial} sample {self.sim.sample}: {exc}")
            self.sim.fail()
            self.finish(1)
            return
        if step == DONE:
            self.end_trial("done")
        elif step is not None:
            self.publish_sample(step)

    def end_trial(self, status: str) -> None:
        if (ended := self.sim.end()) is None:
            return
        # The trial's truth in one message: no callback per sample on the critical path.
        self.truth.publish(feedforward_msg(ended[0]))
        self.events.publish(protocol.to_msg(protocol.PlantDone(self.sim.trial, status, ended[1])))
        if self.mode == "realtime":
            gc.enable()

    def next_deadline(self) -> float | None:
        return self.sim.deadline

    def on_deadline(self) -> None:
        self.step(lambda: self.sim.due(time.perf_counter()))

    def check_timeout(self) -> None:
        try:
            if self.sim.check(time.perf_counter()):  # the first sample again, unchanged
                self.js_pub.publish(self.js_out.last)
        except IlcError as exc:
            self.get_logger().fatal(f"lockstep: {exc}; is the mixer running?")
            self.finish(1)


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros sim_plant_node``."""
    run(SimPlantNode)
