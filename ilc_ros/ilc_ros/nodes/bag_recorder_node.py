"""Trial recorder: every topic of the contract, one rosbag2 MCAP directory per trial.

Which trial's bag is open, what goes in it and when it closes (then ``recorded``) is
:class:`ilc_ros.recording.trials.TrialBags`'s; the bags are written by
:class:`~ilc_ros.recording.offload.BagWriterProcess` on the other core. This node
subscribes ``raw=True`` to every recorded topic (the CDR bytes are written unchanged,
nothing is converted twice) and answers ``ready`` once their publishers are known.

The recorded topics are taken in bulk every :data:`DRAIN_PERIOD`, not dispatched one
executor callback per message: their subscriptions live on a tap node no executor
spins, and a steady timer takes whatever has queued (2 µs a message, against about 15 µs
for an EventsExecutor callback), in the order the middleware received it. That is what
lets the recorder share the composed graph's one thread (measured: see docs/benchmarks.md).
In the composed layout, the topics the process serves itself reach the recorder in
process (:mod:`ilc_ros.nodes._local`): a list append each, and no DDS reader.

An error of the bag writing (a full disk) stops the recording, never this process: it may
hold the arm's controllers (:mod:`ilc_ros.recording.trials`); exit code 1 at shutdown.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.nodes import _local
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode, run, untaken
from ilc_ros.recording.offload import BagWriterProcess, OffloadedBag
from ilc_ros.recording.reserve import reserve_size
from ilc_ros.recording.trials import BagFailed, Outcome, TrialBags, recorded_topics
from ilc_ros.transport import topics
from ilc_ros.transport.protocol import Ready, Shutdown, parse_event, to_msg

_TYPES = {"sensor_msgs/msg/JointState": JointState, "rosgraph_msgs/msg/Clock": ClockMsg,
          "std_msgs/msg/Float64MultiArray": Float64MultiArray, "std_msgs/msg/String": String,
          "trajectory_msgs/msg/JointTrajectory": JointTrajectory}
#: Period of the bulk take [s]: at a lockstep rate of 7,000 samples/s, 70 per topic, far
#: inside the 2,000-deep history of the per-sample topics. In real time on the composed
#: graph's thread, 2 ms: a take of 10 ms of samples held the thread for 0.5-0.9 ms, and
#: the plant's tick after it came late.
DRAIN_PERIOD = {"lockstep": 0.01, "realtime": 0.002, "hardware": 0.002}


class BagRecorderNode(IlcNode):
    """Writes ``bags/trial_XXXX`` under ``manager.out_dir``."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("bag_recorder", **kwargs)
        out = self.declare_parameter("manager.out_dir", "", ParameterDescriptor(
            description="run directory; bags go to its bags/ (required)")).value
        if not out:
            raise IlcConfigError("manager.out_dir", out, "a run directory is required")
        waited = bool(self.declare_parameter("manager.wait_recorder", False).value)
        bags = Path(str(out)) / "bags"
        bags.mkdir(parents=True, exist_ok=True)
        self.config_yaml = yaml.safe_dump(self.cfg.to_dict(), sort_keys=False)
        self.recorded = recorded_topics(self.mode)
        if self.mode == "hardware" and self.cfg.hardware.interface == "trajectory":
            self.recorded = topics.trajectory_recorded(self.cfg.hardware.trajectory_topic)
        self.latched = [t for t in topics.LATCHED_TOPICS if t in self.recorded]
        self.worker = BagWriterProcess()  # writes the bags, on the other core
        self.bags = TrialBags(bags, self.recorded, self.mode == "lockstep", self.open_bag,
                              self.get_name(), waited)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        # Never added to an executor: drain() takes its messages (see the module notes).
        self.tap = Node(f"{self.get_name()}_tap", context=self.context)
        self.taps: list[tuple[str, Any]] = []
        #: what the nodes of this process served in process since the last drain
        self.local: list[tuple[int, str, bytes]] = []
        bus = _local.BUS
        for topic, ty in self.recorded.items():
            if bus is not None and bus.carries(topic):
                bus.subscribe(topic, functools.partial(self._local_message, topic))
                continue
            qos = LATCHED_QOS if topic in topics.LATCHED_TOPICS else (
                EVENT_QOS if topic == topics.EVENTS else STATE_QOS)
            self.taps.append((topic, self.tap.create_subscription(
                _TYPES[ty], topic, untaken, qos, raw=True)))
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)
        # (its own process, separate layout: the lockstep period; it wakes less often)
        self.steady_timer(DRAIN_PERIOD[self.mode if bus is not None else "lockstep"], self.tick)

    def open_bag(self, path: Path, trial: int) -> OffloadedBag:
        reserve = reserve_size(self.cfg.n_samples, len(self.joints))  # reserve.py
        return OffloadedBag(self.worker, path, self.recorded, self.config_yaml,
                            latched=self.latched, trial=trial, reserve=reserve)

    def destroy_node(self) -> None:
        self.tap.destroy_node()
        self.worker.stop()  # a bag still open stays unfinished: the runner recovers it
        super().destroy_node()

    def _local_message(self, topic: str, data: bytes) -> None:
        self.local.append((time.time_ns(), topic, data))

    def drain(self) -> list[Outcome]:
        """Take every queued recorded message and write it, in the order received."""
        got, self.local = self.local, []
        for topic, sub in self.taps:
            take, ty = sub.handle.take_message, sub.msg_type
            while (item := take(ty, True)) is not None:
                got.append((int(item[1].get("received_timestamp") or 0), topic, item[0]))
        return self.bags.take(got, time.time_ns(), time.monotonic()) if got else []

    def on_event(self, msg: String) -> None:
        ev = parse_event(msg)
        # what came before this event belongs to the bag open now
        self.safely(lambda: [*self.drain(), *self.bags.event(ev, time.monotonic())])
        if isinstance(ev, Shutdown):
            self.finish(0 if self.bags.failed is None else 1)

    def tick(self) -> None:
        self.safely(lambda: [*self.drain(), *self.bags.due(time.monotonic())])

    def safely(self, step: Callable[[], list[Outcome]]) -> None:
        """A step of the policy, its outcomes carried out; an error stops the recording."""
        try:
            outcomes = step()
        except (IlcError, OSError) as exc:
            outcomes = self.bags.stop(str(exc))
        self.emit(outcomes)

    def emit(self, outcomes: list[Outcome]) -> None:
        """Publish what the policy asks for; a failure is logged, as one line, once."""
        for o in outcomes:
            if isinstance(o, BagFailed):
                self.get_logger().error(o.why)
            elif isinstance(o, Ready) and (missing := [
                    t for t in self.bags.awaited if self.count_publishers(t) == 0]):
                self.get_logger().info(f"waiting for publishers of {missing}",
                                       throttle_duration_sec=2.0)
            else:
                self.events.publish(to_msg(o))


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros bag_recorder_node``."""
    run(BagRecorderNode)
