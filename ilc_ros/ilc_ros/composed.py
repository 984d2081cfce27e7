"""``--processes composed``: every node class in one process on one EventsExecutor.

The same classes ``ros2 run`` starts one per process, held together the way a component
container would; measured here about 7x faster in lockstep than five processes on 2
cores, because no sample crosses a process boundary.
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.nodes._common import IlcNode, realtime_priority, spin_nodes

__all__ = ["main", "NODE_CLASSES"]


def _classes(mode: str) -> list[type[IlcNode]]:
    from ilc_ros.nodes.effort_mixer_node import EffortMixerNode
    from ilc_ros.nodes.id_controller_node import IdControllerNode
    from ilc_ros.nodes.ilc_controller_node import IlcControllerNode
    from ilc_ros.nodes.iteration_manager_node import IterationManagerNode
    from ilc_ros.nodes.pd_controller_node import PdControllerNode
    from ilc_ros.nodes.sim_plant_node import SimPlantNode

    # PD and the mixer first: a sample reaches their subscriptions first, and they are
    # the critical path (the feedforward nodes answer one sample ahead).
    out: list[type[IlcNode]] = [PdControllerNode, EffortMixerNode, IdControllerNode,
                                IlcControllerNode]
    if mode != "hardware":
        out.append(SimPlantNode)
    return [*out, IterationManagerNode]


NODE_CLASSES = _classes


def main(args: list[str] | None = None) -> int:
    """Start every node of ``--mode``-appropriate graph in this process."""
    argv = sys.argv if args is None else args
    mode = "hardware" if "--hardware" in argv else "sim"
    sched = realtime_priority()
    rclpy.init(args=argv)
    rclpy.logging.get_logger("ilc_ros").info(f"composed graph, {sched}")
    nodes: list[IlcNode] = []
    code = 0
    try:
        for cls in _classes(mode):
            nodes.append(cls())
        code = spin_nodes(nodes)
    except IlcConfigError as exc:
        rclpy.logging.get_logger("ilc_ros").fatal(f"bad parameter {exc}")
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
