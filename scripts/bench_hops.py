#!/usr/bin/env python3
"""Control for the separate layout: a bare three-process chain at 1 kHz, with no work in it.

What the separate real-time graph cannot beat on this machine. A "plant" process sleeps
to each 1 ms deadline exactly as the plant node does (:func:`ilc_ros.host.realtime.sleep_until`),
publishes a sample, and counts it on time when its answer is back before the next tick; a
"pd" process republishes each sample, a "mixer" process republishes that, and the plant
hears it: plant -> pd -> mixer -> plant, the separate graph's critical path, through the
same middleware, QoS, executor and scheduling (SCHED_FIFO where permitted), with no
computation at all. Prints one JSON line (on-time share, answer latency p50/p99 [ms]).

Usage: ``.venv/bin/python scripts/bench_hops.py [--duration 10] [--rt-priority 20]
[--hops 2]`` (``--hops``: relay processes between the plant and itself).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time

import _bench
import numpy as np

PERIOD = 1e-3


def _qos():  # type: ignore[no-untyped-def]
    from ilc_ros.nodes._common import STATE_QOS
    return STATE_QOS


def relay(src: str, dst: str, priority: int, duration: float) -> None:
    """Republish every message of ``src`` on ``dst`` until ``duration`` [s] have passed."""
    from ilc_ros.host.realtime import NODE_RTTIME_US, apply_priority
    apply_priority(priority, NODE_RTTIME_US)
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node("relay_" + dst.strip("/").replace("/", "_"))
    pub = node.create_publisher(JointState, dst, _qos())
    node.create_subscription(JointState, src, pub.publish, _qos(), raw=True)
    ex = EventsExecutor()
    ex.add_node(node)
    end = time.monotonic() + duration
    try:
        while time.monotonic() < end:
            ex.spin_until_future_complete(Future(), timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    node.destroy_node()
    rclpy.try_shutdown()


def plant(first: str, last: str, priority: int, duration: float) -> dict[str, float]:
    """Publish on ``first`` at 1 kHz, hear ``last``; the on-time figures."""
    from ilc_ros.host.realtime import NODE_RTTIME_US, apply_priority, sleep_until
    apply_priority(priority, NODE_RTTIME_US)
    import rclpy
    from ilc_ros.nodes._common import WAKE_GUARD
    from ilc_ros.transport.cdr import JointStateWriter, cdr_stamp_ns
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node("hops_plant")
    pub = node.create_publisher(JointState, first, _qos())
    n = int(duration / PERIOD)
    sent = np.full(n, np.nan)
    back = np.full(n, np.nan)

    def heard(data: bytes) -> None:
        i = cdr_stamp_ns(data) // 1_000_000
        if 0 <= i < n and np.isnan(back[i]):
            back[i] = time.perf_counter()

    node.create_subscription(JointState, last, heard, _qos(), raw=True)
    writer = JointStateWriter(["j1", "j2", "j3", "j4"])
    zeros = np.zeros(4)
    ex = EventsExecutor()
    ex.add_node(node)
    give_up = time.monotonic() + 30.0
    while pub.get_subscription_count() < 1 or node.count_publishers(last) < 1:
        if time.monotonic() > give_up:
            raise SystemExit("bench_hops: the relay processes never connected")
        ex.spin_until_future_complete(Future(), timeout_sec=0.1)
    ex.spin_until_future_complete(Future(), timeout_sec=1.0)  # let discovery settle
    due = time.perf_counter() + 0.01
    on_time = checked = 0
    i = 0
    while i < n:
        rem = due - time.perf_counter()
        if rem > WAKE_GUARD:
            ex.spin_until_future_complete(Future(), timeout_sec=rem - WAKE_GUARD)
            continue
        sleep_until(due)
        ex.spin_until_future_complete(Future(), timeout_sec=0.0)
        if i > 0:
            checked += 1
            on_time += not np.isnan(back[i - 1])
        late = int((time.perf_counter() - due) / PERIOD)  # whole periods lost: skipped
        if late:
            checked += late
            i += late
            due += late * PERIOD
            if i >= n:
                break
        pub.publish(writer.state(i * 1_000_000, zeros, zeros, zeros))
        sent[i] = time.perf_counter()
        i += 1
        due += PERIOD
    ex.spin_until_future_complete(Future(), timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()
    lat = (back - sent)[~np.isnan(back) & ~np.isnan(sent)] * 1e3
    p50, p99 = _bench.percentiles(lat, empty=-1.0)
    return {"on_time": on_time / max(checked, 1),
            "latency_p50_ms": p50, "latency_p99_ms": p99,
            "answered": float(lat.size / max(np.count_nonzero(~np.isnan(sent)), 1))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="chain run [s]")
    ap.add_argument("--rt-priority", type=int, default=20, help="SCHED_FIFO priority (0: none)")
    ap.add_argument("--hops", type=int, default=2, help="relay processes (pd, mixer)")
    ap.add_argument("--role", nargs=3, metavar=("SRC", "DST", "DURATION"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.role:
        relay(a.role[0], a.role[1], a.rt_priority, float(a.role[2]))
        return 0
    if a.duration <= 0 or a.hops < 1:
        ap.error("--duration must be > 0 and --hops >= 1")
    names = ["/hops/plant"] + [f"/hops/relay{k}" for k in range(a.hops)]
    relays = [subprocess.Popen(
        [sys.executable, __file__, "--rt-priority", str(a.rt_priority), "--role", names[k],
         names[k + 1], str(a.duration + 20.0)], env=_bench.ros_env()) for k in range(a.hops)]
    try:
        fig = plant(names[0], names[-1], a.rt_priority, a.duration)
    finally:
        for p in relays:
            p.send_signal(signal.SIGINT)
        for p in relays:
            p.wait()
    print(json.dumps({"hops": a.hops, "rt_priority": a.rt_priority, **fig}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
