"""A resolved configuration written back as a YAML document (sweeps' best point, an
identified model's configuration)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["config_to_yaml"]


def config_to_yaml(cfg: dict[str, Any]) -> dict[str, Any]:
    """A resolved configuration as a YAML document the loader reads back as it is.

    Relative file paths are made absolute (the document may live anywhere); ``seed``
    becomes the top-level integer the YAML files use.
    """
    base = Path(cfg["config_dir"])
    doc: dict[str, Any] = {"name": cfg["name"], "description": cfg.get("description", "")}
    for sec, body in cfg.items():
        if sec in ("name", "description", "config_dir") or not isinstance(body, dict):
            continue
        doc[sec] = dict(body)
    doc["seed"] = doc.pop("seed")["value"]
    for sec in ("robot", "plant"):
        urdf = doc[sec]["urdf"]
        if urdf and not urdf.startswith("package://") and not Path(urdf).is_absolute():
            doc[sec]["urdf"] = str((base / urdf).resolve())
    tfile = doc["trajectory"]["file"]
    if tfile and not Path(tfile).is_absolute():
        doc["trajectory"]["file"] = str((base / tfile).resolve())
    return doc
