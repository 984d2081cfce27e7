"""Effort mixer: eq. 3 with saturation, one command per sample, and a watchdog.

Sums ``/ilc/effort/{inverse_dynamics,feedback,learning}`` answering the same
``/joint_states`` stamp and publishes exactly one ``/effort_controller/commands``
(ros2_control's JointGroupEffortController input) per sample, plus (real time) the same
command stamped on ``/ilc/effort/total``. In lockstep it waits for all three. In real time
and on hardware, a contributor silent for longer than ``safety.watchdog_timeout`` while
samples flow, or an ``abort`` event (the PD node's safety envelope, the manager), makes
it hold the arm for the rest of the trial: PD plus gravity at the position where the
hold began, never zero torque under gravity. A silent contributor is also reported as a
``fault`` event, which aborts the trial.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from ilc_ros import topics
from ilc_ros.core.checks import FloatArray
from ilc_ros.core.controllers import mix
from ilc_ros.core.errors import IlcError
from ilc_ros.core.experiment import build_model
from ilc_ros.core.joints import JointMap
from ilc_ros.core.safety import Watchdog
from ilc_ros.nodes._common import EVENT_QOS, STATE_QOS, IlcNode, run
from ilc_ros.transport.cdr import CommandWriter, JointStateWriter
from ilc_ros.transport.protocol import event_msg, parse_event

SOURCES = (topics.EFFORT_ID, topics.EFFORT_FB, topics.EFFORT_ILC)
_ID, _FB, _ILC = range(3)


class EffortMixerNode(IlcNode):
    """Sum, saturate to ``robot.effort_limit``, publish; hold on a dead feedback source."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("effort_mixer", ["safety"], **kwargs)
        self.cfg["config_dir"] = str(Path.cwd())
        self.model = build_model(self.cfg)
        s = self.cfg["safety"]
        self.limit = np.asarray(self.cfg["robot"]["effort_limit"])
        self.hold_kp, self.hold_kd = np.asarray(s["hold_kp"]), np.asarray(s["hold_kd"])
        self.realtime = self.mode != "lockstep"
        self.jmap = JointMap(self.joints)
        self.guard = self.state_guard(self.model)
        self.holding: str | None = None  # why the arm is held this trial
        self.keep_last = False  # idle hold continues the last command (after homing)
        self.hold_bias = np.zeros(len(self.joints))
        self.last_tau = np.zeros(len(self.joints))
        self.total = JointStateWriter(self.joints)
        self.cmd = CommandWriter(len(self.joints))
        self.buf: dict[int, list[FloatArray | None]] = {}
        self.last_ns = -1
        self.dog = Watchdog(len(SOURCES), float(s["watchdog_timeout"]))
        self.state: tuple[int, FloatArray, FloatArray] | None = None
        self.hold_q: FloatArray | None = None
        self.window = (0, 0)  # [start, end) stamps of the running trial [ns]
        self.prepared_start: object = None
        self.cmd_pub = self.create_publisher(Float64MultiArray, topics.COMMANDS, STATE_QOS)
        self.total_pub = self.create_publisher(JointState, topics.EFFORT_TOTAL, STATE_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        for k, topic in enumerate(SOURCES):
            self.create_subscription(JointState, topic,  # raw: see JointStateReader
                                     lambda m, k=k: self.on_contribution(k, m), STATE_QOS,
                                     raw=True)
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)
        if self.realtime:  # the state is needed only to hold the arm
            self.create_subscription(JointState, topics.JOINT_STATES, self.on_state, STATE_QOS,
                                     raw=True)
            self.create_timer(0.002, self.watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_event(self, msg: String) -> None:
        ev = parse_event(msg)
        if ev["event"] == "start":
            # [first, last grid sample]: what TrialClock.locate answers, so no sample in
            # the window goes unanswered by design (the watchdog would call it a fault).
            n = int(ev.get("n_samples", 0))
            self.window = (int(ev["start_ns"]), int(ev["start_ns"]) + (n - 1) * int(
                ev.get("period_ns", 0)) + 1)
            self.hold_q, self.keep_last = None, False
        elif ev["event"] == "end" and ev.get("status") == "homing" and ev.get("settled"):
            # The arm rests at q_d(0) under the homing law: hold that command until the
            # trial starts, not PD plus gravity, which would let it sag back by the
            # static error the homing feedforward removed.
            self.keep_last = True
        elif ev["event"] == "abort" and self.holding is None:
            self._begin_hold(f"trial {ev.get('trial')} aborted: {ev.get('reason')}")
        elif ev["event"] == "prepare" and ev.get("start_ns") != self.prepared_start:
            # A new trial. Contributions for it may already be here (events and efforts
            # are not ordered across topics): keep those, drop the old trial's. A repeated
            # prepare changes nothing, or a sample could be answered twice.
            self.prepared_start = ev.get("start_ns")
            start = int(ev.get("start_ns", 0))
            self.buf = {t: v for t, v in self.buf.items() if t >= start}
            self.last_ns = -1
            self.window = (0, 0)  # the previous phase is over, whatever its length
            self.dog.reset()
            self.hold_q = None
            self.holding = None
        elif ev["event"] == "shutdown":
            self.finish(0)

    def on_state(self, data: bytes) -> None:
        if (state := self.admit_state(self.guard, data)) is None:
            return
        self.state = state
        ns = state[0]
        in_trial = self.window[0] <= ns < self.window[1]
        if self.holding is not None or (self.mode == "hardware" and not in_trial):
            # Held: after an abort, and on a real arm between trials (PD plus gravity
            # where it stopped, not the last command left in force).
            if ns > self.last_ns:
                self._emit(ns, self._hold_effort())
            return
        if in_trial and ns > self.last_ns:  # (subscribed in real time and on hardware only)
            # The sample now waits for every contributor that has not answered it yet
            # (the feedforward nodes usually have: they answer one sample ahead).
            slot = self.buf.get(ns)
            self.dog.arrived(time.monotonic(), [slot is not None and slot[k] is not None
                                                for k in range(len(SOURCES))])
            self.watchdog()

    def on_contribution(self, k: int, data: bytes) -> None:
        try:
            msg = self.cdr.parse(data)
            ns, tau = msg.ns, self.jmap.take(msg.name, msg.effort, "effort")
        except IlcError as exc:
            self.reject(SOURCES[k], exc)
            return
        # Liveness first: while the arm is held every sample is answered by the hold, so
        # a late answer must still count as a sign of life or the hold would never end.
        if self.dog.answer(k, time.monotonic()):
            self.get_logger().info(f"{SOURCES[k]} is back; the arm stays held this trial")
        if ns <= self.last_ns or self.holding is not None:
            return
        slot = self.buf.setdefault(ns, [None, None, None])
        slot[k] = tau
        self._try_emit(ns)

    def _try_emit(self, ns: int) -> None:
        slot = self.buf.get(ns)
        if slot is None or self.holding is not None or any(p is None for p in slot):
            return
        try:
            tau = mix(slot[_ILC], slot[_ID], slot[_FB], self.limit)  # type: ignore[arg-type]
        except IlcError as exc:
            self.get_logger().error(f"sample {ns}: {exc}; holding")
            tau = self._hold_effort()
        self._emit(ns, tau)

    def _emit(self, ns: int, tau: FloatArray) -> None:
        self.last_tau = tau
        self.cmd_pub.publish(self.cmd.command(tau))
        if self.realtime:  # the plant times its answers with it
            self.total_pub.publish(self.total.effort(ns, tau))
        self.last_ns = ns
        for old in [t for t in self.buf if t <= ns]:
            del self.buf[old]

    def _hold_effort(self) -> FloatArray:
        if self.state is None:
            return np.zeros(len(self.joints))
        _, q, v = self.state
        if self.hold_q is None:
            self.hold_q = q.copy()
            self.hold_bias = self.last_tau - self.model.gravity(q) if self.keep_last \
                else np.zeros(len(self.joints))
        tau = self.model.gravity(q) + self.hold_bias + self.hold_kp * (self.hold_q - q) \
            - self.hold_kd * v
        return np.asarray(np.clip(tau, -self.limit, self.limit))

    def _begin_hold(self, why: str) -> None:
        self.holding, self.hold_q, self.keep_last = why, None, False
        self.get_logger().error(f"holding the arm (PD plus gravity): {why}")
        if self.state is not None and self.state[0] > self.last_ns:
            self._emit(self.state[0], self._hold_effort())

    def watchdog(self) -> None:
        """Real time only: a silent contributor is a fault; the arm is held at once.

        The rule is :class:`~ilc_ros.core.safety.Watchdog`'s: a sample waited longer than
        the timeout since it *arrived here* with no answer from a contributor, while
        another has answered since, and this node was not stalled itself meanwhile.
        """
        for k, silent in self.dog.check(time.monotonic()):
            why = f"{SOURCES[k]} silent for {1e3 * silent:.1f} ms while samples flow"
            self.events.publish(event_msg("fault", -1, source=SOURCES[k], reason="watchdog",
                                          silent_ms=1e3 * silent, wall_ns=time.time_ns()))
            if self.holding is None:
                self._begin_hold(why)


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros effort_mixer_node``."""
    run(EffortMixerNode)
