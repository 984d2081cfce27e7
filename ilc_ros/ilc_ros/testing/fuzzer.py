"""Publishes malformed /joint_states and /effort_controller/commands during a trial.

Used by test/graph/test_safety.py (issue 5, must-show 3) and scripts/bench_graph.py.
Every message it sends is malformed in one of the ways the issue lists: NaN or inf, the
wrong length, unknown or missing joint names, a stamp older than the graph's latest
sample, or an absurd magnitude. Meanwhile it checks what the graph itself publishes:
every stamped command on /ilc/effort/total (the mixer's only) and the plant's true
trajectory must be finite. Writes a JSON report.

Usage: python -m ilc_ros.testing.fuzzer --count 12000 --report out.json [--tag TEXT]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from ilc_ros.host.realtime import NODE_RTTIME_US, apply_priority
from ilc_ros.transport.protocol import End, PlantDone, Started, parse_event

JOINTS = ["joint1", "joint2", "joint3", "joint4"]
NAN, INF = float("nan"), float("inf")
BURST = 32  # messages per burst: this one-thread process also receives 2,000 msgs/s


class Fuzzer(Node):
    def __init__(self) -> None:
        super().__init__("fuzzer")
        # The writer keeps every sample until all readers have it: with a short history a
        # slow reader (the other fuzzer, a busy node) made the writer overwrite samples
        # before PD had them, and PD counted only 80% of what was sent (seen in CI).
        qos = QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.js_pub = self.create_publisher(JointState, "/joint_states", qos)
        self.cmd_pub = self.create_publisher(Float64MultiArray, "/effort_controller/commands",
                                             qos)
        self.latest_ns = 0
        self.trial_running = False
        self.ended = False
        self.totals = 0
        self.bad_totals = 0
        self.truth_finite: bool | None = None
        self.create_subscription(JointState, "/joint_states", self.on_state, 2000)
        self.create_subscription(JointState, "/ilc/effort/total", self.on_total, 2000)
        self.create_subscription(String, "/ilc/trial_events", self.on_event, 200)
        self.create_subscription(Float64MultiArray, "/sim/true_trajectory", self.on_truth,
                                 latched)

    def on_state(self, msg: JointState) -> None:
        ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if list(msg.name) == JOINTS and len(msg.position) == 4:
            self.latest_ns = max(self.latest_ns, ns)
            # Samples flow only in a trial: a fuzzer whose event reader matched after the
            # one 'started' (seen in CI, separate layout) starts on the samples instead.
            self.trial_running = self.trial_running or not self.ended

    def on_total(self, msg: JointState) -> None:
        self.totals += 1
        if not all(math.isfinite(x) for x in msg.effort):
            self.bad_totals += 1

    def on_event(self, msg: String) -> None:
        ev = parse_event(msg)
        if isinstance(ev, Started):
            self.trial_running = True
        elif isinstance(ev, PlantDone | End):
            self.trial_running = False
            self.ended = True

    def on_truth(self, msg: Float64MultiArray) -> None:
        # Rows of samples never run (an aborted trial) are all NaN by design; every
        # sample that ran must be finite.
        q = np.asarray(msg.data).reshape(-1, len(JOINTS))
        ran = ~np.all(np.isnan(q), axis=1)
        self.truth_finite = bool(ran.any() and np.all(np.isfinite(q[ran])))

    def stamp(self, back: bool) -> Time:
        ns = max(self.latest_ns - (500_000_000 if back else 0), 0)
        return Time(sec=ns // 10**9, nanosec=ns % 10**9)

    def bad_state(self, k: int) -> tuple[str, JointState]:
        good = [0.0, 0.0, 0.0, 0.0]
        kind = ("nan", "inf", "length", "unknown", "missing", "backwards", "absurd")[k % 7]
        msg = JointState()
        msg.header.stamp = self.stamp(back=kind == "backwards")
        msg.name = JOINTS
        msg.position, msg.velocity, msg.effort = list(good), list(good), list(good)
        if kind == "nan":
            msg.position = [0.0, NAN, 0.0, 0.0]
        elif kind == "inf":
            msg.velocity = [INF, 0.0, 0.0, 0.0]
        elif kind == "length":
            msg.position = [0.0, 0.0, 0.0]
        elif kind == "unknown":
            msg.name = ["a", "b", "c", "d"]
        elif kind == "missing":
            msg.name, msg.position, msg.velocity = JOINTS[:3], good[:3], good[:3]
        elif kind == "absurd":
            msg.position = [1e9, -1e9, 1e12, 3e300]
        return f"state_{kind}", msg

    def bad_command(self, k: int) -> tuple[str, Float64MultiArray]:
        kind = ("nan", "inf", "length", "empty", "absurd")[k % 5]
        data = {"nan": [NAN, 0.0, 0.0, 0.0], "inf": [0.0, 0.0, -INF, 0.0],
                "length": [0.1, 0.1, 0.1], "empty": [], "absurd": [1e6, 0.0, 0.0, -1e9]}[kind]
        msg = Float64MultiArray()
        msg.data = data
        return f"command_{kind}", msg


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=12000)
    ap.add_argument("--report", required=True)
    ap.add_argument("--rate", type=float, default=1000.0,
                    help="messages per second: fuzz, not a flood that starves the graph")
    ap.add_argument("--seconds", type=float, default=120.0, help="give up after this long")
    ap.add_argument("--topics", choices=("states", "commands", "both"), default="both",
                    help="which topic(s) to fuzz: one process each publishes faster")
    ap.add_argument("--tag", default="", help="ignored: lets a test find its processes")
    ap.add_argument("--rt-priority", type=int, default=0,
                    help="SCHED_FIFO priority: the graph's own in real time (see main)")
    a = ap.parse_args()
    # A normal-priority DDS peer of SCHED_FIFO nodes on 2 cores livelocked the graph once
    # (two nodes at 100 % CPU, nothing logged, fuzzers starved): share the nodes'
    # priority, the way a node applies it (nodes._common.realtime_priority), so a waiter
    # that yields lets this process run.
    apply_priority(a.rt_priority, NODE_RTTIME_US)
    rclpy.init()
    node = Fuzzer()
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    sent: dict[str, int] = {}  # only while a trial runs
    end = time.monotonic() + a.seconds
    t_next = 0.0
    try:
        while time.monotonic() < end and not node.ended:
            ex.spin_once(timeout_sec=0.001)
            if not node.trial_running or sum(sent.values()) >= a.count:
                continue
            if (now := time.monotonic()) < t_next:
                continue
            t_next = max(t_next, now - 0.1) + BURST / a.rate
            k = sum(sent.values())
            # Bursts of interleaved states and commands at --rate on average.
            for j in range(BURST):
                state = bool(j % 2) if a.topics == "both" else a.topics == "states"
                kind, msg = node.bad_state(k + j) if state else node.bad_command(k + j)
                (node.js_pub if state else node.cmd_pub).publish(msg)
                sent[kind] = sent.get(kind, 0) + 1
        t_wait = time.monotonic() + 10.0  # the plant's truth comes at the trial's end
        while node.truth_finite is None and time.monotonic() < t_wait:
            ex.spin_once(timeout_sec=0.05)
    finally:
        with open(a.report, "w") as fh:
            total = sum(sent.values())
            json.dump({"sent": sent, "sent_total": total, "during_trial": total,
                       "totals": node.totals, "bad_totals": node.bad_totals,
                       "truth_finite": node.truth_finite}, fh)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
