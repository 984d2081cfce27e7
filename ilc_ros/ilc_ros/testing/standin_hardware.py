"""A stand-in for a ros2_control OpenManipulator-X: not sim_plant_node.

Its own plant (the core's, with other friction, a payload, heavier links and the
gearbox's reflected rotor inertia), stepping on the wall clock at ``--rate`` Hz, holding
the latest ``/effort_controller/commands`` (zero-order hold, as a JointGroupEffortController
does) and publishing ``/joint_states`` stamped with the wall time, in a joint order of its
own. No reset service, no /clock: what a real arm offers.

Options for judging a controller by what the arm went through (all off by default, so the
default run is the one test_hardware.py and bench_standin.py have always had):

``--cycle ruw``
    ros2_control's read-update-write: each period the state is read, published stamped
    with the read time, and the newest command that had arrived *before* that read is
    applied for the period. A command answering state k acts from cycle k+1 on (state
    k+2 is the first it moves). The default, ``immediate``, steps the plant with the
    newest command right before publishing, so the answer to state k moves state k+1.
``--hard-stops``
    Joint hard stops ``STOP_MARGIN`` beyond the URDF's limits (see ``STOP_LOWER`` and
    ``STOP_UPPER``), as a perfectly inelastic contact inside the plant's integration
    (:class:`~ilc_ros.testing.hard_stops.StoppedPlant`).
``--limp``
    Zero torque before the first command (a JointGroupEffortController just activated:
    the arm falls under gravity, onto its stops with ``--hard-stops``), instead of a
    servo holding its pose until the first command.
``--start q1,q2,q3,q4``
    The start pose [rad] (default: the variant's). Write ``--start=-0.5,...`` for a
    negative first value, or argparse takes it for an option.
``--record FILE``
    The arm's own record as JSON (see :meth:`ArmCore.record`), rewritten every 0.5 s and
    at exit (SIGINT and SIGTERM too), so even a SIGKILL leaves one at most 0.5 s old.

Usage: python -m ilc_ros.testing.standin_hardware --rate 200 --seconds 300
[--variant unseen] [--cycle ruw] [--hard-stops] [--limp] [--start=q1,q2,q3,q4]
[--record arm.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ilc_ros.host.realtime import lock_memory
from ilc_ros.testing.hard_stops import (
    JOINTS,
    STOP_LOWER,
    STOP_MARGIN,
    STOP_UPPER,
    StoppedPlant,
)

PUBLISHED_ORDER = ["joint4", "joint2", "joint1", "joint3"]  # names, not positions, count
CYCLES = ("immediate", "ruw")

#: Reaching a stop faster than this [rad/s] is a strike; slower is setting down on it.
STRIKE_SPEED = 0.2
#: At most this many strikes are listed in the record; ``strike_count`` counts them all.
MAX_LISTED = 1000
WRITE_EVERY = 0.5  # s between rewrites of --record
LATE_LISTED = 0.02  # s: a cycle this late is listed in the record's late_cycles

#: The project's stand-in, one the project has never seen (its own payload, link masses,
#: friction and armature, and a start far from q_d(0)) and a heavy one (a 90 g payload
#: off the end-effector frame's origin, the most inertia, armature and friction): plant
#: keys and start pose. All stay within an OpenManipulator-X's: links 10-30 % over the
#: URDF (the real arm weighs ~0.1 kg more), a 50-90 g payload, Coulomb friction inside
#: the 0.015-0.11 N·m a third party identified on a real arm, armature 0.0025-0.008 kg·m²
#: (J_rotor times 353.5², not published), the encoder's 1.534 mrad and the bus's
#: 0.024 rad/s steps. Gravity at joint2, arm stretched out: 1.18 N·m (project), 1.35
#: (unseen), 1.39 (heavy), inside hardware.yaml's 1.5 N·m effort limit.
VARIANTS: dict[str, tuple[dict[str, object], list[float]]] = {
    "project": ({
        "mass_scale": 1.15, "inertia_scale": 1.25, "viscous": [0.2, 0.35, 0.25, 0.2],
        "coulomb": [0.08, 0.08, 0.06, 0.06], "payload_mass": 0.05,
        "payload_com": [0.02, 0.0, 0.0], "armature": [0.004, 0.004, 0.004, 0.003],
        "substeps": 20, "sensor_resolution": 1.5339808e-3,
        "velocity_resolution": 0.02398}, [0.3, -0.6, 0.5, 0.2]),
    "unseen": ({
        "mass_scale": 1.3, "inertia_scale": 1.1, "viscous": [0.15, 0.45, 0.3, 0.12],
        "coulomb": [0.05, 0.1, 0.08, 0.04], "payload_mass": 0.06,
        "payload_com": [0.03, 0.0, 0.01], "armature": [0.006, 0.005, 0.003, 0.0025],
        "substeps": 20, "sensor_resolution": 1.5339808e-3,
        "velocity_resolution": 0.023981}, [-0.5, 0.6, -0.4, -0.6]),
    "heavy": ({
        "mass_scale": 1.2, "inertia_scale": 1.4, "viscous": [0.25, 0.5, 0.4, 0.18],
        "coulomb": [0.1, 0.11, 0.09, 0.05], "payload_mass": 0.09,
        "payload_com": [0.035, 0.01, -0.02], "armature": [0.008, 0.007, 0.005, 0.003],
        "substeps": 20, "sensor_resolution": 1.5339808e-3,
        "velocity_resolution": 0.02398}, [0.9, 0.2, 0.3, -0.9]),
}


def _impact(t: float, j: int, speed: float, side: int) -> dict[str, object]:
    return {"time": round(t, 6), "joint": JOINTS[j], "speed": round(speed, 6),
            "stop": "lower" if side < 0 else "upper"}


class ArmCore:
    """The arm without ROS: plant, command hold, cycle order and the arm's record.

    Times are the arm's clock [s]: 0 at the start of the loop, the cycles at multiples
    of the period; ``started_wall`` in the record maps them onto stamps.
    """

    def __init__(self, rate: float, variant: str = "project", cycle: str = "immediate",
                 hard_stops: bool = False, limp: bool = False,
                 start: Sequence[float] | None = None) -> None:
        if cycle not in CYCLES:
            raise ValueError(f"cycle must be one of {CYCLES}, not {cycle!r}")
        plant, default_start = VARIANTS[variant]
        self.variant, self.rate, self.cycle_mode = variant, rate, cycle
        self.limp, self.hard_stops = limp, hard_stops
        self.period = 1.0 / rate
        self.start = [float(x) for x in (default_start if start is None else start)]
        stops = (STOP_LOWER, STOP_UPPER) if hard_stops else None
        if len(self.start) != 4 or not all(map(math.isfinite, self.start)):
            raise ValueError(f"start needs 4 finite values, not {self.start}")
        if stops is not None and (np.any(np.array(self.start) < stops[0])
                                  or np.any(np.array(self.start) > stops[1])):
            raise ValueError(f"start {self.start} is beyond the hard stops "
                             f"{stops[0].tolist()}..{stops[1].tolist()}")
        self.arm = StoppedPlant(plant, self.period, stops)
        self.arm.reset(self.start)
        self.cmd = np.zeros(4)
        self.cmd_seq = 0  # valid commands so far; the one held is number cmd_seq
        self.published = 0  # states published; the newest is number published - 1
        self.started_wall = time.time()
        # the record
        self.received = self.non_finite = self.wrong_length = 0
        self.first_command: float | None = None
        self.last_command: dict[str, Any] | None = None
        self.peak_all = np.zeros(4)
        self.peak_cmd = np.zeros(4)
        self.strikes: list[dict[str, object]] = []
        self.strike_count = 0
        self.max_strike = 0.0
        self.before: list[dict[str, object]] = []
        self.contact_time = 0.0
        self.now = 0.0
        self.max_late = 0.0  # s: the latest a cycle ran after its time (main's loop)
        self.late: list[dict[str, float]] = []  # cycles over LATE_LISTED late (main's loop)
        self.trace: list[list[float]] | None = None  # t, q, v, command per state (--trace)
        self.end = ""  # why the loop ended: seconds, shutdown (SIGINT/SIGTERM), SIGINT

    def command(self, data: Sequence[float], now: float) -> None:
        """A message on /effort_controller/commands at ``now``: held if valid, else counted
        and ignored (as the JointGroupEffortController drops a wrong-length one)."""
        self.received += 1
        a = np.asarray(data, dtype=np.float64)
        if a.shape != (4,):
            self.wrong_length += 1
            return
        if not np.all(np.isfinite(a)):
            self.non_finite += 1
            return
        self.cmd = a
        self.cmd_seq += 1
        if self.first_command is None:
            self.first_command = now
        self.last_command = {"effort": a.tolist(), "time": now,
                             "answers_state": self.published - 1,
                             "first_state_affected": None, "seq": self.cmd_seq}

    def cycle(self, now: float,
              publish: Callable[[int, np.ndarray, np.ndarray, np.ndarray], None]) -> None:
        """One period at ``now`` [s]: ``publish(index, q, v, effort)`` the state, and step.

        ``immediate``: step over the period ending now with the newest command, then read.
        ``ruw``: take the newest command, read and publish, then step over the period
        starting now with that command, as ros2_control's read-update-write loop does.
        """
        self.now = now
        if self.cycle_mode == "ruw":
            cmd, seq = self.cmd, self.cmd_seq  # arrived before this read
            index = self._read(publish)
            self._advance(cmd, seq, now, index + 1)
        else:
            self._advance(self.cmd, self.cmd_seq, now - self.period, self.published)
            self._read(publish)

    def _read(self, publish: Callable[[int, np.ndarray, np.ndarray, np.ndarray], None]
              ) -> int:
        q, v = self.arm.measure()
        index = self.published
        if self.trace is not None:
            self.trace.append([self.now, *q, *v, *self.cmd])
        publish(index, q, v, self.arm.last_effort)
        self.published += 1
        return index

    def _advance(self, cmd: np.ndarray, seq: int, t0: float, affects: int) -> None:
        """Step with ``cmd`` (command number ``seq``), which first shows in state
        ``affects``."""
        if seq == 0 and not self.limp:
            return  # a servo in position mode, holding where it was left
        since = self.first_command is not None
        rep = self.arm.step(cmd, t0)
        lc = self.last_command
        if lc is not None and seq == lc["seq"] and lc["first_state_affected"] is None:
            lc["first_state_affected"] = affects
        self.peak_all = np.maximum(self.peak_all, rep.peak)
        if since:
            self.peak_cmd = np.maximum(self.peak_cmd, rep.peak)
            self.contact_time += rep.contact_time
        for t, j, speed, side in rep.impacts:
            if speed <= STRIKE_SPEED:
                continue
            hit = _impact(t, j, speed, side)
            if not since:  # falling onto a stop before any command: not the controller's
                if len(self.before) < MAX_LISTED:
                    self.before.append(hit)
                continue
            self.strike_count += 1
            self.max_strike = max(self.max_strike, speed)
            if len(self.strikes) < MAX_LISTED:
                self.strikes.append(hit)

    def record(self, final: bool = False) -> dict[str, Any]:
        """The arm's record (JSON-ready). Times on the arm's clock [s], speeds [rad/s].

        - the run: ``joints``, ``variant``, ``rate``, ``cycle``, ``limp``, ``hard_stops``,
          ``start``, ``stops`` ({lower, upper} or null), ``strike_speed_threshold``,
          ``started_wall`` (epoch s at the clock's 0), ``time`` (of the newest cycle),
          ``final`` (written at exit), ``end`` (why: "seconds", "shutdown" for SIGINT or
          SIGTERM, "SIGINT"; null until final), ``max_cycle_lateness`` [s],
          ``states_published``;
        - commands: ``first_command_time`` (null: none), ``commands_received`` (every
          message), ``commands_valid``, ``non_finite_commands``, ``wrong_length_commands``,
          ``bad_command`` (any of those two), ``last_command`` ({effort, time,
          answers_state: the newest state published when it came, first_state_affected:
          the first state it moved, null until applied} or null);
        - what the arm went through: ``peak_velocity_since_command`` and
          ``peak_velocity_overall`` ({per_joint, max, joint}); ``strikes`` (the first
          ``MAX_LISTED`` of [{time, joint, speed, stop: lower|upper}], from the first
          command on, faster than ``STRIKE_SPEED``), ``strike_count``, ``max_strike_speed``,
          ``impacts_before_command`` (the same, before it: not strikes), ``contact_time``
          (s on any stop since the first command), ``in_contact`` (per joint -1/0/+1 now),
          ``q`` and ``v`` (the true state now).
        """
        lc = None
        if self.last_command is not None:
            lc = {k: v for k, v in self.last_command.items() if k != "seq"}

        def peaks(p: np.ndarray) -> dict[str, object]:
            return {"per_joint": [round(float(x), 6) for x in p],
                    "max": round(float(p.max()), 6), "joint": JOINTS[int(p.argmax())]}

        return {
            "joints": JOINTS, "variant": self.variant, "rate": self.rate,
            "cycle": self.cycle_mode, "limp": self.limp, "hard_stops": self.hard_stops,
            "start": self.start,
            "stops": ({"lower": STOP_LOWER.tolist(), "upper": STOP_UPPER.tolist()}
                      if self.hard_stops else None),
            "strike_speed_threshold": STRIKE_SPEED,
            "started_wall": self.started_wall, "time": round(self.now, 6), "final": final,
            "end": self.end if final else None,
            "max_cycle_lateness": round(self.max_late, 6),
            "late_cycles": self.late,
            "states_published": self.published,
            "first_command_time": self.first_command,
            "commands_received": self.received,
            "commands_valid": self.cmd_seq,
            "non_finite_commands": self.non_finite,
            "wrong_length_commands": self.wrong_length,
            "bad_command": bool(self.non_finite or self.wrong_length),
            "last_command": lc,
            "peak_velocity_since_command": peaks(self.peak_cmd),
            "peak_velocity_overall": peaks(self.peak_all),
            "strikes": self.strikes, "strike_count": self.strike_count,
            "max_strike_speed": round(self.max_strike, 6),
            "impacts_before_command": self.before,
            "contact_time": round(self.contact_time, 6),
            "in_contact": self.arm.contact().tolist(),
            "q": self.arm.q.tolist(), "v": self.arm.v.tolist(),
        }

    def write(self, path: Path, final: bool = False) -> None:
        """The record to ``path``, atomically (a reader never sees half a file)."""
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.record(final), indent=1))
        os.replace(tmp, path)


class StandInArm(Node):
    """The arm behind the two hardware topics."""

    def __init__(self, core: ArmCore, t0: float) -> None:
        super().__init__("standin_hardware")
        self.core = core
        self.period = core.period
        self.t0 = t0  # perf_counter at the arm clock's 0
        self.order = [JOINTS.index(j) for j in PUBLISHED_ORDER]
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(JointState, "/joint_states", qos)
        self.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                 self.on_command, qos)

    def on_command(self, msg: Float64MultiArray) -> None:
        self.core.command(msg.data, time.perf_counter() - self.t0)

    def publish(self, index: int, q: np.ndarray, v: np.ndarray, effort: np.ndarray) -> None:
        msg = JointState()
        # stamped when read: after the step (immediate), before it (ruw)
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = PUBLISHED_ORDER
        msg.position = q[self.order].tolist()
        msg.velocity = v[self.order].tolist()
        msg.effort = effort[self.order].tolist()
        self.pub.publish(msg)

    def tick(self, now: float) -> None:
        self.core.cycle(now, self.publish)


def _pose(text: str) -> list[float]:
    vals = [float(x) for x in text.split(",")]
    if len(vals) != 4:
        raise argparse.ArgumentTypeError(f"4 comma-separated values, not {text!r}")
    return vals


def _parser() -> argparse.ArgumentParser:
    """The command line (see the module's notes)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--variant", choices=sorted(VARIANTS), default="project")
    ap.add_argument("--cycle", choices=CYCLES, default="immediate",
                    help="ruw: ros2_control's read-update-write (one period more delay)")
    ap.add_argument("--hard-stops", action="store_true",
                    help=f"stops {STOP_MARGIN} rad beyond the URDF's joint limits")
    ap.add_argument("--limp", action="store_true",
                    help="zero torque before the first command, not a held pose")
    ap.add_argument("--start", type=_pose, default=None, metavar="Q1,Q2,Q3,Q4",
                    help="start pose [rad] (default: the variant's); --start=-0.5,... "
                         "for a negative first value")
    ap.add_argument("--record", type=Path, default=None, metavar="FILE",
                    help="write the arm's record (JSON) here, every 0.5 s and at exit")
    ap.add_argument("--trace", type=Path, default=None, metavar="FILE",
                    help="at exit, write every state read (t, q, v, the command in force) "
                         "to this .npy file")
    ap.add_argument("--tag", default="", help="ignored: lets a test find its processes")
    return ap


def main() -> None:
    """Run the arm until ``--seconds`` have passed or SIGINT/SIGTERM."""
    ap = _parser()
    a = ap.parse_args()
    try:
        core = ArmCore(a.rate, a.variant, a.cycle, a.hard_stops, a.limp, a.start)
    except ValueError as exc:
        ap.error(str(exc))
    if a.trace is not None:
        core.trace = []
    # A controller manager's loop keeps its pages in RAM; a stand-in whose pages the
    # kernel paged out (DAMON here) froze for 58-416 ms at a time, and the graph was
    # blamed for the arm's own stall.
    lock_memory()
    rclpy.init()
    node = StandInArm(core, time.perf_counter())
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    if a.record is not None:
        core.write(a.record)
    try:
        # the arm's clock starts with the loop (no callback runs before it spins)
        t0 = node.t0 = time.perf_counter()
        core.started_wall = time.time()
        t_next = t0
        t_end = t_next + a.seconds
        next_write = WRITE_EVERY
        core.end = "shutdown"  # unless the loop runs out
        while rclpy.ok() and t_next < t_end:
            t_next += node.period
            while (rem := t_next - time.perf_counter()) > 0:
                ex.spin_once(timeout_sec=rem)
            now = t_next - t0
            # the arm's own lateness: a starved stand-in would blur what the test judges
            late = time.perf_counter() - t_next
            core.max_late = max(core.max_late, late)
            if late > LATE_LISTED and len(core.late) < MAX_LISTED:
                core.late.append({"time": round(now, 4), "late": round(late, 4),
                                  "wall": round(time.time(), 4)})
            node.tick(now)
            if a.record is not None and now >= next_write:
                core.write(a.record)
                next_write = now + WRITE_EVERY
        else:
            if t_next >= t_end:
                core.end = "seconds"
    except KeyboardInterrupt:
        core.end = "SIGINT"
    except ExternalShutdownException:
        core.end = "shutdown"
    finally:
        # rclpy's handlers turn SIGINT and SIGTERM into a shutdown, which ends up here
        if a.record is not None:
            core.write(a.record, final=True)
        if core.trace is not None:
            np.save(a.trace, np.asarray(core.trace))
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
