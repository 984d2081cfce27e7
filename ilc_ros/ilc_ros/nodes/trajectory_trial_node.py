"""Trajectory trials (``hardware.interface: trajectory``): ilc_ros on a stock
JointTrajectoryController, no Python in the servo loop. Adapter of the core's
:class:`~ilc_ros.core.protocol.jtc_trial.TrajectoryTrials`: samples, a 10 ms timer and the
recorder's answers in; trajectories, reference, memories, events and the run directory out.
"""

from __future__ import annotations

import time
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.laws.learning import MemoryBook
from ilc_ros.core.protocol import actions as pa
from ilc_ros.core.protocol.jtc_plan import make_learner
from ilc_ros.core.protocol.jtc_trial import TrajectoryTrials
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode, run
from ilc_ros.recording.summary import RunSummary, save_memory
from ilc_ros.transport import protocol as pr
from ilc_ros.transport import topics
from ilc_ros.transport.joint_trajectory import points_msg
from ilc_ros.transport.messages import feedforward_msg, ns_time, reference_msg

#: What a JTC subscribes with (rclcpp::SystemDefaultsQoS: reliable, volatile).
TRAJECTORY_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class TrajectoryTrialNode(IlcNode):
    """Runs trials 0..N through ``hardware.trajectory_topic``; writes ``manager.out_dir``."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("trajectory_trials", **kwargs)
        desc, self.built = ParameterDescriptor, JointTrajectory()
        out = self.declare_parameter("manager.out_dir", "", desc(
            description="run directory: summary.json, memory/ (required)")).value
        if not out:
            raise IlcConfigError("manager.out_dir", out, "a run directory is required")
        wait = bool(self.declare_parameter("manager.wait_recorder", False, desc(
            description="wait for the recorder before and after each trial")).value)
        if self.declare_parameter("manager.resume", False, desc(
                description="not supported by trajectory trials")).value:
            raise IlcConfigError("--resume", str(out), "trajectory trials cannot resume yet")
        if self.mode != "hardware":
            raise IlcConfigError("mode", self.mode, "trajectory trials run in hardware mode")
        self.out = Path(str(out))
        self.exp = Experiment(self.cfg)
        learner, iterations = make_learner(self.exp), self.cfg.trial.iterations
        book = MemoryBook(self.exp.make_monitor(), self.exp.zero_memory())
        self.seq = TrajectoryTrials(self.exp, learner, book, iterations, wait_recorder=wait,
                                       clock=lambda: self.get_clock().now().nanoseconds)
        self.summary = RunSummary(self.out, self.mode, self.cfg, duration=self.exp.duration,
                                  iterations=iterations, interface="trajectory",
                                  memory_unit=learner.unit)
        save_memory(self.out, 0, book.memory)
        self.guard, self.t_wall = self.state_guard(self.exp.model), time.perf_counter()
        topic = self.cfg.hardware.trajectory_topic
        self.traj_pub = self.create_publisher(JointTrajectory, topic, TRAJECTORY_QOS)
        self.ref_pub = self.create_publisher(JointTrajectory, topics.REFERENCE, LATCHED_QOS)
        self.ff_pub = self.create_publisher(Float64MultiArray, topics.FEEDFORWARD, LATCHED_QOS)
        self.next_pub = self.create_publisher(Float64MultiArray, topics.FEEDFORWARD_NEXT,
                                              LATCHED_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)
        self.create_subscription(JointState, topics.JOINT_STATES, self.on_sample, STATE_QOS)
        self.create_timer(0.01, self.on_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"{iterations + 1} trials of {self.exp.duration:g} s through "
                               f"{topic} ({learner.__class__.__name__}) into {self.out}")

    def on_sample(self, msg: JointState) -> None:
        if (state := self.admit_state(self.guard, msg, velocity=bool(msg.velocity))) is not None:
            ns, q, v = state
            self.act(self.seq.on_sample(time.monotonic(), ns, q, v))

    def on_tick(self) -> None:
        self.act(self.seq.on_tick(time.monotonic()))

    def on_event(self, msg: String) -> None:
        ev = pr.parse_event(msg)
        if isinstance(ev, pr.Ready) and ev.node == "bag_recorder":
            self.act(self.seq.on_ready(time.monotonic(), ev.trial))
        elif isinstance(ev, pr.Recorded):
            self.act(self.seq.on_recorded(time.monotonic(), ev.trial))

    def act(self, actions: list[pa.JtcAction]) -> None:
        """Carry out the sequencer's actions, in order (a hold goes out first)."""
        for a in actions:
            try:
                self._act(a)
            except IlcError as exc:  # a trajectory that would carry a NaN is not sent
                self.close(f"trial {self.seq.k}: {exc}")

    def _act(self, a: pa.JtcAction) -> None:
        if isinstance(a, pa.SendPoints):
            self.traj_pub.publish(points_msg(a.points, self.joints))
        elif isinstance(a, pa.BuildTrial):
            self.built = points_msg(a.points, self.joints)
        elif isinstance(a, pa.SendTrial):  # the prebuilt trial, stamped now
            self.built.header.stamp = ns_time(a.stamp_ns)
            self.traj_pub.publish(self.built)
        elif isinstance(a, pa.PublishPhase):
            self.ref_pub.publish(reference_msg(a.knots, self.joints, a.start_ns))
            self.ff_pub.publish(feedforward_msg(a.memory))
            self.t_wall = time.perf_counter()
        elif isinstance(a, pa.Send):
            self.events.publish(pr.to_msg(a.event))
        elif isinstance(a, pa.Log):
            self.get_logger().warn(a.text)
        elif isinstance(a, pa.TrialDone):
            self.trial_done(a.result)
        elif isinstance(a, pa.Finish):
            self.close(a.reason if a.code else "")

    def trial_done(self, r: pa.TrialResult) -> None:
        """Publish and store the next memory, write the trial down."""
        self.next_pub.publish(feedforward_msg(r.memory_next))
        if r.index < self.seq.iterations:  # stored before the next trial plays it
            save_memory(self.out, r.index + 1, r.memory_next)
        self.summary.add_trial(r.index, r.rmse, r.status, max_error=r.max_error, samples=r.samples,
                               wall_s=round(time.perf_counter() - self.t_wall, 3), **r.extra)
        self.get_logger().info(f"trial {r.index}/{self.seq.iterations} rmse "
                               f"{[round(x, 5) for x in r.rmse.tolist()]} rad {r.status}")

    def close(self, reason: str = "") -> None:
        """Finish the run: 0, or 1 with ``reason`` (written to the summary)."""
        if reason:
            self.get_logger().fatal(reason)
            self.events.publish(pr.to_msg(pr.Abort(trial=self.seq.k, reason=reason)))
        self.summary.write(finished=not reason, **({"error": reason} if reason else {}))
        self.events.publish(pr.to_msg(pr.Shutdown(trial=self.seq.k)))
        self.finish(1 if reason else 0)


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros trajectory_trial_node``."""
    run(TrajectoryTrialNode)
