"""Synthetic, realistic trial bags for the recording tests and benchmarks (no ROS node is started).

Messages are real ROS messages serialized with ``rclpy.serialization.serialize_message``
(no ``rclpy.init`` needed) and written with :class:`TrialBagWriter` in the order and with
the stamps a lockstep graph run produces them.

Run as ``python -m ilc_ros.testing.synth crash RUN_DIR``, it writes ``trial_0000`` completely, then
writes ``trial_0001`` message by message, printing ``CHUNKS k`` each time a chunk reaches
the file, until it is killed (the fault-injection test).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Duration, Time
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ilc_ros.recording import TrialBagWriter
from ilc_ros.recording.reader import TRUE_JOINT_STATES
from ilc_ros.transport import topics as tp

JOINTS = ["joint1", "joint2", "joint3", "joint4"]
PERIOD_NS = 1_000_000  # 1 kHz
EPOCH_NS = 1_765_000_000_000_000_000  # a wall-clock-like start
CONFIG_YAML = """\
name: synthetic
robot:
  joints: [joint1, joint2, joint3, joint4]
trial:
  duration: 0.5
  rate: 1000.0
  iterations: 2
learning:
  law: paper
  gamma: 0.3
"""


@dataclass
class Trial:
    """What went into one synthetic bag: the arrays the tests compare against.

    All (N, n) arrays are float64 in JOINTS order.
    """

    index: int
    start_ns: int
    t: np.ndarray
    q_des: np.ndarray
    qd_des: np.ndarray
    qdd_des: np.ndarray
    q_true: np.ndarray
    q_meas: np.ndarray
    qd_meas: np.ndarray
    tau_id: np.ndarray
    tau_fb: np.ndarray
    tau_ilc: np.ndarray
    tau_total: np.ndarray
    ff_next: np.ndarray
    counts: dict[str, int]


def _time(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _duration(ns: int) -> Duration:
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def joint_state(stamp_ns: int, names: list[str], position: np.ndarray | None = None,
                velocity: np.ndarray | None = None, effort: np.ndarray | None = None) -> bytes:
    """A serialized sensor_msgs/JointState."""
    m = JointState()
    m.header.stamp = _time(stamp_ns)
    m.name = list(names)
    m.position = [] if position is None else [float(x) for x in position]
    m.velocity = [] if velocity is None else [float(x) for x in velocity]
    m.effort = [] if effort is None else [float(x) for x in effort]
    return serialize_message(m)


def reference(start_ns: int, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> bytes:
    """A serialized trajectory_msgs/JointTrajectory on the 1 kHz grid."""
    m = JointTrajectory()
    m.header.stamp = _time(start_ns)
    m.joint_names = list(JOINTS)
    pts = []
    for i in range(q.shape[0]):
        p = JointTrajectoryPoint()
        p.positions = [float(x) for x in q[i]]
        p.velocities = [float(x) for x in qd[i]]
        p.accelerations = [float(x) for x in qdd[i]]
        p.time_from_start = _duration(i * PERIOD_NS)
        pts.append(p)
    m.points = pts
    return serialize_message(m)


def matrix(a: np.ndarray) -> bytes:
    """A serialized Float64MultiArray with the feedforward layout [samples, joints]."""
    n_s, n = a.shape
    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label="samples", size=n_s, stride=n_s * n),
                    MultiArrayDimension(label="joints", size=n, stride=n)]
    m.data = [float(x) for x in a.reshape(-1)]
    return serialize_message(m)


def vector(v: np.ndarray) -> bytes:
    m = Float64MultiArray()
    m.data = [float(x) for x in v]
    return serialize_message(m)


def event(**fields: object) -> bytes:
    return serialize_message(String(data=json.dumps(fields)))


def clock(ns: int) -> bytes:
    return serialize_message(Clock(clock=_time(ns)))


def make_trial(index: int, n_samples: int = 500, seed: int = 0) -> Trial:
    """The arrays of trial ``index``: eq. 33's trajectory and an error decaying with k."""
    rng = np.random.default_rng(seed + index)
    t = np.arange(n_samples, dtype=np.int64) * PERIOD_NS * 1e-9
    w = np.array([0.4, 0.6, 1.5, 1.0])
    a = np.array([2 * np.pi / 3, np.pi / 4, np.pi / 4, np.pi / 3])
    tt = t[:, None]
    q_des = a * np.sin(w * tt)
    qd_des = a * w * np.cos(w * tt)
    qdd_des = -a * w * w * np.sin(w * tt)
    amp = np.array([0.0145, 0.0217, 0.0262, 0.0191]) * 0.3 ** index
    err = amp * np.sqrt(2) * np.sin(2 * np.pi * 3.0 * tt + np.arange(4)) \
        + 1e-4 * rng.standard_normal((n_samples, 4))
    q_true = q_des - err
    step = 2 * np.pi / 4096
    q_meas = np.round(q_true / step) * step
    qd_meas = qd_des + 1e-3 * rng.standard_normal((n_samples, 4))
    tau_id = 0.1 * np.cos(w * tt) + np.array([0.0, 0.5, 0.2, 0.05])
    tau_fb = 8.0 * err
    tau_ilc = (1.0 - 0.3 ** index) * 0.2 * np.sin(2 * np.pi * 3.0 * tt + np.arange(4) + 0.3)
    tau_total = np.clip(tau_id + tau_fb + tau_ilc, -4.1, 4.1)
    ff_next = tau_ilc + 0.3 * tau_fb
    start_ns = EPOCH_NS + index * 2_000_000_000
    return Trial(index, start_ns, t, q_des, qd_des, qdd_des, q_true, q_meas, qd_meas, tau_id,
                 tau_fb, tau_ilc, tau_total, ff_next, {})


def trial_messages(tr: Trial, *, true_states: bool = True, true_trajectory: bool = True,
                   stale: Trial | None = None) -> list[tuple[str, bytes, int, int]]:
    """(topic, data, log_time_ns, publish_time_ns) of one trial, in receive order.

    ``stale``: a previous trial whose latched ``/sim/true_trajectory`` the recorder receives
    first, as a late-joining transient-local subscriber does.
    """
    s0 = tr.start_ns
    out: list[tuple[str, bytes, int, int]] = []

    def add(topic: str, data: bytes, log_ns: int, pub_ns: int | None = None) -> None:
        out.append((topic, data, log_ns, log_ns if pub_ns is None else pub_ns))

    if stale is not None:
        add(tp.TRUE_TRAJECTORY, matrix(stale.q_true), s0 - 21_000_000)
    add(tp.REFERENCE, reference(s0, tr.q_des, tr.qd_des, tr.qdd_des), s0 - 20_000_000, s0)
    add(tp.FEEDFORWARD, matrix(tr.tau_ilc), s0 - 19_000_000)
    for node in ("id_controller", "pd_controller", "ilc_controller", "sim_plant"):
        add(tp.EVENTS, event(event="ready", trial=tr.index, node=node), s0 - 15_000_000)
    add(tp.EVENTS, event(event="start", trial=tr.index, start_ns=s0,
                        n_samples=int(tr.q_des.shape[0])), s0 - 10_000_000)
    rev = JOINTS[::-1]  # the plant's true state lists joints in another order
    for i in range(tr.q_des.shape[0]):
        st = s0 + i * PERIOD_NS
        rx = st + 40_000
        add(tp.CLOCK, clock(st), rx, st)
        if true_states:
            add(TRUE_JOINT_STATES, joint_state(st, rev, tr.q_true[i, ::-1],
                                                 tr.qd_meas[i, ::-1], tr.tau_total[i, ::-1]),
                rx + 1000, st)
        add(tp.JOINT_STATES, joint_state(st, JOINTS, tr.q_meas[i], tr.qd_meas[i],
                                        tr.tau_total[i]), rx + 2000, st)
        add(tp.EFFORT_ID, joint_state(st, JOINTS, effort=tr.tau_id[i]), rx + 3000, st)
        add(tp.EFFORT_ILC, joint_state(st, JOINTS, effort=tr.tau_ilc[i]), rx + 4000, st)
        add(tp.EFFORT_FB, joint_state(st, JOINTS, effort=tr.tau_fb[i]), rx + 9000, st)
        add(tp.EFFORT_TOTAL, joint_state(st, JOINTS, effort=tr.tau_total[i]), rx + 12000, st)
        add(tp.COMMANDS, vector(tr.tau_total[i]), rx + 12500)
    s_end = s0 + tr.q_des.shape[0] * PERIOD_NS
    if true_trajectory:
        add(tp.TRUE_TRAJECTORY, matrix(tr.q_true), s_end + 200_000)
    add(tp.EVENTS, event(event="plant_done", trial=tr.index, status="ok"), s_end + 300_000)
    rms = np.sqrt(np.mean((tr.q_des - tr.q_true) ** 2, axis=0))
    add(tp.EVENTS, event(event="end", trial=tr.index, status="ok", rmse=[float(x) for x in rms],
                        samples=int(tr.q_des.shape[0])), s_end + 1_000_000)
    add(tp.FEEDFORWARD_NEXT, matrix(tr.ff_next), s_end + 5_000_000)
    add(tp.EVENTS, event(event="learned", trial=tr.index, crc=0), s_end + 5_500_000)
    return out


def run_messages(trials: list[Trial], k: int) -> list[tuple[str, bytes, int, int]]:
    """The messages :func:`write_run` wrote for trial ``k`` (with the stale latched one)."""
    return trial_messages(trials[k], stale=trials[k - 1] if k else None)


#: every topic of the contract, plus the per-sample true state some graphs publish
TOPICS = {**tp.TOPIC_TYPES, TRUE_JOINT_STATES: "sensor_msgs/msg/JointState"}
LATCHED = tuple(dict.fromkeys((*tp.LATCHED_TOPICS, tp.TRUE_TRAJECTORY)))


def write_trial_bag(bag: Path, tr: Trial, *, stale: Trial | None = None,
                    true_states: bool = True, true_trajectory: bool = True) -> Path:
    """Write trial ``tr`` to the bag directory ``bag``; returns ``bag``."""
    msgs = trial_messages(tr, stale=stale, true_states=true_states,
                          true_trajectory=true_trajectory)
    tr.counts = {}
    for topic, *_ in msgs:
        tr.counts[topic] = tr.counts.get(topic, 0) + 1
    with TrialBagWriter(bag, TOPICS, CONFIG_YAML, LATCHED, trial=tr.index) as w:
        for topic, data, log_ns, pub_ns in msgs:
            w.write(topic, data, log_ns, pub_ns)
    return bag


def write_run(run_dir: Path, n_trials: int = 3, n_samples: int = 500) -> list[Trial]:
    """A run directory with ``bags/trial_0000..`` of ``n_trials`` trials."""
    trials = [make_trial(k, n_samples) for k in range(n_trials)]
    for k, tr in enumerate(trials):
        write_trial_bag(run_dir / "bags" / f"trial_{tr.index:04d}", tr,
                        stale=trials[k - 1] if k else None)
    return trials


def _crash_writer(run_dir: Path) -> None:
    """Write trial 0 completely, then trial 1 slowly until killed."""
    write_run(run_dir, n_trials=1)
    tr = make_trial(1, n_samples=20_000)
    w = TrialBagWriter(run_dir / "bags" / "trial_0001", TOPICS, CONFIG_YAML, LATCHED,
                       trial=1, chunk_size=64 * 1024)
    size = w.mcap_path.stat().st_size  # header, config, attachment: on disk already
    chunks = 0
    print("STARTED", flush=True)
    for topic, data, log_ns, pub_ns in trial_messages(tr):
        w.write(topic, data, log_ns, pub_ns)
        new = w.mcap_path.stat().st_size
        if new != size:
            size = new
            chunks += 1
            print(f"CHUNKS {chunks} {sum(w.counts.values())}", flush=True)
            time.sleep(0.01)
    print("DONE", flush=True)  # the test kills the process long before this
    time.sleep(60)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "crash":
        _crash_writer(Path(sys.argv[2]))
    else:
        sys.exit("usage: python -m ilc_ros.testing.synth crash RUN_DIR")
