"""Live view: the running graph, streamed to Foxglove (``run_experiment.py --live``).

Feeds :class:`ilc_ros.live.feed.LiveFeed` from raw (CDR) subscriptions and serves it
with :class:`ilc_ros.live.server.LiveServer`. A per-sample topic is subscribed only
while a client takes a channel made from it: with no client the node holds the events
and the reference only, and the graph's publishers have no extra reader. Those
subscriptions live on a tap node no executor spins; a steady timer takes what has
queued, in bulk, in the order received (as the recorder does, 2 µs a message).

With ``live.progress`` it also writes the running trial's progress (sample k of N, RMSE
so far) to ``<manager.out_dir>/logs/progress.json`` for the runner's terminal line.
"""

from __future__ import annotations

import json
import os
import time
from operator import itemgetter
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import topics
from ilc_ros.conversions import cdr_stamp_ns
from ilc_ros.core.model import resolve_package_uri
from ilc_ros.live.feed import LiveFeed
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode, run

#: Period of the bulk take [s]: lockstep (one 10 ms take of ~70 samples) and real time,
#: where a take shares the plant's thread in the composed layout and must stay short.
DRAIN_PERIOD = {"lockstep": 0.01, "realtime": 0.002, "hardware": 0.002}
#: How often [s] the subscriptions follow the clients, the statics are resent, the
#: progress file is written.
RETAP, STATICS, PROGRESS = 0.1, 1.0, 0.2
_TYPES = {topics.REFERENCE: JointTrajectory, topics.COMMANDS: Float64MultiArray}
_STAMPED = {topics.JOINT_STATES, topics.EFFORT_ID, topics.EFFORT_FB, topics.EFFORT_ILC}


class LiveViewNode(IlcNode):
    """Serves ``live.address`` (empty: no server, progress only)."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("live_view", [], **kwargs)
        p = self.declare_parameter
        address = str(p("live.address", "", ParameterDescriptor(
            description="HOST:PORT of the Foxglove server; empty: none")).value)
        self.progress_to = None
        if bool(p("live.progress", False, ParameterDescriptor(
                description="write logs/progress.json for the runner's line")).value):
            out = str(p("manager.out_dir", "", ParameterDescriptor(
                description="run directory")).value)
            self.progress_to = Path(out) / "logs" / "progress.json"
        self.server = None
        if address:
            from ilc_ros.live.server import LiveServer, parse_address

            self.server = LiveServer(*parse_address(address, "live.address"))
            self.get_logger().info(f"Foxglove server on ws://{address} (port {self.server.port})")
        urdf = resolve_package_uri(self.cfg["robot"]["urdf"])
        s = self.server
        self.feed = LiveFeed(self.joints, urdf, s.emit if s else _drop,
                             s.wanted if s else _never)
        self.tap = Node(f"{self.get_name()}_tap", context=self.context)
        self.taps: dict[str, Any] = {}
        self.last = {"retap": 0.0, "statics": 0.0, "progress": 0.0}
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS, raw=True)
        self.create_timer(DRAIN_PERIOD[self.mode], self.tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.retap()

    def destroy_node(self) -> None:
        if self.server is not None:
            self.server.stop()
        self.tap.destroy_node()
        super().destroy_node()

    def retap(self) -> None:
        """Subscribe to what the clients (and the progress line) need now, and no more."""
        need = (self.feed.sources() | {topics.REFERENCE}) - {topics.EVENTS}
        if self.progress_to is not None:
            need.add(topics.JOINT_STATES)
        for topic in need - set(self.taps):
            qos = LATCHED_QOS if topic in topics.LATCHED_TOPICS else STATE_QOS
            self.taps[topic] = self.tap.create_subscription(
                _TYPES.get(topic, JointState), topic, _untaken, qos, raw=True)
        for topic in set(self.taps) - need:
            self.tap.destroy_subscription(self.taps.pop(topic))

    def drain(self) -> None:
        """Feed every queued message, in the order received."""
        got: list[tuple[int, str, bytes]] = []
        for topic, sub in self.taps.items():
            take, ty = sub.handle.take_message, sub.msg_type
            while (item := take(ty, True)) is not None:
                got.append((int(item[1].get("received_timestamp") or 0), topic, item[0]))
        got.sort(key=itemgetter(0))
        feed = self.feed
        for _, topic, data in got:
            try:
                ns = cdr_stamp_ns(data) if topic in _STAMPED else feed.now_ns
            except ValueError:
                continue
            feed.on_message(topic, data, ns)

    def on_event(self, data: bytes) -> None:
        self.drain()  # what came before the event is shown before it
        self.feed.on_message(topics.EVENTS, data, self.feed.now_ns)
        if b'"shutdown"' in data:
            self.write_progress(done=True)
            self.finish(0)

    def tick(self) -> None:
        now = time.monotonic()
        if now - self.last["retap"] >= RETAP:
            self.last["retap"] = now
            self.retap()
        self.drain()
        if self.server is not None:
            self.server.time(self.feed.now_ns)
            if self.server.rmse_subscribed:
                self.server.rmse_subscribed = False
                self.feed.history()
            if now - self.last["statics"] >= STATICS:
                self.last["statics"] = now
                self.feed.statics()
        if self.progress_to is not None and now - self.last["progress"] >= PROGRESS:
            self.last["progress"] = now
            self.write_progress()

    def write_progress(self, done: bool = False) -> None:
        if self.progress_to is None:
            return
        doc = {**self.feed.progress(), "done": done}
        tmp = self.progress_to.with_suffix(".tmp")
        try:
            tmp.write_text(json.dumps(doc))
            os.replace(tmp, self.progress_to)
        except OSError:
            pass  # the line is a convenience; the run goes on without it


def _untaken(data: bytes) -> None:
    """The tap's subscriptions are drained, never dispatched."""


def _drop(channel: str, data: bytes, log_ns: int) -> None:
    """No server: nothing is sent."""


def _never(channel: str) -> bool:
    return False


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros live_view_node``."""
    run(LiveViewNode)
