"""The configuration's sections: one frozen dataclass each, the schema's rows as metadata.

Each field's :class:`~ilc_ros.core.config.keys.Key` (type, default, bounds, description
with its SI unit) is its ``metadata["key"]``; :data:`ilc_ros.core.config.schema.SCHEMA`,
the nodes' ROS parameters and ``docs/configuration.md`` are read from these fields, so
the table exists once. Sections are only built by
:func:`~ilc_ros.core.config.schema.validate_config` into a
:class:`~ilc_ros.core.config.schema.Config`: every value in them has been checked, vectors
are read-only float arrays of the arm's joint count and name lists are tuples, so no
caller re-coerces them.
"""

# key() returns a dataclasses.field (metadata only, no default): not a shared default value.
# ruff: noqa: RUF009

from __future__ import annotations

from dataclasses import dataclass, fields

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.config.keys import Key, key
from ilc_ros.core.metrics import PAPER_EQ33

__all__ = [
    "SECTIONS", "SEED_KEY", "RobotConfig", "TrajectoryConfig", "TrialConfig", "ControllerConfig",
    "LearningConfig", "DesignConfig", "PlantConfig", "SafetyConfig", "GraphConfig",
    "LiveConfig", "HardwareConfig", "section_keys",
]

_J = ["joint1", "joint2", "joint3", "joint4"]


@dataclass(frozen=True, eq=False)
class RobotConfig:
    """``robot``: the arm as the controllers model it."""
    urdf: str = key("str", "package://ilc_ros/urdf/open_manipulator_x.urdf",
                    "URDF path: package://, absolute, or relative to the config file")
    joints: tuple[str, ...] = key("names", _J, "controlled joints, in the order of every vector")
    gravity: FloatArray = key("vec3", [0.0, 0.0, -9.81], "gravity in the world frame [m/s²]")
    effort_limit: FloatArray = key("vec", [4.1] * 4, "symmetric effort limit [N·m]", lo=0.0,
                                   positive=True)
    armature: FloatArray = key("vec", [0.0] * 4, "reflected rotor inertia the model assumes "
                               "(the ID, the model law and the design check use it) [kg·m²]",
                               lo=0.0)
    viscous: FloatArray = key("vec", [0.0] * 4, "viscous friction the model assumes: fed forward "
                              "on q̇_d, and the model law's damping [N·m·s/rad]", lo=0.0)
    coulomb: FloatArray = key("vec", [0.0] * 4, "Coulomb friction the model assumes: fed "
                              "forward as coulomb tanh(q̇_d / coulomb_velocity) [N·m]", lo=0.0)
    coulomb_velocity: float = key("float", 0.02, "its smoothing velocity [rad/s]", lo=0.0,
                                  positive=True)


@dataclass(frozen=True, eq=False)
class TrajectoryConfig:
    """``trajectory``: the desired trajectory q_d."""
    kind: str = key("str", "sine", "sine (eq. 33) or csv", choices=("sine", "csv"))
    amplitude: FloatArray = key("vec", list(PAPER_EQ33["amplitude"]), "sine amplitude [rad]")
    omega: FloatArray = key("vec", list(PAPER_EQ33["omega"]), "sine angular frequency [rad/s]")
    phase: FloatArray = key("vec", [0.0] * 4, "sine phase [rad]")
    offset: FloatArray = key("vec", [0.0] * 4, "sine offset [rad]")
    file: str = key("str", "", "csv: file with columns time, <joints> [s, rad]")
    smoothing: float = key("float", -1.0,
                           "csv: smoothing-spline penalty; -1 picks it by cross-validation")


@dataclass(frozen=True, eq=False)
class TrialConfig:
    """``trial``: one trial's time grid and the number of learning iterations."""
    duration: float = key("float", 20.0, "trial length [s]", lo=0.0, positive=True)
    rate: float = key("float", 1000.0, "control rate [Hz]", lo=1.0, hi=20000.0)
    run_up: float = key("float", 0.0, "before the trajectory's t = 0 the trial spends this "
                        "long going from rest into q_d(0) at its velocity (learned, not scored; "
                        "homing goes to where it starts), 0: none [s]", lo=0.0)
    iterations: int = key("int", 10, "learning iterations: trials 0..N are run", lo=0)
    reference_rate: float = key("float", 100.0, "knot rate of /ilc/reference; the control grid "
                                "is quintic-Hermite interpolated from the knots [Hz]", lo=0.0,
                                positive=True)


@dataclass(frozen=True, eq=False)
class ControllerConfig:
    """``controller``: the PD feedback (eqs. 5-7)."""
    kp: FloatArray = key("vec", [8.0] * 4, "proportional gain [N·m/rad]", lo=0.0)
    kd: FloatArray = key("vec", [0.1] * 4, "derivative gain [N·m·s/rad]", lo=0.0)
    velocity: str = key("str", "filtered", "velocity for the D term: measured or filtered "
                        "(low-pass derivative of position, as the paper)",
                        choices=("measured", "filtered"))
    velocity_cutoff: float = key("float", 50.0, "cut-off of the velocity filter [Hz]", lo=0.0,
                                 positive=True)


@dataclass(frozen=True, eq=False)
class LearningConfig:
    """``learning``: the learning law and its monitor."""
    law: str = key("str", "paper", "paper (eq. 8), robust (Q-filtered eq. 8) or model "
                   "(inverse of the linearised model, Q-filtered)",
                   choices=("paper", "robust", "model"))
    gamma: float = key("float", 0.3, "learning gain [-]", lo=0.0, positive=True)
    q_cutoff: float = key("float", 2.0, "robust: Q-filter cut-off; model: its upper bound (the "
                          "design check picks the cut-off) [Hz]", lo=0.0, positive=True)
    q_order: int = key("int", 2, "robust, model: Butterworth order of one Q-filter pass",
                       lo=1, hi=8)
    feedforward_limit: FloatArray = key("vec", [4.1] * 4, "bound on |tau_ilc| [N·m]", lo=0.0,
                                        positive=True)
    monitor: str = key("str", "none", "on RMSE growth: none (report), stop, rollback",
                       choices=("none", "stop", "rollback"))
    monitor_tolerance: float = key("float", 0.1, "relative RMSE growth that trips the monitor",
                                   lo=0.0)
    monitor_patience: int = key("int", 1, "consecutive tripped trials before learning "
                                "freezes (1: at the first)", lo=1, hi=1000)
    # Reference-update ILC (hardware.interface trajectory, position command only):
    # q_ref = q_d + dq, dq[k+1] = Q(dq[k] + L e[k] advanced by the lead); gamma is L
    # (or, with design identify, the fraction of the servo model's inverse DC gain).
    reference_design: str = key("str", "identify", "reference update: L and lead from "
                                "gamma and reference_lead (fixed), or from a servo model "
                                "fitted to trial 0 (identify)", choices=("fixed", "identify"))
    reference_lead: float = key("float", 0.03, "reference update: phase lead of e [s]", lo=0.0)
    reference_limit: FloatArray = key("vec", [0.1] * 4, "reference update: bound on |dq| [rad]",
                                      lo=0.0, positive=True)


@dataclass(frozen=True, eq=False)
class DesignConfig:
    """``design``: the design check's uncertainty: what the law must converge under."""
    mass_uncertainty: float = key("float", 0.5, "design check: the true inertia and gravity "
                                  "torque may be (1+u) or 1/(1+u) times the model's [-]", lo=0.0)
    friction: FloatArray = key("vec", [0.6] * 4, "design check: unmodelled viscous friction up to "
                               "[N·m·s/rad]", lo=0.0)
    friction_min: FloatArray = key("vec", [0.1] * 4, "design check: and at least (the gearbox's "
                                   "least damping) [N·m·s/rad]", lo=0.0)
    delay: float = key("float", 0.0, "loop delay beyond the zero-order hold, for the check and "
                       "the model law's lead [s]", lo=0.0)
    margin: float = key("float", 0.05, "the law's convergence factor must stay below 1 - margin "
                        "(model law: picks its Q cut-off by it) [-]", lo=0.0, hi=0.9)


@dataclass(frozen=True, eq=False)
class PlantConfig:
    """``plant``: the simulated arm: the model error and sensors it has against ``robot``."""
    urdf: str = key("str", "", "the simulated arm's URDF, which the keys below alter; empty: "
                    "robot.urdf (a model identified from the arm keeps the arm as it was)")
    integrator: str = key("str", "euler", "semi-implicit euler or rk4", choices=("euler", "rk4"))
    substeps: int = key("int", 4, "integration steps per control period", lo=1, hi=1000)
    mass_scale: float = key("float", 1.0, "true link masses / URDF masses [-]", lo=0.0,
                            positive=True)
    inertia_scale: float = key("float", 1.0, "true link inertias / URDF inertias [-]", lo=0.0,
                               positive=True)
    viscous: FloatArray = key("vec", [0.0] * 4, "viscous friction [N·m·s/rad]", lo=0.0)
    coulomb: FloatArray = key("vec", [0.0] * 4, "Coulomb friction [N·m]", lo=0.0)
    coulomb_velocity: float = key("float", 0.02, "tanh smoothing velocity of Coulomb [rad/s]",
                                  lo=0.0, positive=True)
    payload_mass: float = key("float", 0.0, "payload point mass [kg]", lo=0.0)
    payload_frame: str = key("str", "end_effector_link", "frame the payload is fixed in")
    payload_com: FloatArray = key("vec3", [0.0, 0.0, 0.0], "payload position in that frame [m]")
    armature: FloatArray = key("vec", [0.0] * 4, "reflected rotor inertia per joint [kg·m²]",
                               lo=0.0)
    sensor_resolution: float = key("float", 0.0, "encoder step [rad/count]; 0 = ideal", lo=0.0)
    sensor_noise: float = key("float", 0.0, "position noise std [rad]", lo=0.0)
    velocity_resolution: float = key("float", 0.0, "velocity step [rad/s/count]; 0 = ideal",
                                     lo=0.0)
    velocity_noise: float = key("float", 0.0, "velocity noise std [rad/s]", lo=0.0)
    disturbance_amplitude: FloatArray = key("vec", [0.0] * 4, "repetitive torque amplitude [N·m]",
                                            lo=0.0)
    disturbance_omega: FloatArray = key("vec", [1.0] * 4, "repetitive torque frequency [rad/s]")
    noise_torque_std: FloatArray = key("vec", [0.0] * 4, "non-repetitive torque std [N·m]",
                                       lo=0.0)
    noise_torque_cutoff: float = key("float", 5.0, "non-repetitive torque bandwidth [Hz]",
                                     lo=0.0, positive=True)


@dataclass(frozen=True, eq=False)
class SafetyConfig:
    """``safety``: holds, aborts and the hardware loop's brake."""
    # 15 ms: the hold begins within 20 ms of a contributor's death, the 2 ms watchdog
    # tick and a scheduling delay included.
    watchdog_timeout: float = key("float", 0.015, "realtime: a contributor silent this long "
                                  "while samples flow holds the arm and aborts the trial [s]",
                                  lo=0.0, positive=True)
    hold_kp: FloatArray = key("vec", [8.0] * 4, "hold: PD + gravity at the held position "
                              "[N·m/rad]", lo=0.0)
    hold_kd: FloatArray = key("vec", [0.1] * 4, "hold: derivative gain [N·m·s/rad]", lo=0.0)
    max_tracking_error: FloatArray = key("vec", [0.5] * 4, "abort the trial beyond this |q_d - q| "
                                         "[rad]", lo=0.0, positive=True)
    limit_margin: float = key("float", 0.01, "abort the trial this close to a joint limit "
                              "[rad]", lo=0.0)
    max_latency: float = key("float", 0.0, "hardware: state-to-command latency the loop may "
                             "keep (median over 1 s) before the brake takes over; 0 derives "
                             "it from the design check: 0.8 of what the PD and hold loops "
                             "tolerate beyond design.delay and one controller cycle [s]",
                             lo=0.0)
    stall: float = key("float", 0.1, "hardware: one sample this late, or a gap this long "
                       "between samples, brakes the arm and stops the run [s]", lo=0.0,
                       positive=True)
    brake_delay: float = key("float", 0.1, "hardware: the brake (gravity at the measured pose "
                             "plus a soft PD) must stay stable with this much loop delay; its "
                             "gains are the hold's scaled down until it does [s]", lo=0.0,
                             positive=True)
    brake_ramp: float = key("float", 0.2, "hardware: the brake ramps in from the last command "
                            "over this long [s]", lo=0.0)
    engage_ramp: float = key("float", 0.25, "hardware: the first commands ramp in from zero "
                             "over this long [s]", lo=0.0)
    calibration: float = key("float", 3.0, "hardware: before the arm moves, a real-time trial "
                             "this long on a simulated arm, at 1.5 times trial.rate, measures "
                             "the host's latency and CPU margin; 0 skips it [s]", lo=0.0)


@dataclass(frozen=True, eq=False)
class GraphConfig:
    """``graph``: the node graph's timeouts."""
    step_timeout: float = key("float", 10.0, "lockstep: plant waits this long for a command [s]",
                              lo=0.0, positive=True)
    ready_timeout: float = key("float", 60.0, "manager waits this long for the nodes [s]",
                               lo=0.0, positive=True)
    realtime_lead: float = key("float", 0.5, "realtime: trial starts this long after it is "
                               "announced [s]", lo=0.0, positive=True)


@dataclass(frozen=True, eq=False)
class LiveConfig:
    """``live``: the live view."""
    rate: float = key("float", 200.0, "live view (--live): samples streamed per second of trial "
                      "time [Hz], every (trial.rate / rate)-th; 0: every sample", lo=0.0)


@dataclass(frozen=True, eq=False)
class HardwareConfig:
    """``hardware``: homing and the hardware interfaces."""
    home_time: float = key("float", 3.0, "homing: quintic move to the trial's first pose "
                           "(q_d(0), or the run-up's start) lasts this long [s]",
                           lo=0.0, positive=True)
    settle_window: float = key("float", 3.0, "homing: time allowed after the move to settle [s]",
                               lo=0.0, positive=True)
    settle_time: float = key("float", 0.3, "homing: tolerances must hold this long [s]",
                             lo=0.0)
    settle_position: float = key("float", 0.01, "homing: position tolerance [rad]", lo=0.0,
                                 positive=True)
    settle_velocity: float = key("float", 0.05, "homing: velocity tolerance [rad/s]", lo=0.0,
                                 positive=True)
    start_lead: float = key("float", 0.3, "a trial starts this long after it is prepared [s]",
                            lo=0.0, positive=True)
    interface: str = key("str", "effort", "effort (/effort_controller/commands per sample) "
                         "or trajectory (one JointTrajectory per trial to a "
                         "JointTrajectoryController)", choices=("effort", "trajectory"))
    trajectory_topic: str = key("str", "/arm_controller/joint_trajectory",
                                "trajectory: the JointTrajectoryController's topic")
    command_interfaces: tuple[str, ...] = key(
        "names", ["position"],
        "trajectory: the controller's command interfaces (position, or position and effort)")
    run_up: float = key("float", 1.0, "trajectory: the trial's trajectory starts this long "
                        "before sample 0, from rest, into q_ref(0) with its velocity [s]",
                        lo=0.0, positive=True)
    stop_time: float = key("float", 1.0, "trajectory: after the trial the arm is brought to "
                           "rest over this long (a JTC rejects a last point with velocity) [s]",
                           lo=0.0, positive=True)


SECTIONS: dict[str, type] = {
    "robot": RobotConfig, "trajectory": TrajectoryConfig, "trial": TrialConfig,
    "controller": ControllerConfig, "learning": LearningConfig, "design": DesignConfig,
    "plant": PlantConfig, "safety": SafetyConfig, "graph": GraphConfig, "live": LiveConfig,
    "hardware": HardwareConfig,
}
#: the ``seed`` row: written ``seed: 0`` in YAML, :attr:`Config.seed` in code
SEED_KEY = Key("int", 0, "seed of every random part (trial k uses (seed, k))")


def section_keys(cls: type) -> dict[str, Key]:
    """``{key name: Key}`` of a section class, in declaration order."""
    return {f.name: f.metadata["key"] for f in fields(cls)}
