"""A sweep's plan: the base configuration, what varies, and each row's resolved configuration.

Every point's configuration is made by the project's loader from the same file and
overrides the runner would take (``--set``, the swept keys, ``trial.iterations``,
``trial.duration``, ``seed``), so a bad key or value is reported exactly as the runner
reports it, naming the key, and a row's configuration is one the runner accepts.
"""

from __future__ import annotations

import copy
import hashlib
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ilc_ros.core.config import Config
from ilc_ros.core.config.schema import apply_override, load_config, validate_config
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.sweep.space import Param, point_overrides
from ilc_ros.sweep.task import PointTask

__all__ = ["Plan"]

# Sections (and keys) that decide whether an Experiment can be built at all: the model,
# the trajectory against the joint limits, the payload's frame.
_STRUCTURAL = ("robot", "trajectory", "safety")


@dataclass
class Plan:
    """What to run.

    Parameters
    ----------
    config : Path
        The base experiment YAML.
    base : list of str
        ``section.key=value`` overrides applied to every point (``--set``, the trial
        count and length).
    params : list of Param
    seeds : int
        Rows per point: seeds ``seed .. seed + seeds - 1`` of the base configuration.
    """

    config: Path
    base: list[str]
    params: list[Param]
    seeds: int = 1
    base_cfg: Config = field(init=False)

    def __post_init__(self) -> None:
        self.base_cfg = load_config(self.config, self.base)  # reports a bad file or --set
        # The file parsed once: each point is the loader's own steps on a copy of it
        # (apply_override for every override, then validate_config), as load_config does.
        self._raw = yaml.safe_load(Path(self.config).read_text()) or {}
        self._dir = Path(self.config).resolve().parent
        self._ids: dict[str, str] = {}

    @property
    def keys(self) -> list[str]:
        """Swept keys, in column order."""
        return [p.key for p in self.params]

    @property
    def iterations(self) -> int:
        """N: every row runs trials 0..N."""
        return int(self.base_cfg.trial.iterations)

    @property
    def joints(self) -> list[str]:
        """The base configuration's joints (the RMSE columns)."""
        return list(self.base_cfg.robot.joints)

    def seed_values(self) -> list[int]:
        """The seeds every point runs with."""
        s0 = int(self.base_cfg.seed)
        return [s0 + i for i in range(self.seeds)]

    def resolve(self, point: dict[str, Any], seed: int | None = None) -> Config:
        """The resolved configuration of ``point`` at ``seed`` (default: the base seed).

        Raises
        ------
        IlcConfigError
            Naming the key, if a value is not allowed for it.
        """
        extra = [] if seed is None else [f"seed={seed}"]
        raw = copy.deepcopy(self._raw)
        for assignment in [*self.base, *point_overrides(point), *extra]:
            apply_override(raw, assignment)
        return validate_config(raw, self._dir)

    def point_id(self, point: dict[str, Any]) -> str:
        """A point's identity: a hash of its resolved configuration at the base seed.

        The same configuration gives the same id whichever way it was reached (another
        grid that holds it, a resumed search), so a row on disk is never run again.
        """
        text = json.dumps(point, sort_keys=True)
        if text not in self._ids:
            self._remember(text, self.resolve(point))
        return self._ids[text]

    def _remember(self, text: str, cfg: Config) -> None:
        doc = {k: v for k, v in cfg.to_dict().items() if k not in ("name", "description")}
        blob = json.dumps(doc, sort_keys=True, default=str).encode()
        self._ids[text] = hashlib.sha1(blob).hexdigest()[:12]

    def tasks(self, point: dict[str, Any], done: set[tuple[str, int]]) -> list[PointTask]:
        """The rows of ``point`` not yet in ``done``."""
        return [self.task(point, s) for s in self.missing(point, done)]

    def missing(self, point: dict[str, Any], done: set[tuple[str, int]]) -> list[int]:
        """The seeds of ``point`` whose rows are not in ``done``."""
        pid = self.point_id(point)
        return [s for s in self.seed_values() if (pid, s) not in done]

    def task(self, point: dict[str, Any], seed: int) -> PointTask:
        """The row of ``point`` at ``seed``, its configuration resolved."""
        return PointTask(self.point_id(point), seed, self.resolve(point, seed), point)

    def preflight(self, points: Iterable[dict[str, Any]]) -> int:
        """Check every point before any task is submitted; returns how many were checked.

        Each point is resolved (schema, bounds, vector lengths), and each distinct model,
        trajectory and safety setting among them is built once as an
        :class:`~ilc_ros.core.sim.experiment.Experiment` of a few samples (URDF, joints,
        trajectory inside the joint limits, payload frame).

        Raises
        ------
        IlcConfigError
            The first problem, naming its key.
        """
        from ilc_ros.core.sim.experiment import Experiment

        built: set[str] = set()
        count = 0
        for point in points:
            cfg = self.resolve(point)
            self._remember(json.dumps(point, sort_keys=True), cfg)  # its id, for later
            count += 1
            doc = cfg.to_dict()
            shape = json.dumps([doc[s] for s in _STRUCTURAL]
                               + [cfg.plant.payload_frame, cfg.plant.payload_mass > 0,
                                  cfg.trial.rate],
                               sort_keys=True)
            if shape in built:
                continue
            built.add(shape)
            exp = Experiment(cfg, duration=min(cfg.trial.duration, 20.0 / cfg.trial.rate + 0.02))
            exp.make_plant()
        if count == 0:
            raise IlcConfigError("--param", "", "empty grid: no point to run")
        return count
