"""The topic contract (docs/design.md, section 2): names, types and trial-event schema.

No ROS import here: the recorder, the report and the tests read these names too.

Trial events travel on :data:`EVENTS` as ``std_msgs/String`` holding one JSON object,
``{"event": <kind>, "trial": <k>, ...}``. The kinds and their fields are defined once, as
the core's dataclasses (:mod:`ilc_ros.core.protocol.events`); docs/design.md section 2
lists them (a test keeps the two equal).
"""

from __future__ import annotations

__all__ = [
    "JOINT_STATES", "TRUE_TRAJECTORY", "CLOCK", "COMMANDS", "REFERENCE",
    "EFFORT_ID", "EFFORT_FB", "EFFORT_ILC", "EFFORT_TOTAL", "EVENTS",
    "FEEDFORWARD", "FEEDFORWARD_NEXT", "RESET_SERVICE", "TOPIC_TYPES", "RECORDED_TOPICS",
    "LATCHED_TOPICS",
]

JOINT_STATES = "/joint_states"
TRUE_TRAJECTORY = "/sim/true_trajectory"  # sim only: a trial's true positions (N, n), at its end
CLOCK = "/clock"
COMMANDS = "/effort_controller/commands"
REFERENCE = "/ilc/reference"
EFFORT_ID = "/ilc/effort/inverse_dynamics"
EFFORT_FB = "/ilc/effort/feedback"
EFFORT_ILC = "/ilc/effort/learning"
EFFORT_TOTAL = "/ilc/effort/total"  # realtime: the mixer's command, stamped with its sample
EVENTS = "/ilc/trial_events"
FEEDFORWARD = "/ilc/feedforward"  # memory the ILC node plays in the next trial (N, n)
FEEDFORWARD_NEXT = "/ilc/feedforward_next"  # memory the law computed after a trial
RESET_SERVICE = "/sim_plant/reset"

#: topic -> ROS type name, as rosbag2 writes it
TOPIC_TYPES: dict[str, str] = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    TRUE_TRAJECTORY: "std_msgs/msg/Float64MultiArray",
    CLOCK: "rosgraph_msgs/msg/Clock",
    COMMANDS: "std_msgs/msg/Float64MultiArray",
    REFERENCE: "trajectory_msgs/msg/JointTrajectory",
    EFFORT_ID: "sensor_msgs/msg/JointState",
    EFFORT_FB: "sensor_msgs/msg/JointState",
    EFFORT_ILC: "sensor_msgs/msg/JointState",
    EFFORT_TOTAL: "sensor_msgs/msg/JointState",
    EVENTS: "std_msgs/msg/String",
    FEEDFORWARD: "std_msgs/msg/Float64MultiArray",
    FEEDFORWARD_NEXT: "std_msgs/msg/Float64MultiArray",
}

#: published transient-local (late joiners get the last one)
LATCHED_TOPICS = (REFERENCE, FEEDFORWARD, FEEDFORWARD_NEXT, TRUE_TRAJECTORY)

#: What a trial bag holds. /ilc/effort/total (a stamped copy of the command, used only to
#: time real-time answers) is left out: it would add a message per sample to the bag.
RECORDED_TOPICS = tuple(t for t in TOPIC_TYPES if t != EFFORT_TOTAL)

#: The per-sample topics a composed process serves itself, delivered in process to its own
#: nodes (:mod:`ilc_ros.nodes._local`): in simulation the whole loop; on hardware the
#: efforts and the stamped total (the state comes from the arm, the commands go to it).
SERVED_SIM = (JOINT_STATES, EFFORT_ID, EFFORT_FB, EFFORT_ILC, COMMANDS, EFFORT_TOTAL)
SERVED_HARDWARE = (EFFORT_ID, EFFORT_FB, EFFORT_ILC, EFFORT_TOTAL)


def trajectory_recorded(trajectory_topic: str) -> dict[str, str]:
    """What a trial bag holds with ``hardware.interface: trajectory``: the arm's samples,
    the trajectories sent to its controller, the reference, the memories and the events
    (no controller nodes publish efforts or commands)."""
    keep = (JOINT_STATES, REFERENCE, EVENTS, FEEDFORWARD, FEEDFORWARD_NEXT)
    return {**{t: TOPIC_TYPES[t] for t in keep},
            trajectory_topic: "trajectory_msgs/msg/JointTrajectory"}
