"""Iteration manager: runs trials 0..N, scores them, owns and stores the ILC memory.

The protocol is :class:`~ilc_ros.core.protocol.sequencer.Sequencer`'s: this node feeds it and
carries out its actions. The run goes to ``manager.out_dir``: summary.json, memory/.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.protocol import actions as act
from ilc_ros.core.protocol.actions import SystemClock
from ilc_ros.core.protocol.sequencer import Sequencer
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode, run
from ilc_ros.recording.summary import RunSummary, load_memory, resume_point, save_memory
from ilc_ros.transport import topics
from ilc_ros.transport.messages import feedforward_from_msg, feedforward_msg, reference_msg
from ilc_ros.transport.protocol import parse_event, to_msg


class _Store(RunSummary):
    """The sequencer's run store: ``summary.json`` and ``memory/`` in one directory."""

    def save_memory(self, trial: int, memory: np.ndarray) -> None:
        save_memory(self.path.parent, trial, memory)


class IterationManagerNode(IlcNode):
    """The experiment of every config section, written to ``manager.out_dir``."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("iteration_manager", **kwargs)
        out = self.declare_parameter("manager.out_dir", "", ParameterDescriptor(
            description="run directory: summary.json, memory/ (required)")).value
        if not out:
            raise IlcConfigError("manager.out_dir", out, "a run directory is required")
        wait_recorder = bool(self.declare_parameter(
            "manager.wait_recorder", False, ParameterDescriptor(
                description="wait for the recorder's 'recorded' event after each trial")).value)
        self.out = Path(str(out))
        resume = bool(self.declare_parameter("manager.resume", False, ParameterDescriptor(
            description="continue the run in out_dir from its last complete trial")).value)
        exp = Experiment(self.cfg)
        iterations = self.cfg.trial.iterations
        self.summary = _Store(self.out, self.mode, self.cfg, duration=exp.duration,
                              iterations=iterations)
        self.seq = Sequencer(exp, self.cfg, self.mode, self.summary, SystemClock(),
                             wait_recorder)
        self.guard = self.state_guard(exp.model)
        self.phase_ref: JointTrajectory | None = None
        self.ref_pub = self.create_publisher(JointTrajectory, topics.REFERENCE, LATCHED_QOS)
        self.ff_pub = self.create_publisher(Float64MultiArray, topics.FEEDFORWARD, LATCHED_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        self.create_subscription(String, topics.EVENTS,
                                 lambda m: self.act(self.seq.on_event(parse_event(m))), EVENT_QOS)
        self.create_subscription(Float64MultiArray, topics.FEEDFORWARD_NEXT, self.on_next,
                                 LATCHED_QOS)
        if self.mode == "hardware":
            self.create_subscription(JointState, topics.JOINT_STATES, self.on_sample, STATE_QOS)
        else:
            self.create_subscription(Float64MultiArray, topics.TRUE_TRAJECTORY,
                                     self.on_true_trajectory, LATCHED_QOS)
        self.reset_cli = self.create_client(Trigger, topics.RESET_SERVICE)
        self.create_timer(0.05, lambda: self.act(self.seq.tick(self.reset_cli.service_is_ready())),
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        if resume:
            try:
                k, done = resume_point(self.out)
                self.seq.resume(k, done, lambda j: load_memory(self.out, j))
            except (OSError, ValueError, KeyError) as exc:
                raise IlcConfigError("manager.resume", str(self.out),
                                     f"no run to resume: {exc}") from exc
            self.summary.resume_from(done)
        else:
            self.act(self.seq.begin())
        self.get_logger().info(f"{iterations + 1} trials of {exp.duration:g} s; run directory "
                               f"{self.out}; starting at trial {self.seq.k}")

    def on_sample(self, msg: JointState) -> None:
        if (state := self.admit_state(self.guard, msg)) is not None:
            ns, q, v = state
            self.act(self.seq.on_sample(ns, q, v))

    def on_true_trajectory(self, msg: Float64MultiArray) -> None:
        try:
            q = feedforward_from_msg(msg)
        except IlcError as exc:
            if self.seq.state is act.State.RUNNING:
                self.get_logger().warn(f"bad true trajectory: {exc}")
            return
        self.act(self.seq.on_truth(q))

    def on_next(self, msg: Float64MultiArray) -> None:
        try:
            nxt = feedforward_from_msg(msg)
        except IlcError as exc:
            self.act(self.seq.on_bad_update(str(exc)))
            return
        self.act(self.seq.on_update(nxt))

    def on_reset_done(self, fut: object) -> None:
        resp = fut.result()  # type: ignore[attr-defined]
        self.act(self.seq.on_reset(resp is not None and resp.success,
                                   getattr(resp, "message", "")))

    def act(self, actions: list[act.Action]) -> None:
        """Carry out the sequencer's actions, in order."""
        log = self.get_logger()
        for a in actions:
            if isinstance(a, act.Send):
                self.events.publish(to_msg(a.event))
            elif isinstance(a, act.PublishPhase):
                self.phase_ref = reference_msg(a.knots, self.joints, a.start_ns)
                self.ref_pub.publish(self.phase_ref)
                self.ff_pub.publish(feedforward_msg(a.memory))
            elif isinstance(a, act.ResendReference) and self.phase_ref is not None:
                self.ref_pub.publish(self.phase_ref)
            elif isinstance(a, act.CallReset):
                self.reset_cli.call_async(Trigger.Request()).add_done_callback(
                    self.on_reset_done)
            elif isinstance(a, act.Log):  # (rclpy wants one call site per severity)
                if a.level == "info":
                    log.info(a.text)
                elif a.level == "warn":
                    log.warn(a.text, throttle_duration_sec=1.0)
                elif a.level == "error":
                    log.error(a.text)
                else:
                    log.fatal(a.text)
            elif isinstance(a, act.Finish):
                self.finish(a.code)


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros iteration_manager_node``."""
    run(IterationManagerNode)
