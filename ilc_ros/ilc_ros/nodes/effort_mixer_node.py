"""Effort mixer: eq. 3 with saturation, one command per sample, a watchdog and the brake.

Sums ``/ilc/effort/{inverse_dynamics,feedback,learning}`` answering the same
``/joint_states`` stamp and publishes exactly one ``/effort_controller/commands``
(a JointGroupEffortController's input) per sample, in real time stamped on
``/ilc/effort/total`` too. In lockstep it waits for all three. A silent contributor or an
``abort`` holds the arm for the trial (PD plus gravity; a ``fault``); on hardware a loop not
closed in time or a joint at its limit brakes it for the run. The rules are :class:`Mixer`'s.
"""

from __future__ import annotations

import functools
import time

from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from ilc_ros.core.control.joints import JointMap
from ilc_ros.core.control.mixer import Action, Command, Fault, Trip
from ilc_ros.core.errors import IlcError
from ilc_ros.core.sim.experiment import build_mixer, build_model
from ilc_ros.core.trial import unmatched
from ilc_ros.nodes._common import EVENT_QOS, STATE_QOS, IlcNode, run
from ilc_ros.transport import protocol as ev_
from ilc_ros.transport import topics
from ilc_ros.transport.cdr import CommandWriter, JointStateWriter
from ilc_ros.transport.protocol import Abort, End, Prepare, Ready, Shutdown, Start, parse_event

#: The contributions' topics, in :data:`ilc_ros.core.control.mixer.SOURCES` order.
SOURCES = (topics.EFFORT_ID, topics.EFFORT_FB, topics.EFFORT_ILC)


class EffortMixerNode(IlcNode):
    """Sum, saturate, publish; hold or brake. The rules are :class:`Mixer`'s; this node
    feeds it and carries out its actions."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("effort_mixer", **kwargs)
        model = build_model(self.cfg)
        self.mixer, lines = build_mixer(self.cfg, model, self.mode == "hardware", SOURCES)
        if lines:  # the loop's latency budget and the brake
            self.get_logger().info("\n".join(lines))
        self.realtime = self.mode != "lockstep"
        self.jmap = JointMap(self.joints)
        self.guard = self.state_guard(model)
        self.total = JointStateWriter(self.joints)
        self.cmd = CommandWriter(len(self.joints))
        self.cmd_pub = self.create_publisher(Float64MultiArray, topics.COMMANDS, STATE_QOS)
        self.total_pub = self.create_publisher(JointState, topics.EFFORT_TOTAL, STATE_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        self.subs = [(topic, self.create_subscription(  # raw: see JointStateReader
            JointState, topic, functools.partial(self.on_contribution, k), STATE_QOS, raw=True))
            for k, topic in enumerate(SOURCES)]
        self.pending: int | None = None  # the trial prepared, not answered 'ready' yet
        self.steady_timer(0.05, self.try_ready)  # a link may come up with no message
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)
        if self.realtime:  # the state is needed only to hold the arm
            self.create_subscription(JointState, topics.JOINT_STATES, self.on_state, STATE_QOS,
                                     raw=True)
            self.create_timer(0.002, lambda: self.act(self.mixer.check(time.monotonic())),
                              clock=Clock(clock_type=ClockType.STEADY_TIME))  # the watchdog

    def on_event(self, msg: String) -> None:
        ev = parse_event(msg)
        if isinstance(ev, Start):
            self.mixer.start(ev.window)
        elif isinstance(ev, End) and ev.status == "homing" and ev.settled:
            self.mixer.homed()
        elif isinstance(ev, Abort):
            self.act(self.mixer.abort(f"trial {ev.trial} aborted: {ev.reason}"))
        elif isinstance(ev, Prepare):
            self.mixer.prepare(ev.start_ns, ev.homing)
            self.pending = ev.trial  # (a repeat is answered again: the answer was lost)
            self.try_ready()
        elif isinstance(ev, Shutdown):
            self.interrupted("the run stops")

    def interrupted(self, why: str = "interrupted") -> bool:
        """The run stops: a moving arm is braked to rest first (Mixer.begin_stop)."""
        self.act(self.mixer.begin_stop(why, time.monotonic()))
        self.try_finish()
        return self.exit_code is None

    def try_finish(self) -> None:
        if self.mixer.may_finish(time.monotonic()):
            self.finish(0)

    def try_ready(self) -> None:
        """``ready`` once the contributions and the commands are connected (:func:`unmatched`)."""
        self.try_finish()
        if self.pending is None:
            return
        links = [(t, sub.get_publisher_count(), 1) for t, sub in self.subs] + \
            [(topics.COMMANDS, self.cmd_pub.get_subscription_count(), 1)]
        if missing := unmatched(links):
            self.get_logger().info(f"trial {self.pending}: waiting for {', '.join(missing)}",
                                   throttle_duration_sec=1.0)
            return
        self.events.publish(ev_.to_msg(Ready(self.pending, node=self.get_name())))
        self.pending = None

    def on_state(self, data: bytes) -> None:
        if (state := self.admit_state(self.guard, data)) is not None:
            ns, q, v = state
            self.act(self.mixer.sample(ns, q, v, time.monotonic(), time.time()))
            self.try_finish()

    def on_contribution(self, k: int, data: bytes) -> None:
        try:
            msg = self.cdr.parse(data)
            tau = self.jmap.take(msg.name, msg.effort, "effort")
        except IlcError as exc:
            self.reject(SOURCES[k], exc)
            return
        self.act(self.mixer.contribution(k, msg.ns, tau, time.monotonic(), time.time()))

    def act(self, actions: list[Action]) -> None:
        """Carry out the mixer's actions, in order."""
        for a in actions:
            if isinstance(a, Command):
                self.cmd_pub.publish(self.cmd.command(a.tau))
                if self.realtime:  # the plant times its answers with it
                    self.total_pub.publish(self.total.effort(a.ns, a.tau))
            elif isinstance(a, Fault | Trip):  # a Trip: the brake (the run stops)
                self.events.publish(ev_.to_msg(ev_.Fault(
                    -1, source=SOURCES[a.source], reason="watchdog", silent_ms=1e3 * a.silent,
                    wall_ns=time.time_ns()) if isinstance(a, Fault) else ev_.Fault(
                    -1, source=self.get_name(), reason=a.reason,
                    wall_ns=time.time_ns())))
            elif a.level == "error":  # (rclpy wants one call site per severity: a shared
                self.get_logger().error(a.text)  # one raised once a trial had both)
            else:
                self.get_logger().info(a.text)

    def destroy_node(self) -> None:
        """Leave the arm a command it may keep (:meth:`Mixer.final`), then go."""
        tau = self.mixer.final() if self.mode == "hardware" else None
        if tau is not None:
            for _ in range(3):  # three, in case one is dropped
                self.cmd_pub.publish(self.cmd.command(tau))
        if self.mode == "hardware":
            self.get_logger().info(self.mixer.final_text(tau))
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros effort_mixer_node``."""
    run(EffortMixerNode)
