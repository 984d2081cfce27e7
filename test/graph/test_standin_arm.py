"""The stand-in arm's own account, and the CPU cap: the tools that judge hardware mode.

``ilc_ros.testing.standin_hardware``'s ``--hard-stops``, ``--limp``, ``--cycle ruw`` and
``--record`` let a test judge a controller by what the arm went through (strikes, peak
speed, the command it was left holding); ``ilc_ros.testing.cpucap`` caps a process tree's
CPU. Here: a limp arm falls onto
a stop without a strike; a large constant effort strikes one and the record says so;
the read-update-write cycle adds one period of delay, in process; nothing passes a stop;
a busy loop in a 30 % cgroup gets about 30 % of a core.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ilc_ros.testing.cpucap import CpuCapUnavailableError, cpu_cap, cpu_seconds, freeze
from ilc_ros.testing.hard_stops import JOINTS, ON_STOP, STOP_LOWER, STOP_UPPER
from ilc_ros.testing.standin_hardware import STRIKE_SPEED, ArmCore

pytestmark = pytest.mark.graph

STANDIN = [sys.executable, "-m", "ilc_ros.testing.standin_hardware"]

#: Publishes one wrong-length message, then EFFORT for SECONDS at 100 Hz, once the arm's
#: subscription has matched, and prints how many of those: python -c PUBLISHER EFFORT
#: SECONDS TAG
PUBLISHER = """
import sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
effort, seconds = [float(x) for x in sys.argv[1].split(",")], float(sys.argv[2])
rclpy.init()
node = rclpy.create_node("effort_publisher")
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(Float64MultiArray, "/effort_controller/commands", qos)
end = time.monotonic() + 30
while pub.get_subscription_count() == 0:
    if time.monotonic() > end:
        sys.exit("the arm never subscribed")
    time.sleep(0.05)
time.sleep(0.5)  # discovery is matched on both sides by now
pub.publish(Float64MultiArray(data=[1.0, 2.0]))
end, n = time.monotonic() + seconds, 0
while time.monotonic() < end:
    pub.publish(Float64MultiArray(data=effort))
    n += 1
    time.sleep(0.01)
time.sleep(0.3)
print("sent", n)
node.destroy_node()
rclpy.try_shutdown()
"""


def _arm(tmp_path: Path, ros_graph: dict[str, str], *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([*STANDIN, "--rate", "200", "--tag", str(tmp_path), *args],
                            env=ros_graph,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _stop(proc: subprocess.Popen[str]) -> str:
    """SIGTERM, as test_hardware.py ends its arm; the process's output."""
    if proc.poll() is None:
        proc.terminate()
    out, _ = proc.communicate(timeout=30)
    return out


def test_limp_arm_falls_onto_a_stop_without_a_strike(tmp_path: Path,
                                                     ros_graph: dict[str, str]) -> None:
    rec = tmp_path / "arm.json"
    arm = _arm(tmp_path, ros_graph, "--limp", "--hard-stops", "--seconds", "2",
               "--record", str(rec))
    try:
        assert arm.wait(timeout=60) == 0, arm.stdout.read() if arm.stdout else ""
    finally:
        out = _stop(arm)
    doc = json.loads(rec.read_text())
    assert doc["final"] and doc["limp"] and doc["hard_stops"], out
    assert doc["end"] == "seconds", doc
    assert doc["states_published"] >= 350, (doc, out)  # 2 s at 200 Hz
    assert doc["commands_received"] == 0 and doc["first_command_time"] is None
    # the project arm's forearm falls onto joint3's upper stop in ~0.7 s, fast, and rests
    assert doc["in_contact"] == [0, 0, 1, 0], doc
    assert abs(doc["q"][2] - STOP_UPPER[2]) <= ON_STOP
    assert doc["impacts_before_command"] and \
        doc["impacts_before_command"][0]["joint"] == "joint3"
    assert doc["strikes"] == [] and doc["strike_count"] == 0 and doc["contact_time"] == 0
    assert doc["peak_velocity_since_command"]["max"] == 0
    assert doc["peak_velocity_overall"]["max"] > STRIKE_SPEED


def test_constant_effort_strikes_a_stop_and_the_record_says_so(
        tmp_path: Path, ros_graph: dict[str, str]) -> None:
    rec = tmp_path / "arm.json"
    arm = _arm(tmp_path, ros_graph, "--hard-stops", "--cycle", "ruw", "--seconds", "60",
               "--record", str(rec))
    try:
        pub = subprocess.run([sys.executable, "-c", PUBLISHER, "0,2.0,0,0", "2",
                              str(tmp_path)], env=ros_graph, capture_output=True,
                             text=True, timeout=60)
        assert pub.returncode == 0, pub.stdout + pub.stderr
        time.sleep(0.6)  # one rewrite of the record while the arm still runs
        live = json.loads(rec.read_text())
    finally:
        out = _stop(arm)
    assert not live["final"] and live["strike_count"] >= 1, live
    doc = json.loads(rec.read_text())
    assert doc["final"] and doc["end"] == "shutdown", out  # written again on SIGTERM
    # 2 N·m on joint2 (and nothing on the others) drives it onto its upper stop, fast
    hits = [s for s in doc["strikes"] if s["joint"] == "joint2"]
    assert hits and hits[0]["stop"] == "upper" and hits[0]["speed"] > 1.0, doc["strikes"]
    assert hits[0]["time"] > doc["first_command_time"]
    assert doc["max_strike_speed"] == max(s["speed"] for s in doc["strikes"])
    assert doc["strike_count"] == len(doc["strikes"])
    peak = doc["peak_velocity_since_command"]
    assert peak["per_joint"][1] >= hits[0]["speed"] and peak["max"] >= peak["per_joint"][1]
    assert doc["in_contact"][1] == 1 and abs(doc["q"][1] - STOP_UPPER[1]) <= ON_STOP
    assert doc["contact_time"] > 0.5  # held on it for most of the 2 s
    lc = doc["last_command"]
    assert lc["effort"] == [0.0, 2.0, 0.0, 0.0]
    assert doc["first_command_time"] <= lc["time"] <= doc["time"]
    assert lc["first_state_affected"] - lc["answers_state"] == 2  # ruw: a period later
    sent = int(pub.stdout.split()[-1])
    # KEEP_LAST 10: a loaded machine that stalls the arm's loop for 100 ms drops some
    assert 0.5 * sent <= doc["commands_valid"] <= sent, (sent, doc["commands_valid"])
    assert doc["commands_received"] == doc["commands_valid"] + 1
    assert doc["wrong_length_commands"] == 1 and doc["non_finite_commands"] == 0
    assert doc["bad_command"] is True


def _states(cycle: str, commands: list[list[float]], k: int, n: int = 6
            ) -> tuple[list[tuple[np.ndarray, np.ndarray, np.ndarray]], ArmCore]:
    """``n`` cycles of a limp arm; ``commands`` arrive one after another right after
    state ``k`` is published. Per state: the true (q, v) when read and the effort
    published with it."""
    core = ArmCore(200, "project", cycle, limp=True)
    states: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def publish(index: int, q: np.ndarray, v: np.ndarray, effort: np.ndarray) -> None:
        assert index == len(states)
        states.append((core.arm.q.copy(), core.arm.v.copy(), effort.copy()))

    for i in range(n):
        core.cycle(i * core.period, publish)
        if i == k:
            for c in commands:
                core.command(c, (i + 0.5) * core.period)
    return states, core


@pytest.mark.parametrize(("cycle", "delay"), [("immediate", 1), ("ruw", 2)])
def test_an_answer_to_state_k_acts_from_cycle_k_plus_1_in_ruw(cycle: str,
                                                              delay: int) -> None:
    """In process, no ROS: a command answering state k first moves state k + 1
    (immediate) or k + 2 (ruw: applied over the period from cycle k + 1's read on)."""
    k = 2
    base, _ = _states(cycle, [], k)
    # two answers before the next read: the newer one is what is applied
    ans, core = _states(cycle, [[0.0, 1.0, 0.0, 0.0], [0.0, 3.0, 0.0, 0.0]], k)
    moved = [i for i, (a, b) in enumerate(zip(ans, base, strict=True))
             if not (np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]))]
    assert moved[0] == k + delay, moved
    np.testing.assert_array_equal(ans[k + delay][2], [0.0, 3.0, 0.0, 0.0])
    np.testing.assert_array_equal(ans[k + delay - 1][2], np.zeros(4))
    lc = core.record()["last_command"]
    assert lc["answers_state"] == k and lc["first_state_affected"] == k + delay


def test_no_joint_passes_a_stop_and_each_strike_is_recorded() -> None:
    """In process: full effort toward a stop on every joint; q stays within the stops at
    every cycle, and each joint's arrival is one strike."""
    core = ArmCore(200, "unseen", hard_stops=True)
    push = [4.1, 4.1, -4.1, 4.1]  # joint1 toward +π.., joint3 toward its lower stop
    qs = []

    def publish(index: int, q: np.ndarray, v: np.ndarray, effort: np.ndarray) -> None:
        qs.append(core.arm.q.copy())

    core.cycle(0.0, publish)
    core.command(push, 0.001)
    for i in range(1, 400):
        core.cycle(i * core.period, publish)
    q = np.array(qs)
    assert np.all(q >= STOP_LOWER) and np.all(q <= STOP_UPPER)
    doc = core.record()
    struck = {s["joint"]: s["stop"] for s in doc["strikes"]}
    assert struck == {"joint1": "upper", "joint2": "upper", "joint3": "lower",
                      "joint4": "upper"}, doc["strikes"]
    assert doc["strike_count"] == 4  # resting on a stop, pushed into it, is no new strike
    assert doc["in_contact"] == [1, 1, -1, 1]
    peak = doc["peak_velocity_since_command"]["per_joint"]
    for s in doc["strikes"]:
        assert s["speed"] <= peak[JOINTS.index(s["joint"])]


def test_hard_stops_change_nothing_away_from_them() -> None:
    """Far from every stop the arm with stops is the arm without, bit for bit."""
    a = ArmCore(200, "heavy", hard_stops=True, limp=True, start=[0.0, 0.0, 0.0, 0.0])
    b = ArmCore(200, "heavy", hard_stops=False, limp=True, start=[0.0, 0.0, 0.0, 0.0])
    for i in range(40):
        a.cycle(i * a.period, lambda *_: None)
        b.cycle(i * b.period, lambda *_: None)
    np.testing.assert_array_equal(a.arm.q, b.arm.q)
    np.testing.assert_array_equal(a.arm.v, b.arm.v)
    assert np.all(np.abs(a.arm.q - STOP_LOWER) > 0.05)  # it stayed away, as meant


def test_a_busy_loop_in_a_30_percent_cgroup_gets_30_percent() -> None:
    with contextlib.ExitStack() as stack:
        try:
            cg = stack.enter_context(cpu_cap(0.3))
        except CpuCapUnavailableError as exc:
            pytest.skip(f"no CPU cap here: {exc}")
        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"],
                               preexec_fn=cg.enter)
        stack.callback(hog.wait)
        stack.callback(hog.kill)
        time.sleep(0.3)
        assert cg.pids() == [hog.pid]
        c0, t0 = cpu_seconds(hog.pid), time.monotonic()
        time.sleep(2.0)
        share = (cpu_seconds(hog.pid) - c0) / (time.monotonic() - t0)
        assert 0.2 <= share <= 0.4, f"{share:.0%} of a core in {cg.describe()}"
        assert cg.stat()["nr_throttled"] > 0
        # and frozen, it gets nothing (a clock tick of slack)
        c0 = cpu_seconds(hog.pid)
        freeze([hog.pid], 0.5)
        assert cpu_seconds(hog.pid) - c0 <= 0.02
    assert not cg.path.exists()  # removed, the hog moved out first
