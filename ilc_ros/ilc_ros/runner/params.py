"""The one ROS parameter file every node of a graph run reads."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from ilc_ros.core.config import Config
from ilc_ros.core.config.schema import SCHEMA
from ilc_ros.core.config.yaml_doc import config_to_yaml

__all__ = ["write_params"]


def write_params(cfg: Config, path: Path, mode: str, out_dir: Path,
                 wait_recorder: bool, resume: bool = False) -> None:
    """Write ``cfg`` as a ``/**: ros__parameters`` file every node reads.

    Floats are written as floats even when integral: a parameter's YAML type must match
    its declared type (``1000`` fails against a declared ``1000.0``). Relative file
    paths are resolved against the configuration's directory
    (:func:`~ilc_ros.core.config.yaml_doc.config_to_yaml`), since the nodes run elsewhere.
    """
    params: dict[str, Any] = {"mode": mode, "manager.out_dir": str(out_dir.resolve()),
                              "manager.wait_recorder": wait_recorder, "manager.resume": resume}
    doc = config_to_yaml(cfg)
    for sec, keys in SCHEMA.items():
        for key, spec in keys.items():
            value = doc[sec][key] if sec != "seed" else doc["seed"]
            # (to_dict gives vectors as float lists; a float may still read as an integer)
            params[f"{sec}.{key}"] = float(value) if spec.kind == "float" else value
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=False))
