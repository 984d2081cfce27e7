"""One experiment, one configuration: the schema, loading and validation.

Every tunable number of an experiment is a key of :data:`SCHEMA`, with its type,
default and description: the metadata of the typed sections' fields
(:mod:`ilc_ros.core.config.sections`), and :func:`validate_config` builds the frozen
:class:`~ilc_ros.core.config.sections.Config` that the core and the nodes take. The YAML
file, the runner's ``--set`` overrides and the ROS parameters the nodes declare are all
checked against this one table, so there are no hidden defaults in node code.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ilc_ros.core.config.keys import Key, check_value
from ilc_ros.core.config.sections import (
    SECTIONS,
    SEED_KEY,
    ControllerConfig,
    DesignConfig,
    GraphConfig,
    HardwareConfig,
    LearningConfig,
    LiveConfig,
    PlantConfig,
    RobotConfig,
    SafetyConfig,
    TrajectoryConfig,
    TrialConfig,
    section_keys,
)
from ilc_ros.core.errors import IlcConfigError

__all__ = [
    "Key", "SCHEMA", "Config", "load_config", "validate_config", "apply_override", "defaults",
]


#: ``{section: {key: Key}}``: the sections' field metadata (:mod:`.sections`) as one table,
#: with ``seed`` as its one key ``value``; the nodes' parameters and the docs read it.
SCHEMA: dict[str, dict[str, Key]] = {
    **{sec: section_keys(cls) for sec, cls in SECTIONS.items()}, "seed": {"value": SEED_KEY}}

_TOP_SCALARS = {"seed"}  # written as `seed: 0` in YAML, stored as Config.seed
_META = {"name", "description"}


def _plain(value: Any) -> Any:
    """A field's value as YAML writes it (lists, not arrays or tuples)."""
    if isinstance(value, np.ndarray):
        return [float(x) for x in value]
    if isinstance(value, tuple):
        return list(value)
    return value


@dataclass(frozen=True, eq=False)
class Config:
    """One validated experiment (build it with ``load_config`` or ``validate_config``).

    Attributes
    ----------
    robot, trajectory, trial, controller, learning, design, plant, safety, graph, live, \
hardware
        The sections (``docs/configuration.md`` lists every key).
    seed : int
        Seed of every random part.
    name, description : str
    config_dir : str
        Directory that relative paths (URDF, CSV) are resolved against.
    """

    robot: RobotConfig
    trajectory: TrajectoryConfig
    trial: TrialConfig
    controller: ControllerConfig
    learning: LearningConfig
    design: DesignConfig
    plant: PlantConfig
    safety: SafetyConfig
    graph: GraphConfig
    live: LiveConfig
    hardware: HardwareConfig
    seed: int
    name: str = "default"
    description: str = ""
    config_dir: str = "."

    @property
    def n_joints(self) -> int:
        """Joints controlled, n: the length of every vector."""
        return len(self.robot.joints)

    @property
    def period_ns(self) -> int:
        """The control grid's spacing, 1 / ``trial.rate`` to the nanosecond [ns]."""
        return round(1e9 / self.trial.rate)

    @property
    def period(self) -> float:
        """The control grid's spacing [s] (:attr:`period_ns`, as every loop steps it)."""
        return self.period_ns * 1e-9

    @property
    def knot_ns(self) -> int:
        """The reference's knot spacing, 1 / ``trial.reference_rate`` [ns]."""
        return round(1e9 / self.trial.reference_rate)

    def samples(self, duration: float | None = None) -> tuple[int, int]:
        """``(n_samples, scored_from)``: ``trial.run_up`` plus ``duration`` (default
        ``trial.duration``) on the control grid, and the first sample scored."""
        d = self.trial.duration if duration is None else duration
        return (round((self.trial.run_up + d) * self.trial.rate),
                round(self.trial.run_up * self.trial.rate))

    @property
    def n_samples(self) -> int:
        """Samples of one trial, the run-up included."""
        return self.samples()[0]

    @property
    def scored_from(self) -> int:
        """The first sample scored (after the run-up)."""
        return self.samples()[1]

    def path(self, relative: str) -> Path:
        """``relative`` resolved against :attr:`config_dir` (absolute paths unchanged)."""
        return Path(self.config_dir) / relative

    def to_dict(self) -> dict[str, Any]:
        """The configuration as parsed YAML (``config_dir`` included): what
        ``validate_config`` takes back, and what ``summary.json`` records."""
        out: dict[str, Any] = {"name": self.name, "description": self.description,
                               "config_dir": self.config_dir}
        for sec in SECTIONS:
            body = getattr(self, sec)
            out[sec] = {f.name: _plain(getattr(body, f.name)) for f in fields(body)}
        out["seed"] = self.seed
        return out

    def override(self, *assignments: str) -> Config:
        """A new configuration with ``section.key=value`` assignments applied and checked.

        Raises
        ------
        IlcConfigError
            On a malformed assignment or a bad value.
        """
        raw = self.to_dict()
        for a in assignments:
            apply_override(raw, a)
        return validate_config(raw, Path(self.config_dir))

    def replace(self, **sections: Any) -> Config:
        """A new configuration with some keys replaced, e.g. ``replace(learning={"gamma":
        0.5})``, checked like a file's.

        Raises
        ------
        IlcConfigError
            On an unknown section or key, or a bad value.
        """
        raw = self.to_dict()
        for sec, values in sections.items():
            if sec == "seed":
                raw["seed"] = values
            elif isinstance(raw.get(sec), dict):
                raw[sec].update(values)
            else:
                raw[sec] = values
        return validate_config(raw, Path(self.config_dir))


def defaults() -> dict[str, Any]:
    """The configuration with every key at its default, as parsed YAML."""
    out: dict[str, Any] = {sec: {k: copy.deepcopy(v.default) for k, v in keys.items()}
                           for sec, keys in SCHEMA.items() if sec not in _TOP_SCALARS}
    out["seed"] = SEED_KEY.default
    out["name"] = "default"
    out["description"] = ""
    return out


def _frozen(value: Any, kind: str) -> Any:
    """A checked value as the typed section holds it: read-only arrays, tuples of names."""
    if kind in ("vec", "vec3"):
        arr = np.array(value, dtype=float)
        arr.flags.writeable = False
        return arr
    if kind == "names":
        return tuple(value)
    return value


def validate_config(raw: Mapping[str, Any], base_dir: Path | None = None) -> Config:
    """Check ``raw`` against :data:`SCHEMA`, fill in defaults, and freeze it.

    Parameters
    ----------
    raw : mapping
        Parsed YAML: sections of keys, ``seed`` as a plain integer.
    base_dir : Path or None
        Directory relative paths (URDF, CSV) are resolved against; stored as
        ``config_dir`` (default: ``raw["config_dir"]`` when a record has it, else the
        working directory).

    Returns
    -------
    Config
        The resolved configuration (every key present and checked).

    Raises
    ------
    IlcConfigError
        On the first unknown key, wrong type, wrong vector length or bad value.
    """
    if not isinstance(raw, Mapping):
        raise IlcConfigError("<root>", raw, "expected a mapping of sections")
    meta = {"name": "default", "description": ""}
    for sec, body in raw.items():
        if sec in _META:
            meta[sec] = str(body)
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
    joints_key = SCHEMA["robot"]["joints"]
    joints = check_value("robot.joints", robot.get("joints", joints_key.default), joints_key, 0)
    n = len(joints)
    checked: dict[str, dict[str, Any]] = {}
    for sec, keys in SCHEMA.items():
        body = raw.get(sec, {})
        if sec in _TOP_SCALARS and not isinstance(body, Mapping):
            body = {"value": body}
        body = body or {}
        checked[sec] = {}
        for k, spec in keys.items():
            value = body.get(k, spec.default)
            if spec.kind == "vec" and k not in body and len(spec.default) != n:
                value = [spec.default[0]] * n  # defaults are written for 4 joints
            checked[sec][k] = _frozen(check_value(f"{sec}.{k}", value, spec, n), spec.kind)
    if checked["trajectory"]["kind"] == "csv" and not checked["trajectory"]["file"]:
        raise IlcConfigError("trajectory.file", "", "kind csv needs a file")
    sections = {sec: cls(**checked[sec]) for sec, cls in SECTIONS.items()}
    return Config(**sections, seed=checked["seed"]["value"], name=meta["name"],
                  description=meta["description"],
                  config_dir=str(base_dir) if base_dir is not None
                  else str(raw.get("config_dir") or Path.cwd()))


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


def load_config(path: str | Path, overrides: list[str] | None = None) -> Config:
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
