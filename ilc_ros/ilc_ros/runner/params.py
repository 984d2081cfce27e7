"""The one ROS parameter file every node of a graph run reads."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from ilc_ros.core.config import SCHEMA

__all__ = ["write_params"]


def write_params(cfg: dict[str, Any], path: Path, mode: str, out_dir: Path,
                 wait_recorder: bool, resume: bool = False) -> None:
    """Write ``cfg`` as a ``/**: ros__parameters`` file every node reads.

    Floats are written as floats even when integral: a parameter's YAML type must match
    its declared type (``1000`` fails against a declared ``1000.0``). Relative file
    paths are resolved against the configuration's directory, since the nodes run
    elsewhere.
    """
    params: dict[str, Any] = {"mode": mode, "manager.out_dir": str(out_dir.resolve()),
                              "manager.wait_recorder": wait_recorder, "manager.resume": resume}
    base = Path(cfg["config_dir"])
    for sec, keys in SCHEMA.items():
        for key, spec in keys.items():
            value = cfg[sec][key] if sec != "seed" else cfg["seed"]["value"]
            if spec.kind == "float":
                value = float(value)
            elif spec.kind in ("vec", "vec3"):
                value = [float(x) for x in value]
            elif sec in ("robot", "plant") and key == "urdf" and value and \
                    not value.startswith("package://"):
                value = str((base / value).resolve())
            elif sec == "trajectory" and key == "file" and value:
                value = str((base / value).resolve())
            params[f"{sec}.{key}"] = value
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=False))
