"""``--processes composed``: every node class in one process on one EventsExecutor.

With ``--record`` the recorder joins them; with ``--hardware`` the plant stays out.

The same classes ``ros2 run`` starts one per process, held together the way a component
container would; measured here about 7x faster in lockstep than five processes on 2
cores, because no sample crosses a process boundary.
"""

from __future__ import annotations

import sys

from ilc_ros.nodes._common import IlcNode, nodes_main

__all__ = ["main", "NODE_CLASSES"]


def _classes(mode: str, record: bool = False, live: bool = False) -> list[type[IlcNode]]:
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
    if record:
        # In this process, not its own: a reader in another process made every publish of
        # the graph's one thread cost more (measured: lockstep 3.2 -> 2.0 sim s per wall
        # s with a second process that only subscribed), while this recorder's bulk
        # take costs about 2 µs a message here.
        from ilc_ros.nodes.bag_recorder_node import BagRecorderNode
        out.append(BagRecorderNode)
    if live:  # in this process for the recorder's reason; subscribed only while watched
        from ilc_ros.nodes.live_view_node import LiveViewNode
        out.append(LiveViewNode)
    return [*out, IterationManagerNode]


NODE_CLASSES = _classes


def main(args: list[str] | None = None) -> int:
    """Start every node of ``--mode``-appropriate graph in this process."""
    argv = sys.argv if args is None else args
    mode = "hardware" if "--hardware" in argv else "sim"
    classes = _classes(mode, "--record" in argv, "--live" in argv)
    return nodes_main(classes, argv, banner="composed graph")


if __name__ == "__main__":
    sys.exit(main())
