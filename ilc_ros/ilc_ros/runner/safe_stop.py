"""The arm's last command when the effort mixer could not send it (it was killed).

A JointGroupEffortController keeps its last command forever, so a mixer that dies in the
middle of a move leaves the arm pushing on. A hardware run therefore starts this beside
the graph, on the run's domain, standing by: it keeps the arm's latest pose, and when the
runner finds the mixer gone without its final command (SIGUSR1) it commands gravity at
that pose at once (the nominal model, saturated), so the arm is held where it is as far
as the model goes. Started first, it is ready long before it can be needed: a process
started only then took seconds, while the heavy stand-in arm fell onto a stop (3.1 rad/s).

Usage: ``python -m ilc_ros.runner.safe_stop CONFIG_JSON`` (SIGUSR1: send; SIGTERM: go).
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # imported where used: rclpy is there only beside a graph
    from rclpy.node import Node
    from rclpy.publisher import Publisher

    from ilc_ros.core.model.robot import RobotModel

__all__ = ["main", "FINAL_LINE"]

#: What the mixer logs when it sent the final command itself.
FINAL_LINE = "[effort_mixer]: final command"
#: How long to wait for the arm's latest sample once asked [s]
TAKE_WAIT = 0.5


def main(argv: list[str] | None = None) -> int:
    """Stand by; on SIGUSR1 send the final command. 0 when sent or not asked, 1 when asked
    with no sample of the arm."""
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from ilc_ros.core.config.schema import validate_config
    from ilc_ros.core.control.joints import JointMap
    from ilc_ros.core.sim.experiment import build_model
    from ilc_ros.nodes._common import STATE_QOS
    from ilc_ros.transport import topics

    args = sys.argv[1:] if argv is None else argv
    raw = json.loads(Path(args[0]).read_text())
    cfg = validate_config(raw)  # (the record holds its config_dir)
    model = build_model(cfg)
    jmap = JointMap(cfg.robot.joints)
    limit = cfg.robot.effort_limit
    state: dict[str, Any] = {"q": None, "asked": False, "done": False}
    LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,  # noqa: N806
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE)
    _handle_signals(state)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node("ilc_safe_stop")
    try:
        # Standing by, nothing is spun: the reader keeps the arm's latest sample (depth 1)
        # and only that one is taken when asked. Spun at the arm's rate, this process took
        # 0.14 of a core, beside the graph's 0.29 (a CPU-capped host could not spare it).
        def keep(m: JointState) -> None:
            state.update(q=jmap.take(m.name, m.position, "position"))

        node.create_subscription(JointState, topics.JOINT_STATES, keep, LATEST_QOS)
        pub = node.create_publisher(Float64MultiArray, topics.COMMANDS, STATE_QOS)
        print("safe stop: standing by", flush=True)
        while not state["done"] and not state["asked"]:
            time.sleep(0.05)  # (a signal's handler runs at once)
        if not state["asked"]:
            return 0
        return _send_final(node, pub, state, model, limit)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _handle_signals(state: dict[str, Any]) -> None:
    """SIGUSR1 asks for the final command, SIGTERM ends the stand-by; SIGINT is ignored."""
    def ask(signum: int, frame: object) -> None:
        state["asked"] = True

    def leave(signum: int, frame: object) -> None:
        state["done"] = True

    signal.signal(signal.SIGUSR1, ask)
    signal.signal(signal.SIGTERM, leave)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the group: the runner decides


def _send_final(node: Node, pub: Publisher, state: dict[str, Any], model: RobotModel,
                limit: np.ndarray) -> int:
    """Take the arm's latest sample and command gravity there, saturated; 1 without one."""
    import rclpy  # main() imported both already: no cost, no new failure here
    from std_msgs.msg import Float64MultiArray

    until = time.monotonic() + TAKE_WAIT
    while state["q"] is None and time.monotonic() < until:
        rclpy.spin_once(node, timeout_sec=0.02)
    if state["q"] is None:
        print("safe stop: no /joint_states from the arm: no final command sent", flush=True)
        return 1
    tau = np.clip(model.gravity(state["q"]), -limit, limit)
    for _ in range(3):
        pub.publish(Float64MultiArray(data=[float(x) for x in tau]))
        rclpy.spin_once(node, timeout_sec=0.01)
    print(f"safe stop: the mixer did not send the arm's last command; sent gravity at "
          f"the arm's pose, {np.array2string(tau, precision=4)} N·m", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
