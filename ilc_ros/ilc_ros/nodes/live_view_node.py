"""Live view: the running graph, streamed to Foxglove (``run_experiment.py --live``).

This node only takes the graph's messages raw (CDR) and hands them in batches to
:class:`ilc_ros.live.worker.FeedProcess`, whose child process derives and serves the
view (foxglove-sdk), on the other core. A per-sample topic is subscribed (best effort)
only while a client takes a channel made from it; the subscriptions live on a tap node
no executor spins, and a steady timer takes what has queued, in bulk, in the order
received (as the recorder does); a topic the composed process serves itself comes in
process instead (:mod:`ilc_ros.nodes._local`). With ``live.progress`` the child also
writes the running trial's progress to ``<manager.out_dir>/logs/progress.json``.
"""

from __future__ import annotations

import time
from operator import itemgetter
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from ilc_ros.core.model.robot import resolve_package_uri
from ilc_ros.live.worker import Decimator, FeedProcess, cost_line
from ilc_ros.nodes import _local
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, IlcNode, run, untaken
from ilc_ros.transport import topics

#: Period of the bulk take [s]: lockstep (one take of ~70 samples), and real time, where
#: the take shares the plant's thread in the composed layout and must stay short.
DRAIN_PERIOD = {"lockstep": 0.01, "realtime": 0.002, "hardware": 0.002}
RETAP = 0.1  #: how often [s] the subscriptions follow what the clients take
#: Best effort: no writer keeps history or awaits acks for the view (a reliable reader made
#: every publish pay), and the view, not the graph, loses what it can't take. 5 takes deep.
VIEW_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=500,
                      reliability=ReliabilityPolicy.BEST_EFFORT)
_TYPES = {topics.REFERENCE: JointTrajectory, topics.COMMANDS: Float64MultiArray}


class LiveViewNode(IlcNode):
    """Serves ``live.address`` (empty: no server, the progress file only)."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("live_view", **kwargs)
        p = self.declare_parameter
        address = str(p("live.address", "", ParameterDescriptor(
            description="HOST:PORT of the Foxglove server; empty: none")).value)
        self.progress = progress = bool(p("live.progress", False, ParameterDescriptor(
            description="write logs/progress.json for the runner's line")).value)
        out = str(p("manager.out_dir", "", ParameterDescriptor(description="run directory")).value)
        # Every k-th sample: a plot needs no 1 kHz, and each message costs the view.
        rate, live_rate = self.cfg.trial.rate, self.cfg.live.rate
        self.period_ns = self.cfg.period_ns
        self.keep = Decimator(max(1, round(rate / live_rate)) if live_rate > 0 else 1,
                              self.period_ns).keep
        self.feed = FeedProcess({
            "joints": self.joints, "address": address, "period_ns": self.period_ns,
            "scored_from": self.cfg.scored_from,
            "urdf": str(resolve_package_uri(self.cfg.robot.urdf)),
            "progress": str(Path(out) / "logs" / "progress.json") if progress and out else ""})
        if address:
            self.get_logger().info(f"Foxglove server on ws://{address} (port {self.feed.port})")
        self.tap = Node(f"{self.get_name()}_tap", context=self.context)
        self.taps: dict[str, Any] = {}
        self.local, self.heard = set[str](), set[str]()  # served topics: taken now, ever
        self.batch: list[tuple[str, bytes, int]] = []
        self.retapped = 0.0
        self.cpu_start, self.cpu, self.taken = time.thread_time(), 0.0, 0
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS, raw=True)
        self.create_timer(DRAIN_PERIOD[self.mode], self.tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.retap()

    def destroy_node(self) -> None:
        child_cpu = self.feed.stop()
        if self.feed.dropped:
            self.get_logger().warn(f"the view lagged: {self.feed.dropped} messages not shown")
        self.get_logger().info(cost_line(self.cpu, time.thread_time() - self.cpu_start,
                                         child_cpu, self.taken))
        self.tap.destroy_node()
        super().destroy_node()

    def retap(self) -> None:
        """Subscribe to what the clients (and the progress line) need now, and no more."""
        need = (self.feed.sources() | {topics.REFERENCE}) - {topics.EVENTS}
        if self.progress:
            need.add(topics.JOINT_STATES)
        bus = _local.BUS
        served = {t for t in need if bus is not None and bus.carries(t)}
        for topic in served - self.heard:
            self.heard.add(topic)
            bus.subscribe(topic, lambda data, t=topic: self.on_local(t, data))  # type: ignore
        self.local = served
        for topic in need - served - set(self.taps):
            qos = LATCHED_QOS if topic in topics.LATCHED_TOPICS else VIEW_QOS
            self.taps[topic] = self.tap.create_subscription(
                _TYPES.get(topic, JointState), topic, untaken, qos, raw=True)
        for topic in set(self.taps) - (need - served):
            self.tap.destroy_subscription(self.taps.pop(topic))

    def on_local(self, topic: str, data: bytes) -> None:
        if topic in self.local and self.keep(topic, data):
            self.batch.append((topic, data, time.time_ns()))
            self.taken += 1

    def drain(self) -> None:
        """Take every queued message, in the order received, into the batch."""
        got, keep, start = self.batch, self.keep, len(self.batch)
        for topic, sub in self.taps.items():
            take, ty = sub.handle.take_message, sub.msg_type
            while (item := take(ty, True)) is not None:
                if keep(topic, item[0]):
                    got.append((topic, item[0], int(item[1].get("received_timestamp") or 0)))
        if len(got) > start:
            got[start:] = sorted(got[start:], key=itemgetter(2))
            self.taken += len(got) - start

    def flush(self) -> None:
        if self.batch:
            self.feed.put(self.batch)
            self.batch = []

    def on_event(self, data: bytes) -> None:
        t0 = time.thread_time()
        self.drain()  # what came before the event is shown before it
        self.batch.append((topics.EVENTS, data, time.time_ns()))
        if b'"shutdown"' in data:
            self.flush()
            self.finish(0)
        self.cpu += time.thread_time() - t0

    def tick(self) -> None:
        t0, now = time.thread_time(), time.monotonic()
        if now - self.retapped >= RETAP:
            self.retapped = now
            self.retap()
        self.drain()
        self.flush()
        self.cpu += time.thread_time() - t0


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros live_view_node``."""
    run(LiveViewNode)
