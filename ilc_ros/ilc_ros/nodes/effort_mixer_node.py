"""Effort mixer: eq. 3 with saturation, one command per sample, and a watchdog.

Sums ``/ilc/effort/{inverse_dynamics,feedback,learning}`` answering the same
``/joint_states`` stamp and publishes exactly one ``/effort_controller/commands``
(ros2_control's JointGroupEffortController input) per sample, plus (real time) the same
command stamped on ``/ilc/effort/total``. In lockstep it waits for all three. In real time a
contributor silent for longer than ``safety.watchdog_timeout`` is dropped; without
feedback the arm is held (PD plus gravity at the position where the hold began: never
zero torque under gravity).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from ilc_ros import topics
from ilc_ros.conversions import JointMap, JointStateWriter, event_msg, parse_event, stamp_ns
from ilc_ros.core.checks import FloatArray
from ilc_ros.core.controllers import mix
from ilc_ros.core.errors import IlcError
from ilc_ros.core.experiment import build_model
from ilc_ros.nodes._common import EVENT_QOS, STATE_QOS, IlcNode, run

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
        self.timeout = float(s["watchdog_timeout"])
        self.realtime = self.mode != "lockstep"
        self.jmap = JointMap(self.joints)
        self.total = JointStateWriter(self.joints)
        self.cmd = Float64MultiArray()
        self.buf: dict[int, list[FloatArray | None]] = {}
        self.last_ns = -1
        self.last_seen = [time.monotonic()] * 3
        self.stale = [False] * 3
        self.state: tuple[int, FloatArray, FloatArray] | None = None
        self.hold_q: FloatArray | None = None
        self.last_emit = time.monotonic()
        self.js_time = 0.0
        self.first_js: float | None = None
        self.window = (0, 0)  # [start, end) stamps of the running trial [ns]
        self.prepared_start: object = None
        self.cmd_pub = self.create_publisher(Float64MultiArray, topics.COMMANDS, STATE_QOS)
        self.total_pub = self.create_publisher(JointState, topics.EFFORT_TOTAL, STATE_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        for k, topic in enumerate(SOURCES):
            self.create_subscription(JointState, topic,
                                     lambda m, k=k: self.on_contribution(k, m), STATE_QOS)
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)
        if self.realtime:  # the state is needed only to hold the arm
            self.create_subscription(JointState, topics.JOINT_STATES, self.on_state, STATE_QOS)
            self.create_timer(0.002, self.watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_event(self, msg: String) -> None:
        ev = parse_event(msg)
        if ev["event"] == "start":
            n = int(ev.get("n_samples", 0))
            self.window = (int(ev["start_ns"]), int(ev["start_ns"]) + n * int(
                ev.get("period_ns", 0)))
            self.hold_q = None
        elif ev["event"] == "prepare" and ev.get("start_ns") != self.prepared_start:
            # A new trial. Contributions for it may already be here (events and efforts
            # are not ordered across topics): keep those, drop the old trial's. A repeated
            # prepare changes nothing, or a sample could be answered twice.
            self.prepared_start = ev.get("start_ns")
            start = int(ev.get("start_ns", 0))
            self.buf = {t: v for t, v in self.buf.items() if t >= start}
            self.last_ns = -1
            self.last_seen = [time.monotonic()] * 3
            self.stale = [False] * 3
            self.hold_q = None
            self.first_js = None
        elif ev["event"] == "shutdown":
            self.finish(0)

    def on_state(self, msg: JointState) -> None:
        try:
            q = self.jmap.take(msg.name, msg.position, "position")
            v = self.jmap.take(msg.name, msg.velocity, "velocity")
        except IlcError as exc:
            self.get_logger().warn(f"rejected /joint_states: {exc}", throttle_duration_sec=1.0)
            return
        ns = stamp_ns(msg.header.stamp)
        self.state = (ns, q, v)
        if self.mode == "hardware" and not self.window[0] <= ns < self.window[1]:
            # Between trials a real arm is held (PD plus gravity where it stopped), not
            # left to the last command.
            if ns > self.last_ns:
                self._emit(ns, self._hold_effort())
            return
        self.js_time = time.monotonic()
        if self.first_js is None:
            self.first_js = self.js_time
        if self.realtime:
            self.watchdog()

    def on_contribution(self, k: int, msg: JointState) -> None:
        ns = stamp_ns(msg.header.stamp)
        try:
            tau = self.jmap.take(msg.name, msg.effort, "effort")
        except IlcError as exc:
            self.get_logger().warn(f"rejected {SOURCES[k]}: {exc}", throttle_duration_sec=1.0)
            return
        # Liveness first: while the arm is held every sample is answered by the hold, so
        # a late answer must still count as a sign of life or the hold would never end.
        self.last_seen[k] = time.monotonic()
        if self.stale[k]:
            self.stale[k] = False
            self.hold_q = None
            self.get_logger().info(f"{SOURCES[k]} is back")
        if ns <= self.last_ns:
            return
        slot = self.buf.setdefault(ns, [None, None, None])
        slot[k] = tau
        self._try_emit(ns)

    def _try_emit(self, ns: int) -> None:
        slot = self.buf.get(ns)
        if slot is None or any(slot[k] is None and not self.stale[k] for k in range(3)):
            return
        if self.stale[_FB]:
            return  # watchdog() holds the arm
        z = np.zeros(len(self.joints))
        parts = [z if p is None else p for p in slot]
        try:
            tau = mix(parts[_ILC], parts[_ID], parts[_FB], self.limit)
        except IlcError as exc:
            self.get_logger().error(f"sample {ns}: {exc}; holding")
            tau = self._hold_effort()
        self._emit(ns, tau)

    def _emit(self, ns: int, tau: FloatArray) -> None:
        self.cmd.data = tau.tolist()
        self.cmd_pub.publish(self.cmd)
        if self.realtime:  # the plant times its answers with it
            self.total_pub.publish(self.total.effort(ns, tau))
        self.last_ns = ns
        self.last_emit = time.monotonic()
        for old in [t for t in self.buf if t <= ns]:
            del self.buf[old]

    def _hold_effort(self) -> FloatArray:
        if self.state is None:
            return np.zeros(len(self.joints))
        _, q, v = self.state
        if self.hold_q is None:
            self.hold_q = q.copy()
        tau = self.model.gravity(q) + self.hold_kp * (self.hold_q - q) - self.hold_kd * v
        return np.asarray(np.clip(tau, -self.limit, self.limit))

    def watchdog(self) -> None:
        """Real time only: mark silent contributors stale; hold if feedback is gone.

        A contributor is judged only while samples flow (a sample came within the
        timeout), so the quiet between trials marks nobody stale.
        """
        now = time.monotonic()
        if self.first_js is None or now - self.js_time > self.timeout:
            return
        for k in range(3):
            if not self.stale[k] and now - max(self.last_seen[k], self.first_js) > self.timeout:
                self.stale[k] = True
                self.get_logger().error(
                    f"{SOURCES[k]} silent for more than "
                    f"{1e3 * self.timeout:.0f} ms while samples flow: dropped"
                    + ("; holding the arm" if k == _FB else ""))
                self.events.publish(event_msg("fault", -1, source=SOURCES[k],
                                              reason="watchdog"))
        if self.state is None:
            return
        ns = self.state[0]
        if self.stale[_FB] and ns > self.last_ns:
            self._emit(ns, self._hold_effort())
        elif ns in self.buf:
            self._try_emit(ns)


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros effort_mixer_node``."""
    run(EffortMixerNode)
