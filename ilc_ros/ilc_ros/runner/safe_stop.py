"""The arm's last command when the effort mixer could not send it (it was killed).

A JointGroupEffortController keeps its last command forever, so a mixer that dies in the
middle of a move leaves the arm pushing on. The runner then runs this, on the run's
domain: it reads one ``/joint_states`` sample and commands gravity at that pose (the
nominal model, saturated): the arm is left held where it is, as far as the model goes.

Usage: ``python -m ilc_ros.runner.safe_stop CONFIG_JSON``
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["main", "FINAL_LINE"]

#: What the mixer logs when it sent the final command itself.
FINAL_LINE = "[effort_mixer]: final command"


def main(argv: list[str] | None = None) -> int:
    """Send the final command; 0 when sent, 1 when no sample of the arm came."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from ilc_ros import topics
    from ilc_ros.core.config import validate_config
    from ilc_ros.core.experiment import build_model
    from ilc_ros.core.joints import JointMap
    from ilc_ros.nodes._common import STATE_QOS

    args = sys.argv[1:] if argv is None else argv
    raw = json.loads(Path(args[0]).read_text())
    cfg = validate_config(raw, Path(raw.get("config_dir", ".")))
    model = build_model(cfg)
    jmap = JointMap(cfg["robot"]["joints"])
    got: list[np.ndarray] = []
    rclpy.init()
    node = Node("ilc_safe_stop")
    try:
        node.create_subscription(JointState, topics.JOINT_STATES,
                                 lambda m: got.append(jmap.take(m.name, m.position,
                                                                "position")), STATE_QOS)
        pub = node.create_publisher(Float64MultiArray, topics.COMMANDS, STATE_QOS)
        end = time.monotonic() + 2.0
        while time.monotonic() < end and (not got or pub.get_subscription_count() == 0):
            rclpy.spin_once(node, timeout_sec=0.05)
        if not got:
            print("safe stop: no /joint_states from the arm in 2 s: no final command sent",
                  file=sys.stderr)
            return 1
        limit = np.asarray(cfg["robot"]["effort_limit"])
        tau = np.clip(model.gravity(got[-1]), -limit, limit)
        for _ in range(3):
            pub.publish(Float64MultiArray(data=[float(x) for x in tau]))
            rclpy.spin_once(node, timeout_sec=0.02)
        print(f"safe stop: the mixer did not send the arm's last command; sent gravity at "
              f"the arm's pose, {np.array2string(tau, precision=4)} N·m", file=sys.stderr)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
