"""One experiment, one configuration: the schema, loading and validation.

Every tunable number of an experiment is a key of :data:`SCHEMA`, with its type,
default and description. The YAML file, the runner's ``--set`` overrides and the ROS
parameters the nodes declare are all checked against this one table, so there are no
hidden defaults in node code.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from ilc_ros.core.config_keys import Key, check_value
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.metrics import PAPER_EQ33

__all__ = ["Key", "SCHEMA", "load_config", "validate_config", "apply_override", "defaults"]


_J = ["joint1", "joint2", "joint3", "joint4"]

SCHEMA: dict[str, dict[str, Key]] = {
    "robot": {
        "urdf": Key("str", "package://ilc_ros/urdf/open_manipulator_x.urdf",
                    "URDF path: package://, absolute, or relative to the config file"),
        "joints": Key("names", _J, "controlled joints, in the order of every vector"),
        "gravity": Key("vec3", [0.0, 0.0, -9.81], "gravity in the world frame [m/s²]"),
        "effort_limit": Key("vec", [4.1] * 4, "symmetric effort limit [N·m]", lo=0.0,
                            positive=True),
        "armature": Key("vec", [0.0] * 4, "reflected rotor inertia the model assumes (the ID, "
                        "the model law and the design check use it) [kg·m²]", lo=0.0),
        "viscous": Key("vec", [0.0] * 4, "viscous friction the model assumes: fed forward "
                       "on q̇_d, and the model law's damping [N·m·s/rad]", lo=0.0),
        "coulomb": Key("vec", [0.0] * 4, "Coulomb friction the model assumes: fed forward as "
                       "coulomb tanh(q̇_d / coulomb_velocity) [N·m]", lo=0.0),
        "coulomb_velocity": Key("float", 0.02, "its smoothing velocity [rad/s]", lo=0.0,
                                positive=True),
    },
    "trajectory": {
        "kind": Key("str", "sine", "sine (eq. 33) or csv", choices=("sine", "csv")),
        "amplitude": Key("vec", list(PAPER_EQ33["amplitude"]), "sine amplitude [rad]"),
        "omega": Key("vec", list(PAPER_EQ33["omega"]), "sine angular frequency [rad/s]"),
        "phase": Key("vec", [0.0] * 4, "sine phase [rad]"),
        "offset": Key("vec", [0.0] * 4, "sine offset [rad]"),
        "file": Key("str", "", "csv: file with columns time, <joints> [s, rad]"),
        "smoothing": Key("float", -1.0,
                         "csv: smoothing-spline penalty; -1 picks it by cross-validation"),
    },
    "trial": {
        "duration": Key("float", 20.0, "trial length [s]", lo=0.0, positive=True),
        "rate": Key("float", 1000.0, "control rate [Hz]", lo=1.0, hi=20000.0),
        "run_up": Key("float", 0.0, "before the trajectory's t = 0 the trial spends this "
                      "long going from rest into q_d(0) at its velocity (learned, not scored; "
                      "homing goes to where it starts), 0: none [s]", lo=0.0),
        "iterations": Key("int", 10, "learning iterations: trials 0..N are run", lo=0),
        "reference_rate": Key("float", 100.0, "knot rate of /ilc/reference; the control grid "
                              "is quintic-Hermite interpolated from the knots [Hz]", lo=0.0,
                              positive=True),
    },
    "controller": {
        "kp": Key("vec", [8.0] * 4, "proportional gain [N·m/rad]", lo=0.0),
        "kd": Key("vec", [0.1] * 4, "derivative gain [N·m·s/rad]", lo=0.0),
        "velocity": Key("str", "filtered", "velocity for the D term: measured or filtered "
                        "(low-pass derivative of position, as the paper)",
                        choices=("measured", "filtered")),
        "velocity_cutoff": Key("float", 50.0, "cut-off of the velocity filter [Hz]", lo=0.0,
                               positive=True),
    },
    "learning": {
        "law": Key("str", "paper", "paper (eq. 8), robust (Q-filtered eq. 8) or model "
                   "(inverse of the linearised model, Q-filtered)",
                   choices=("paper", "robust", "model")),
        "gamma": Key("float", 0.3, "learning gain [-]", lo=0.0, positive=True),
        "q_cutoff": Key("float", 2.0, "robust: Q-filter cut-off; model: its upper bound (the "
                        "design check picks the cut-off) [Hz]", lo=0.0, positive=True),
        "q_order": Key("int", 2, "robust, model: Butterworth order of one Q-filter pass",
                       lo=1, hi=8),
        "feedforward_limit": Key("vec", [4.1] * 4, "bound on |tau_ilc| [N·m]", lo=0.0,
                                 positive=True),
        "monitor": Key("str", "none", "on RMSE growth: none (report), stop, rollback",
                       choices=("none", "stop", "rollback")),
        "monitor_tolerance": Key("float", 0.1, "relative RMSE growth that trips the monitor",
                                 lo=0.0),
        "monitor_patience": Key("int", 1, "consecutive tripped trials before learning "
                                "freezes (1: at the first)", lo=1, hi=1000),
        # Reference-update ILC (hardware.interface trajectory, position command only):
        # q_ref = q_d + dq, dq[k+1] = Q(dq[k] + L e[k] advanced by the lead); gamma is L
        # (or, with design identify, the fraction of the servo model's inverse DC gain).
        "reference_design": Key("str", "identify", "reference update: L and lead from "
                                "gamma and reference_lead (fixed), or from a servo model "
                                "fitted to trial 0 (identify)", choices=("fixed", "identify")),
        "reference_lead": Key("float", 0.03, "reference update: phase lead of e [s]", lo=0.0),
        "reference_limit": Key("vec", [0.1] * 4, "reference update: bound on |dq| [rad]",
                               lo=0.0, positive=True),
    },
    "design": {
        "mass_uncertainty": Key("float", 0.5, "design check: the true inertia and gravity "
                                "torque may be (1+u) or 1/(1+u) times the model's [-]", lo=0.0),
        "friction": Key("vec", [0.6] * 4, "design check: unmodelled viscous friction up to "
                        "[N·m·s/rad]", lo=0.0),
        "friction_min": Key("vec", [0.1] * 4, "design check: and at least (the gearbox's "
                            "least damping) [N·m·s/rad]", lo=0.0),
        "delay": Key("float", 0.0, "loop delay beyond the zero-order hold, for the check and "
                     "the model law's lead [s]", lo=0.0),
        "margin": Key("float", 0.05, "the law's convergence factor must stay below 1 - margin "
                      "(model law: picks its Q cut-off by it) [-]", lo=0.0, hi=0.9),
    },
    "plant": {
        "urdf": Key("str", "", "the simulated arm's URDF, which the keys below alter; empty: "
                    "robot.urdf (a model identified from the arm keeps the arm as it was)"),
        "integrator": Key("str", "euler", "semi-implicit euler or rk4", choices=("euler", "rk4")),
        "substeps": Key("int", 4, "integration steps per control period", lo=1, hi=1000),
        "mass_scale": Key("float", 1.0, "true link masses / URDF masses [-]", lo=0.0,
                          positive=True),
        "inertia_scale": Key("float", 1.0, "true link inertias / URDF inertias [-]", lo=0.0,
                             positive=True),
        "viscous": Key("vec", [0.0] * 4, "viscous friction [N·m·s/rad]", lo=0.0),
        "coulomb": Key("vec", [0.0] * 4, "Coulomb friction [N·m]", lo=0.0),
        "coulomb_velocity": Key("float", 0.02, "tanh smoothing velocity of Coulomb [rad/s]",
                                lo=0.0, positive=True),
        "payload_mass": Key("float", 0.0, "payload point mass [kg]", lo=0.0),
        "payload_frame": Key("str", "end_effector_link", "frame the payload is fixed in"),
        "payload_com": Key("vec3", [0.0, 0.0, 0.0], "payload position in that frame [m]"),
        "armature": Key("vec", [0.0] * 4, "reflected rotor inertia per joint [kg·m²]",
                        lo=0.0),
        "sensor_resolution": Key("float", 0.0, "encoder step [rad/count]; 0 = ideal", lo=0.0),
        "sensor_noise": Key("float", 0.0, "position noise std [rad]", lo=0.0),
        "velocity_resolution": Key("float", 0.0, "velocity step [rad/s/count]; 0 = ideal",
                                   lo=0.0),
        "velocity_noise": Key("float", 0.0, "velocity noise std [rad/s]", lo=0.0),
        "disturbance_amplitude": Key("vec", [0.0] * 4, "repetitive torque amplitude [N·m]",
                                     lo=0.0),
        "disturbance_omega": Key("vec", [1.0] * 4, "repetitive torque frequency [rad/s]"),
        "noise_torque_std": Key("vec", [0.0] * 4, "non-repetitive torque std [N·m]", lo=0.0),
        "noise_torque_cutoff": Key("float", 5.0, "non-repetitive torque bandwidth [Hz]",
                                   lo=0.0, positive=True),
    },
    "safety": {
        # 15 ms: the hold begins within 20 ms of a contributor's death, the 2 ms watchdog
        # tick and a scheduling delay included.
        "watchdog_timeout": Key("float", 0.015, "realtime: a contributor silent this long "
                                "while samples flow holds the arm and aborts the trial [s]",
                                lo=0.0, positive=True),
        "hold_kp": Key("vec", [8.0] * 4, "hold: PD + gravity at the held position [N·m/rad]",
                       lo=0.0),
        "hold_kd": Key("vec", [0.1] * 4, "hold: derivative gain [N·m·s/rad]", lo=0.0),
        "max_tracking_error": Key("vec", [0.5] * 4, "abort the trial beyond this |q_d - q| "
                                  "[rad]", lo=0.0, positive=True),
        "limit_margin": Key("float", 0.01, "abort the trial this close to a joint limit "
                            "[rad]", lo=0.0),
        "max_latency": Key("float", 0.0, "hardware: state-to-command latency the loop may "
                           "keep (median over 1 s) before the brake takes over; 0 derives "
                           "it from the design check: 0.8 of what the PD and hold loops "
                           "tolerate beyond design.delay and one controller cycle [s]",
                           lo=0.0),
        "stall": Key("float", 0.1, "hardware: one sample this late, or a gap this long "
                     "between samples, brakes the arm and stops the run [s]", lo=0.0,
                     positive=True),
        "brake_delay": Key("float", 0.1, "hardware: the brake (gravity at the measured pose "
                           "plus a soft PD) must stay stable with this much loop delay; its "
                           "gains are the hold's scaled down until it does [s]", lo=0.0,
                           positive=True),
        "brake_ramp": Key("float", 0.2, "hardware: the brake ramps in from the last command "
                          "over this long [s]", lo=0.0),
        "engage_ramp": Key("float", 0.25, "hardware: the first commands ramp in from zero "
                           "over this long [s]", lo=0.0),
        "calibration": Key("float", 3.0, "hardware: before the arm moves, a real-time trial "
                           "this long on a simulated arm, at 1.5 times trial.rate, measures "
                           "the host's latency and CPU margin; 0 skips it [s]", lo=0.0),
    },
    "graph": {
        "step_timeout": Key("float", 10.0, "lockstep: plant waits this long for a command [s]",
                            lo=0.0, positive=True),
        "ready_timeout": Key("float", 60.0, "manager waits this long for the nodes [s]",
                             lo=0.0, positive=True),
        "realtime_lead": Key("float", 0.5, "realtime: trial starts this long after it is "
                             "announced [s]", lo=0.0, positive=True),
    },
    "live": {
        "rate": Key("float", 200.0, "live view (--live): samples streamed per second of trial "
                    "time [Hz], every (trial.rate / rate)-th; 0: every sample", lo=0.0),
    },
    "hardware": {
        "home_time": Key("float", 3.0, "homing: quintic move to the trial's first pose "
                         "(q_d(0), or the run-up's start) lasts this long [s]",
                         lo=0.0, positive=True),
        "settle_window": Key("float", 3.0, "homing: time allowed after the move to settle [s]",
                             lo=0.0, positive=True),
        "settle_time": Key("float", 0.3, "homing: tolerances must hold this long [s]",
                           lo=0.0),
        "settle_position": Key("float", 0.01, "homing: position tolerance [rad]", lo=0.0,
                               positive=True),
        "settle_velocity": Key("float", 0.05, "homing: velocity tolerance [rad/s]", lo=0.0,
                               positive=True),
        "start_lead": Key("float", 0.3, "a trial starts this long after it is prepared [s]",
                          lo=0.0, positive=True),
        "interface": Key("str", "effort", "effort (/effort_controller/commands per sample) "
                         "or trajectory (one JointTrajectory per trial to a "
                         "JointTrajectoryController)", choices=("effort", "trajectory")),
        "trajectory_topic": Key("str", "/arm_controller/joint_trajectory",
                                "trajectory: the JointTrajectoryController's topic"),
        "command_interfaces": Key("names", ["position"], "trajectory: the controller's "
                                  "command interfaces (position, or position and effort)"),
        "run_up": Key("float", 1.0, "trajectory: the trial's trajectory starts this long "
                      "before sample 0, from rest, into q_ref(0) with its velocity [s]",
                      lo=0.0, positive=True),
        "stop_time": Key("float", 1.0, "trajectory: after the trial the arm is brought to "
                         "rest over this long (a JTC rejects a last point with velocity) [s]",
                         lo=0.0, positive=True),
    },
    "seed": {"value": Key("int", 0, "seed of every random part (trial k uses (seed, k))")},
}

_TOP_SCALARS = {"seed"}  # written as `seed: 0` in YAML, stored as seed.value
_META = {"name", "description"}


def defaults() -> dict[str, Any]:
    """The configuration with every key at its default."""
    out: dict[str, Any] = {sec: {k: copy.deepcopy(v.default) for k, v in keys.items()}
                           for sec, keys in SCHEMA.items()}
    out["name"] = "default"
    out["description"] = ""
    return out


def validate_config(raw: Mapping[str, Any], base_dir: Path | None = None) -> dict[str, Any]:
    """Check ``raw`` against :data:`SCHEMA` and fill in defaults.

    Parameters
    ----------
    raw : mapping
        Parsed YAML: sections of keys, ``seed`` as a plain integer.
    base_dir : Path or None
        Directory relative paths (URDF, CSV) are resolved against; stored as
        ``config_dir``.

    Returns
    -------
    dict
        The resolved configuration (every key present).

    Raises
    ------
    IlcConfigError
        On the first unknown key, wrong type, wrong vector length or bad value.
    """
    if not isinstance(raw, Mapping):
        raise IlcConfigError("<root>", raw, "expected a mapping of sections")
    cfg = defaults()
    for sec, body in raw.items():
        if sec in _META:
            cfg[sec] = str(body)
            continue
        if sec == "config_dir":
            continue
        if sec not in SCHEMA:
            raise IlcConfigError(sec, body, f"unknown section; expected {sorted(SCHEMA)}")
        if sec in _TOP_SCALARS and not isinstance(body, Mapping):
            body = {"value": body}
        if not isinstance(body, Mapping):
            raise IlcConfigError(sec, body, "expected a mapping of keys")
        for k in body:
            if k not in SCHEMA[sec]:
                raise IlcConfigError(f"{sec}.{k}", body[k],
                                     f"unknown key; {sec} has {sorted(SCHEMA[sec])}")
    # joints first: they fix the vector length n for everything else.
    robot = raw.get("robot", {}) or {}
    joints = check_value("robot.joints", robot.get("joints", cfg["robot"]["joints"]),
                    SCHEMA["robot"]["joints"], 0)
    n = len(joints)
    for sec, keys in SCHEMA.items():
        body = raw.get(sec, {})
        if sec in _TOP_SCALARS and not isinstance(body, Mapping):
            body = {"value": body}
        body = body or {}
        for k, key in keys.items():
            value = body.get(k, key.default)
            if key.kind == "vec" and k not in body and len(key.default) != n:
                value = [key.default[0]] * n  # defaults are written for 4 joints
            cfg[sec][k] = check_value(f"{sec}.{k}", value, key, n)
    if cfg["trajectory"]["kind"] == "csv" and not cfg["trajectory"]["file"]:
        raise IlcConfigError("trajectory.file", "", "kind csv needs a file")
    cfg["config_dir"] = str(base_dir) if base_dir is not None else str(Path.cwd())
    return cfg


def _yaml_error(exc: yaml.YAMLError) -> str:
    """PyYAML's multi-line message as one line (error reports are one line each)."""
    if isinstance(exc, yaml.MarkedYAMLError) and exc.problem:
        where = exc.problem_mark or exc.context_mark
        at = f" at line {where.line + 1}, column {where.column + 1}" if where else ""
        ctx = f" ({exc.context})" if exc.context else ""
        return f"{exc.problem}{at}{ctx}"
    return " ".join(str(exc).split())


def apply_override(raw: dict[str, Any], assignment: str) -> None:
    """Apply ``section.key=value`` (value parsed as YAML) to ``raw`` in place.

    Raises
    ------
    IlcConfigError
        If the assignment is malformed.
    """
    path, sep, text = assignment.partition("=")
    parts = path.strip().split(".")
    if not sep or not path or (len(parts) != 2 and parts != ["seed"]):
        raise IlcConfigError("--set", assignment, "expected section.key=value")
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise IlcConfigError(path, text, f"not valid YAML: {_yaml_error(exc)}") from exc
    if parts == ["seed"]:
        raw["seed"] = value
        return
    sec = raw.setdefault(parts[0], {})
    if not isinstance(sec, dict):
        raise IlcConfigError(parts[0], sec, "expected a mapping of keys")
    sec[parts[1]] = value


def load_config(path: str | Path, overrides: list[str] | None = None) -> dict[str, Any]:
    """Read, override and validate a YAML experiment file.

    Raises
    ------
    IlcConfigError
        If the file cannot be read or parsed, or any key is bad.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise IlcConfigError("--config", str(p), f"cannot read: {exc.strerror}") from exc
    try:
        raw = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise IlcConfigError("--config", str(p), f"not valid YAML: {_yaml_error(exc)}") from exc
    if not isinstance(raw, dict):
        raise IlcConfigError("--config", str(p), "expected a mapping of sections")
    for ov in overrides or []:
        apply_override(raw, ov)
    return validate_config(raw, p.resolve().parent)
