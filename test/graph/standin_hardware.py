"""A stand-in for a ros2_control OpenManipulator-X: not sim_plant_node.

Its own plant (the core's, with other friction, a payload, heavier links and the
gearbox's reflected rotor inertia), stepping on the wall clock at ``--rate`` Hz, holding
the latest ``/effort_controller/commands`` (zero-order hold, as a JointGroupEffortController
does) and publishing ``/joint_states`` stamped with the wall time, in a joint order of its
own. No reset service, no /clock: what a real arm offers.

Usage: python standin_hardware.py --rate 200 --seconds 300 [--variant unseen]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import rclpy
from ilc_ros.core.config import validate_config
from ilc_ros.core.experiment import build_model, build_plant
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

JOINTS = ["joint1", "joint2", "joint3", "joint4"]
PUBLISHED_ORDER = ["joint4", "joint2", "joint1", "joint3"]  # names, not positions, count


#: The project's stand-in, and one the project has never seen (its own payload, link
#: masses, friction and armature, and a start far from q_d(0)): plant keys and start pose.
#: Both stay within an OpenManipulator-X's: links 10-30 % over the URDF (the real arm
#: weighs ~0.1 kg more), a 50-60 g payload, Coulomb friction inside the 0.015-0.11 N·m a
#: third party identified on a real arm, armature 0.0025-0.006 kg·m² (J_rotor times
#: 353.5², not published), the encoder's 1.534 mrad and the bus's 0.024 rad/s steps.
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
}


class StandInArm(Node):
    """The arm behind the two hardware topics."""

    def __init__(self, rate: float, variant: str = "project") -> None:
        super().__init__("standin_hardware")
        plant, start = VARIANTS[variant]
        cfg = validate_config({"plant": plant})
        self.period = 1.0 / rate
        self.plant = build_plant(cfg, build_model(cfg), self.period)
        self.plant.reset(np.array(start), np.zeros(4))
        self.order = [JOINTS.index(j) for j in PUBLISHED_ORDER]
        self.cmd = np.zeros(4)
        self.engaged = False  # servos hold their pose until the first effort command
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(JointState, "/joint_states", qos)
        self.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                 self.on_command, qos)

    def on_command(self, msg: Float64MultiArray) -> None:
        data = np.asarray(msg.data, dtype=np.float64)
        if data.shape == (4,) and np.all(np.isfinite(data)):
            self.cmd, self.engaged = data, True

    def tick(self) -> None:
        if self.engaged:  # before: a servo in position mode, holding where it was left
            self.plant.step(self.cmd)
        q, v = self.plant.measure()
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = PUBLISHED_ORDER
        msg.position = q[self.order].tolist()
        msg.velocity = v[self.order].tolist()
        msg.effort = self.plant.last_effort[self.order].tolist()
        self.pub.publish(msg)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--variant", choices=sorted(VARIANTS), default="project")
    ap.add_argument("--tag", default="", help="ignored: lets a test find its processes")
    a = ap.parse_args()
    rclpy.init()
    node = StandInArm(a.rate, a.variant)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        t_next = time.perf_counter()
        t_end = t_next + a.seconds
        while rclpy.ok() and t_next < t_end:
            t_next += node.period
            while (rem := t_next - time.perf_counter()) > 0:
                ex.spin_once(timeout_sec=rem)
            node.tick()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
