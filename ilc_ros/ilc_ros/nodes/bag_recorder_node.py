"""Trial recorder: every topic of the contract, one rosbag2 MCAP directory per trial.

Subscribes ``raw=True`` (the CDR bytes are written unchanged, nothing is converted
twice) to every recorded topic, opens ``<manager.out_dir>/bags/trial_XXXX`` on the
trial's ``prepare``, and closes it once the trial has ended and the ILC node's update
(``/ilc/feedforward_next``) is in, then announces ``recorded``. Log time is the receive
time on the experiment's clock (the latest ``/clock`` in lockstep, the wall clock
otherwise); publish time is the message's header stamp where it has one.

The recorded topics are taken in bulk every :data:`DRAIN_PERIOD`, not dispatched one
executor callback per message: their subscriptions live on a tap node no executor
spins, and a steady timer takes whatever has queued (2 µs a message, against about 15 µs
for an EventsExecutor callback), in the order the middleware received it. That is what
lets the recorder share the composed graph's one thread (measured: see README).
"""

from __future__ import annotations

import json
import time
from operator import itemgetter
from pathlib import Path
from typing import Any

import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import topics
from ilc_ros.conversions import cdr_stamp_ns, event_msg, parse_event
from ilc_ros.core.config import SCHEMA
from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode, run
from ilc_ros.recording.offload import BagWriterProcess, OffloadedBag

_TYPES = {"sensor_msgs/msg/JointState": JointState, "rosgraph_msgs/msg/Clock": ClockMsg,
          "std_msgs/msg/Float64MultiArray": Float64MultiArray, "std_msgs/msg/String": String,
          "trajectory_msgs/msg/JointTrajectory": JointTrajectory}
#: types whose CDR starts with a stamp (Header or Clock): publish time = that stamp
_STAMPED = {"sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock",
            "trajectory_msgs/msg/JointTrajectory"}
#: After a trial's end, wait at most this long [s] for its update and for samples still
#: queued (the recorder may lag the graph); it closes as soon as all of them are in.
GRACE = 10.0
#: Period of the bulk take [s]: at a lockstep rate of 7,000 samples/s, 70 per topic, far
#: inside the 2,000-deep history of the per-sample topics.
DRAIN_PERIOD = 0.01
PER_SAMPLE = (topics.JOINT_STATES, topics.COMMANDS, topics.EFFORT_ID, topics.EFFORT_FB,
              topics.EFFORT_ILC, topics.CLOCK)


class BagRecorderNode(IlcNode):
    """Writes ``bags/trial_XXXX`` under ``manager.out_dir``."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("bag_recorder", [s for s in SCHEMA if s != "robot"], **kwargs)
        out = self.declare_parameter("manager.out_dir", "", ParameterDescriptor(
            description="run directory; bags go to its bags/ (required)")).value
        if not out:
            raise IlcConfigError("manager.out_dir", out, "a run directory is required")
        self.bags = Path(str(out)) / "bags"
        self.bags.mkdir(parents=True, exist_ok=True)
        self.config_yaml = yaml.safe_dump(self.cfg, sort_keys=False)
        self.recorded = {t: topics.TOPIC_TYPES[t] for t in topics.RECORDED_TOPICS
                         if not (t == topics.CLOCK and self.mode != "lockstep")
                         and not (t == topics.TRUE_TRAJECTORY and self.mode == "hardware")}
        if self.mode == "hardware" and self.cfg["hardware"]["interface"] == "trajectory":
            self.recorded = topics.trajectory_recorded(self.cfg["hardware"]["trajectory_topic"])
        self.worker = BagWriterProcess()  # writes the bags, on the other core
        self.writer: OffloadedBag | None = None
        self.trial = -1
        self.closing_at: float | None = None
        self.ended = self.next_seen = False
        self.sim_now = 0
        self.latest: dict[str, tuple[bytes, int, int]] = {}
        self.dropped = 0
        self.n_samples = 0
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        # Never added to an executor: drain() takes its messages (see the module notes).
        self.tap = Node(f"{self.get_name()}_tap", context=self.context)
        self.taps: list[tuple[str, Any]] = []
        for topic, ty in self.recorded.items():
            qos = LATCHED_QOS if topic in topics.LATCHED_TOPICS else (
                EVENT_QOS if topic == topics.EVENTS else STATE_QOS)
            self.taps.append((topic, self.tap.create_subscription(
                _TYPES[ty], topic, _untaken, qos, raw=True)))
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)
        self.create_timer(DRAIN_PERIOD, self.tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def destroy_node(self) -> None:
        self.tap.destroy_node()
        self.worker.stop()  # a bag still open stays unfinished: the runner recovers it
        super().destroy_node()

    def drain(self) -> None:
        """Take every queued recorded message and write it, in the order received."""
        got: list[tuple[int, str, bytes]] = []
        for topic, sub in self.taps:
            take, ty = sub.handle.take_message, sub.msg_type
            while (item := take(ty, True)) is not None:
                got.append((int(item[1].get("received_timestamp") or 0), topic, item[0]))
        if not got:
            return
        got.sort(key=itemgetter(0))
        for received, topic, data in got:
            self.on_raw(topic, data, received or time.time_ns())
        if self.writer is not None:
            try:
                self.writer.flush()
            except IlcError as exc:
                self._fail(f"trial {self.trial}: {exc}")

    def on_raw(self, topic: str, data: bytes, received_ns: int) -> None:
        stamp = cdr_stamp_ns(data) if self.recorded[topic] in _STAMPED else None
        if topic == topics.CLOCK:
            self.sim_now = stamp  # type: ignore[assignment]  # a Clock is stamped
        log = self.sim_now if self.mode == "lockstep" else received_ns
        pub = log if stamp is None else stamp
        if topic in topics.LATCHED_TOPICS:
            self.latest[topic] = (data, log, pub)
        if self.writer is not None:
            self.writer.write(topic, data, log, pub)
            if topic == topics.FEEDFORWARD_NEXT:
                self.next_seen = True
            self._maybe_close_now()
        elif topic not in topics.LATCHED_TOPICS:
            self.dropped += 1

    def on_event(self, msg: String) -> None:
        self.drain()  # what came before this event belongs to the bag open now
        ev = parse_event(msg)
        kind, k = ev["event"], int(ev["trial"])
        if kind == "prepare" and ev.get("homing"):
            return  # a real arm's move to q_d(0) belongs to no trial's bag
        if kind == "prepare":
            if k != self.trial:
                self.close()
                self.open(k)
                self.n_samples = int(ev.get("n_samples", 0))
            self.answer_ready()
        elif kind == "end" and k == self.trial and self.writer is not None:
            # The update and the last samples may come before or after this event (no
            # order across topics): close when all are in, or after GRACE at the latest.
            self.ended = True
            if self.closing_at is None:
                self.closing_at = time.monotonic() + GRACE
            if ev.get("status") == "aborted":
                self.closing_at = time.monotonic()
            self._maybe_close_now()
        elif kind == "abort" and self.writer is not None:
            self.closing_at = time.monotonic()
        elif kind == "shutdown":
            self.close()
            self.finish(0)

    def open(self, k: int) -> None:
        self.trial, self.ended, self.closing_at, self.next_seen = k, False, None, False
        latched = [t for t in topics.LATCHED_TOPICS if t in self.recorded]
        try:
            self.writer = OffloadedBag(self.worker, self.bags / f"trial_{k:04d}",
                                       self.recorded, self.config_yaml, latched=latched,
                                       trial=k)
        except IlcError as exc:
            self._fail(f"trial {k}: cannot open its bag: {exc}")
            return
        # The trial's latched inputs usually arrived before its prepare event.
        for topic in (topics.REFERENCE, topics.FEEDFORWARD):
            if topic in self.latest:
                self.writer.write(topic, *self.latest[topic])

    def _maybe_close_now(self) -> None:
        if self.ended and self.next_seen and self._all_samples_in():
            self.closing_at = time.monotonic()

    def _all_samples_in(self) -> bool:
        counts = self.writer.counts if self.writer is not None else {}
        return all(counts.get(t, 0) >= self.n_samples for t in PER_SAMPLE if t in self.recorded)

    def answer_ready(self) -> None:
        """Ready once every recorded topic's publisher is known: no first sample lost."""
        live = [t for t in self.recorded if t not in (topics.TRUE_TRAJECTORY, topics.EVENTS)]
        missing = [t for t in live if self.count_publishers(t) == 0]
        if missing:
            self.get_logger().info(f"waiting for publishers of {missing}",
                                   throttle_duration_sec=2.0)
            return
        self.events.publish(event_msg("ready", self.trial, node=self.get_name()))

    def close(self) -> None:
        if self.writer is None:
            return
        w, self.writer = self.writer, None
        try:
            w.close()
        except IlcError as exc:
            self._fail(f"trial {self.trial}: cannot finish its bag: {exc}")
            return
        self.events.publish(event_msg("recorded", self.trial, path=str(w.path),
                                      counts=json.dumps(w.counts)))

    def _fail(self, why: str) -> None:
        self.writer = None
        self.get_logger().fatal(why)
        self.finish(1)

    def tick(self) -> None:
        self.drain()
        if self.writer is not None and self.closing_at is not None and \
                time.monotonic() >= self.closing_at:
            self.close()


def _untaken(data: bytes) -> None:
    """The tap's subscriptions are drained, never dispatched."""


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros bag_recorder_node``."""
    run(BagRecorderNode)
