"""The one list of the package's executables: ``setup.py``, the runner and the composed
container all read it.

Data only, standard library only: ``setup.py`` executes this file by path before any of
the package's dependencies (rclpy, numpy) need be installed, so nothing here may import
them, nor the package itself.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["PACKAGE", "GRAPH_MODES", "NodeSpec", "NODES", "TOOLS", "MANAGER", "RECORDER",
           "TRAJECTORY", "TRAJECTORY_MANAGER", "console_scripts", "separate_nodes",
           "composed_nodes", "node", "node_mode", "manager"]

PACKAGE = "ilc_ros"
GRAPH_MODES = ("lockstep", "realtime", "hardware")
SIM_MODES = ("lockstep", "realtime")
#: Not a run mode: the node set of ``--mode hardware`` with ``hardware.interface:
#: trajectory`` (a JointTrajectoryController closes the loop; see :func:`node_mode`).
TRAJECTORY = "trajectory"


class NodeSpec(NamedTuple):
    """One node executable.

    ``modes`` are the graph modes it runs in; ``record_only`` nodes run only when the
    run records. ``composed`` is its place in the one-process container: a sample
    reaches the subscriptions of earlier nodes first. ``realtime`` nodes run under
    ``--rt-priority`` in real time; the recorder does not: it is off the critical path
    (its queues are 2 s deep), and its zstd chunks would hold a core for milliseconds
    under SCHED_FIFO. (All real-time nodes share one priority: raising the critical path
    (plant, PD, mixer) by one had the mixer wait for the feedforward nodes it preempted,
    53 % of samples on time against 80-90 %, measured on a loaded 2-core machine.)
    """

    executable: str
    module: str
    cls: str
    modes: tuple[str, ...]
    composed: int
    record_only: bool = False
    realtime: bool = True
    live_only: bool = False  #: runs only with --live (or a terminal's progress line)


#: In the separate layout's start order: the recorder first (it must hear trial 0's
#: first message), the manager last (it starts the first trial once the others answer).
NODES: tuple[NodeSpec, ...] = (
    NodeSpec("bag_recorder_node", "ilc_ros.nodes.bag_recorder_node", "BagRecorderNode",
             (*GRAPH_MODES, TRAJECTORY), 5, record_only=True, realtime=False),
    NodeSpec("live_view_node", "ilc_ros.nodes.live_view_node", "LiveViewNode",
             GRAPH_MODES, 5, realtime=False, live_only=True),
    NodeSpec("id_controller_node", "ilc_ros.nodes.id_controller_node", "IdControllerNode",
             GRAPH_MODES, 2),
    NodeSpec("pd_controller_node", "ilc_ros.nodes.pd_controller_node", "PdControllerNode",
             GRAPH_MODES, 0),
    NodeSpec("ilc_controller_node", "ilc_ros.nodes.ilc_controller_node", "IlcControllerNode",
             GRAPH_MODES, 3),
    NodeSpec("effort_mixer_node", "ilc_ros.nodes.effort_mixer_node", "EffortMixerNode",
             GRAPH_MODES, 1),
    NodeSpec("sim_plant_node", "ilc_ros.nodes.sim_plant_node", "SimPlantNode",
             SIM_MODES, 4),
    NodeSpec("iteration_manager_node", "ilc_ros.nodes.iteration_manager_node",
             "IterationManagerNode", GRAPH_MODES, 6),
    NodeSpec("trajectory_trial_node", "ilc_ros.nodes.trajectory_trial_node",
             "TrajectoryTrialNode", (TRAJECTORY,), 6, realtime=False),
)

MANAGER = "iteration_manager_node"
TRAJECTORY_MANAGER = "trajectory_trial_node"
RECORDER = "bag_recorder_node"

#: Console scripts that are not nodes: (executable, "module:function").
TOOLS: tuple[tuple[str, str], ...] = (
    ("ilc_run_experiment", "ilc_ros.runner.cli:main"),
    ("ilc_report", "ilc_ros.report.run_report:main"),
    ("ilc_sweep", "ilc_ros.sweep.cli:main"),
    ("ilc_identify", "ilc_ros.runner.identify:main"),
)


def node(executable: str) -> NodeSpec:
    """The entry of ``executable``; KeyError names it when there is none."""
    for spec in NODES:
        if spec.executable == executable:
            return spec
    raise KeyError(f"no node executable {executable!r} in the registry")


def node_mode(mode: str, interface: str) -> str:
    """The node set of a run: ``mode``, or :data:`TRAJECTORY` for hardware through a JTC."""
    return TRAJECTORY if mode == "hardware" and interface == "trajectory" else mode


def manager(mode: str) -> str:
    """The executable that runs the trials of node set ``mode``."""
    return TRAJECTORY_MANAGER if mode == TRAJECTORY else MANAGER


def _runs(spec: NodeSpec, mode: str, record: bool, live: bool) -> bool:
    return mode in spec.modes and (record or not spec.record_only) and \
        (live or not spec.live_only)


def separate_nodes(mode: str, record: bool, live: bool = False) -> list[NodeSpec]:
    """The nodes of ``mode``, one process each, in start order."""
    return [s for s in NODES if _runs(s, mode, record, live)]


def composed_nodes(mode: str, record: bool, live: bool = False) -> list[NodeSpec]:
    """The nodes of ``mode`` in the one-process container, in its order."""
    return sorted(separate_nodes(mode, record, live), key=lambda s: s.composed)


def console_scripts() -> list[str]:
    """``setup.py``'s console_scripts entries: every node's ``main`` and the tools."""
    return [f"{s.executable} = {s.module}:main" for s in NODES] + \
        [f"{exe} = {target}" for exe, target in TOOLS]
