"""``--processes composed``: every node class in one process on one EventsExecutor.

With ``--record`` the recorder joins them; with ``--hardware`` the plant stays out. The
nodes and their order come from the one registry (:mod:`ilc_ros.runner.registry`).

The same classes ``ros2 run`` starts one per process, held together the way a component
container would; measured about 7x faster in lockstep than five processes on 2 cores,
because no sample crosses a process boundary (docs/benchmarks.md).

Order: PD and the mixer first, since a sample reaches their subscriptions first and they
are the critical path (the feedforward nodes answer one sample ahead); the manager last.
The recorder runs in this process, not its own, because a reader in another process
made every publish of the graph's one thread dearer (docs/design.md).

The per-sample topics the process serves itself reach its own nodes in process
(:mod:`ilc_ros.nodes._local`, like rclcpp's intra-process communication), and DDS as well.
"""

from __future__ import annotations

import importlib
import sys

from ilc_ros.nodes import _local
from ilc_ros.nodes._common import IlcNode, nodes_main
from ilc_ros.runner import registry
from ilc_ros.transport import topics

__all__ = ["main", "NODE_CLASSES"]


def _classes(mode: str, record: bool = False, live: bool = False) -> list[type[IlcNode]]:
    """The node classes of ``mode`` ("hardware" leaves the plant out; "trajectory" is
    hardware through a JointTrajectoryController: no controller nodes) in container order."""
    graph_mode = mode if mode in ("hardware", registry.TRAJECTORY) else "lockstep"
    return [getattr(importlib.import_module(s.module), s.cls)
            for s in registry.composed_nodes(graph_mode, record, live)]


NODE_CLASSES = _classes


def main(args: list[str] | None = None) -> int:
    """Start every node of ``--mode``-appropriate graph in this process."""
    argv = sys.argv if args is None else args
    mode = registry.TRAJECTORY if "--trajectory" in argv else \
        "hardware" if "--hardware" in argv else "sim"
    classes = _classes(mode, "--record" in argv, "--live" in argv)
    if mode == "hardware":  # the arm's stream: one DDS reader for the nodes here
        _local.install(topics.SERVED_HARDWARE, bridged=(topics.JOINT_STATES,))
    elif mode != registry.TRAJECTORY:  # (a JointTrajectoryController closes that loop)
        _local.install(topics.SERVED_SIM)
    return nodes_main(classes, argv, banner="composed graph")


if __name__ == "__main__":
    sys.exit(main())
