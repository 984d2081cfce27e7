"""A stand-in for a stock ros2_control OpenManipulator-X: a JointTrajectoryController-like arm.

Not ilc_ros's plant node. Position servos closed at ``--servo-rate`` (500 Hz) on a
Pinocchio plant (the core's, with its own friction, payload and link scaling, and the
gearbox's reflected inertia), PID like the XM430's position mode, no gravity
compensation, the time-based goal profile of the vendor's Drive Mode 4; the bus at
``--bus-rate`` (100 Hz, the vendor's ``update_rate``) publishing ``/joint_states`` stamped
with the wall time, joints in an order of its own, positions and velocities quantised as
the XM430 reports them. It follows ``trajectory_msgs/JointTrajectory`` on ``--topic``.

JointTrajectoryController (ros2_controllers, jazzy) behaviours modelled:

- validation: joint names must be the controller's, points' times strictly increasing,
  every field the joints' length, the last point's velocity zero
  (``allow_nonzero_velocity_at_trajectory_end`` defaults to false), a non-zero stamp
  whose trajectory ends in the past is rejected (all printed as ``jtc: rejected``);
- a zero stamp means start now (at the first update that samples it);
- a new trajectory replaces the old one at the next update; before its first point the
  goal moves from the *measured* state at that update (not the last command;
  ``interpolate_from_desired_state`` false) to the first point;
- between points: quintic splines from positions, velocities and accelerations (cubic or
  linear forms are approximated by the quintic with the missing derivatives zero);
- after the last point it holds the last point's positions;
- the position written each update is the trajectory sampled one update period ahead
  (``command_next_``); a point's ``effort`` is added as feedforward when ``--effort``
  (position and effort command interfaces, PR #1200);
- the controller manager's read-update-write cycle (``Variant.ruw``, on by default; off
  with ``--no-ruw``): what update k writes acts from cycle k+1 on, one bus period late.

Not modelled: the action interface, path and goal tolerances and goal_time (defaults are
0, no checks), speed scaling, partial joint goals, angle wraparound, the controller's own
PID (used only with velocity/effort-only command interfaces), the deceleration on cancel
and the command timeout.

Usage: python -m ilc_ros.testing.standin_jtc --seconds 300 [--kp 25 --ki 40 --kd 0.4
--payload 0.05 ...]
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass

import numpy as np

from ilc_ros.core.config.schema import validate_config
from ilc_ros.core.protocol.jtc_plan import Points
from ilc_ros.core.sim.experiment import build_model, build_plant
from ilc_ros.core.trajectory import Knots, hermite5

JOINTS = ["joint1", "joint2", "joint3", "joint4"]
PUBLISHED_ORDER = ["joint3", "joint1", "joint4", "joint2"]  # names, not positions, count
EPS32 = float(np.finfo(np.float32).eps)


@dataclass
class Variant:
    """One stand-in arm: servo gains (SI), the plant's model error, the bus."""

    kp: float = 25.0  # N·m/rad
    ki: float = 40.0  # N·m/(rad·s)
    kd: float = 0.4  # N·m·s/rad
    profile_ms: float = 20.0  # the XM430's time-based profile (Drive Mode 4), 0 = none
    payload: float = 0.05  # kg at the end effector
    mass_scale: float = 1.15
    viscous: float = 0.2  # N·m·s/rad
    coulomb: float = 0.06  # N·m
    armature: float = 0.01  # kg·m²
    servo_rate: float = 500.0  # Hz; 1 kHz cost 1.4 ms a cycle, too much on 2 busy cores
    bus_rate: float = 100.0
    effort: bool = False  # position and effort command interfaces
    # The controller manager's read-update-write cycle: what update k writes reaches the
    # servos with cycle k's write and acts from cycle k+1 on (one bus period late), as on
    # a real ros2_control stack; False: at once (the stand-in before issue 23).
    ruw: bool = True


class JtcArm:
    """The arm and its controller, no ROS: :meth:`receive` a trajectory, :meth:`update`
    once per bus period (read, sample the trajectory, write, servo until the next)."""

    def __init__(self, v: Variant, q0: np.ndarray | None = None) -> None:
        cfg = validate_config({"plant": {
            "mass_scale": v.mass_scale, "inertia_scale": v.mass_scale,
            "viscous": [v.viscous] * 4, "coulomb": [v.coulomb] * 4,
            "payload_mass": v.payload, "payload_com": [0.02, 0.0, 0.0],
            "armature": [v.armature] * 4, "substeps": 2,
            "sensor_resolution": 1.5339808e-3, "velocity_resolution": 0.02398}})
        self.v = v
        self.servo_dt = 1.0 / v.servo_rate
        self.bus_ns = round(1e9 / v.bus_rate)
        self.plant = build_plant(cfg, build_model(cfg), self.servo_dt)
        self.plant.reset(np.array([0.3, -0.6, 0.5, 0.2]) if q0 is None else q0, np.zeros(4))
        self.pending: Points | None = None
        self.active: tuple[int, Knots] | None = None  # (start ns, knots from start)
        self.last: np.ndarray | None = None  # positions held after the last point
        self.goal = self.plant.q.copy()
        self.prof_from = self.prof_to = self.goal.copy()
        self.prof_t = 1.0
        self.integral = np.zeros(4)
        self.ff = np.zeros(4)
        self.written: tuple[np.ndarray, np.ndarray] | None = None  # last cycle's write
        self.ff_table: np.ndarray | None = None
        self.ff_t = np.zeros(1, dtype=np.int64)
        self.last_ns: int | None = None
        self.rejected: list[str] = []
        self.received = 0

    def validate(self, p: Points, names: list[str], now_ns: int) -> str | None:
        """Why the JTC would reject this trajectory, or None."""
        if sorted(names) != sorted(JOINTS):
            return f"joints {names} are not the controller's {JOINTS}"
        if len(p.t_ns) == 0:
            return "empty trajectory"
        if np.any(np.diff(p.t_ns) <= 0):
            return "time between points is not strictly increasing"
        if p.qd is not None and np.any(np.abs(p.qd[-1]) > EPS32):
            return f"velocity of the last point is not zero: {p.qd[-1]}"
        if p.start_ns != 0 and p.start_ns + int(p.t_ns[-1]) < now_ns:
            return "trajectory with a non-zero start time ends in the past"
        if p.effort is not None and not self.v.effort:
            return "effort given but the controller has no effort command interface"
        return None

    def receive(self, p: Points, names: list[str], now_ns: int) -> None:
        """A trajectory arrives (the subscriber's callback); columns already in JOINTS."""
        why = self.validate(p, names, now_ns)
        if why is not None:
            self.rejected.append(why)
            print(f"jtc: rejected trajectory: {why}", file=sys.stderr, flush=True)
            return
        self.pending = p
        self.received += 1

    def _activate(self, p: Points, now_ns: int, q: np.ndarray, v: np.ndarray) -> None:
        start = p.start_ns if p.start_ns != 0 else now_ns
        n = len(p.t_ns)
        zero = np.zeros((n, 4))
        qd = p.qd if p.qd is not None else zero
        qdd = p.qdd if p.qdd is not None else zero
        t, qq, vv, aa = p.t_ns, p.q, qd, qdd
        if start + int(t[0]) > now_ns:  # before the first point: from the measured state
            t = np.concatenate([[now_ns - start], t])
            qq, vv = np.vstack([q, qq]), np.vstack([v, vv])
            aa = np.vstack([np.zeros(4), aa])
        self.active = (start, Knots(np.asarray(t, dtype=np.int64), qq, vv, aa))
        self.ff_table = p.effort
        self.ff_t = p.t_ns

    def _sample(self, ns: int) -> tuple[np.ndarray, np.ndarray]:
        assert self.active is not None
        start, kn = self.active
        s = ns - start
        if s >= kn.t_ns[-1]:
            q = kn.q[-1]
        elif s <= kn.t_ns[0]:
            q = kn.q[0]
        else:
            q = hermite5(kn, np.array([s * 1e-9]))[0][0]
        ff = np.zeros(4)
        if self.ff_table is not None:
            ff = np.array([np.interp(s, self.ff_t, self.ff_table[:, j]) for j in range(4)])
        return q, ff

    def update(self, now_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One controller-manager cycle at ``now_ns``; returns the (quantised) state read."""
        if self.last_ns is not None and now_ns > self.last_ns:
            # Late (this process stalled): the arm moved on under the last goal meanwhile,
            # as a real arm does while its bus is late.
            for _ in range(min(round((now_ns - self.last_ns) * 1e-9 / self.servo_dt), 1000)):
                self._servo()
        q, v = self.plant.measure()
        if self.pending is not None:
            self._activate(self.pending, now_ns, q, v)
            self.pending = None
        if self.active is not None:
            goal, ff = self._sample(now_ns + self.bus_ns)
            if not self.v.ruw:
                self.goal, self.ff = goal, ff
            else:  # this cycle acts on the previous cycle's write
                if self.written is not None:
                    self.goal, self.ff = self.written
                self.written = (goal, ff)
        self.prof_from = self._profile()
        self.prof_to, self.prof_t = self.goal.copy(), 0.0
        effort = self.plant.last_effort.copy()
        for _ in range(round(self.bus_ns * 1e-9 / self.servo_dt)):
            self._servo()
        self.last_ns = now_ns + self.bus_ns  # integrated up to here
        return q, v, effort

    def _profile(self) -> np.ndarray:
        """The time-based profile's goal now: a triangle velocity over profile_ms."""
        tp = self.v.profile_ms * 1e-3
        x = 1.0 if tp <= 0 else min(self.prof_t / tp, 1.0)
        s = 2 * x * x if x < 0.5 else 1 - 2 * (1 - x) ** 2
        return np.asarray(self.prof_from + s * (self.prof_to - self.prof_from))

    def _servo(self) -> None:
        g0 = self._profile()
        self.prof_t += self.servo_dt
        g1 = self._profile()
        q, v = self.plant.q, self.plant.v
        e = g0 - q
        self.integral += e * self.servo_dt
        tau = (self.v.kp * e + self.v.ki * self.integral
               + self.v.kd * ((g1 - g0) / self.servo_dt - v) + self.ff)
        self.plant.step(tau)


def _ros_main(a: argparse.Namespace, v: Variant) -> None:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from ilc_ros.transport.joint_trajectory import points_from_msg

    try:  # a controller manager runs real-time; the nearest a test may ask for
        os.nice(-10)
    except OSError:
        pass
    rclpy.init()
    node = Node("standin_jtc")
    arm = JtcArm(v)
    order = [JOINTS.index(j) for j in PUBLISHED_ORDER]
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(JointState, "/joint_states", qos)

    def on_traj(msg: JointTrajectory) -> None:
        now = node.get_clock().now().nanoseconds
        try:
            arm.receive(points_from_msg(msg, JOINTS), list(msg.joint_names), now)
        except ValueError as exc:
            arm.rejected.append(str(exc))
            print(f"jtc: rejected trajectory: {exc}", file=sys.stderr, flush=True)

    node.create_subscription(JointTrajectory, a.topic, on_traj, qos)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    # The controller manager's cycles are on a strict grid of the wall clock: when this
    # process is late (a loaded machine), the missed cycles run back to back at their own
    # times and publish their own stamps, as a real-time loop whose publishing was
    # delayed would; the physics never sees a stretched period.
    tick = node.get_clock().now().nanoseconds
    t_end = tick + round(a.seconds * 1e9)
    try:
        while rclpy.ok() and tick < t_end:
            ex.spin_once(timeout_sec=0.0)  # behind or not, what has come in is taken
            while (rem := (tick - node.get_clock().now().nanoseconds) * 1e-9) > 0:
                ex.spin_once(timeout_sec=rem)
            q, qd, eff = arm.update(tick)
            msg = JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(tick, 1_000_000_000)
            msg.name = PUBLISHED_ORDER
            msg.position, msg.velocity = q[order].tolist(), qd[order].tolist()
            msg.effort = eff[order].tolist()
            if not rclpy.ok():  # SIGTERM/SIGINT shut the context down mid-loop
                break
            pub.publish(msg)
            tick += arm.bus_ns
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        print(f"jtc: {arm.received} trajectories accepted, {len(arm.rejected)} rejected",
              file=sys.stderr, flush=True)
        node.destroy_node()
        rclpy.try_shutdown()


def main() -> None:
    ap = argparse.ArgumentParser()
    d = Variant()
    for f in ("kp", "ki", "kd", "profile_ms", "payload", "mass_scale", "viscous", "coulomb",
              "armature", "servo_rate", "bus_rate"):
        ap.add_argument(f"--{f.replace('_', '-')}", type=float, default=getattr(d, f))
    ap.add_argument("--effort", action="store_true")
    ap.add_argument("--no-ruw", dest="ruw", action="store_false")
    ap.add_argument("--topic", default="/arm_controller/joint_trajectory")
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--tag", default="", help="ignored: lets a test find its processes")
    a = ap.parse_args()
    v = Variant(**{f: getattr(a, f) for f in Variant.__dataclass_fields__})
    _ros_main(a, v)


if __name__ == "__main__":
    main()
