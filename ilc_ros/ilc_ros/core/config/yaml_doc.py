"""A resolved configuration written back as a YAML document (sweeps' best point, an
identified model's configuration, the nodes' parameter file)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ilc_ros.core.config.schema import Config

__all__ = ["config_to_yaml"]


def config_to_yaml(cfg: Config) -> dict[str, Any]:
    """A resolved configuration as a YAML document the loader reads back as it is.

    Relative file paths are made absolute (the document may live anywhere, and nodes run
    elsewhere); ``config_dir`` is left out, since nothing in the document is relative.
    """
    doc = cfg.to_dict()
    del doc["config_dir"]
    for sec in ("robot", "plant"):
        urdf = doc[sec]["urdf"]
        if urdf and not urdf.startswith("package://") and not Path(urdf).is_absolute():
            doc[sec]["urdf"] = str(cfg.path(urdf).resolve())
    tfile = doc["trajectory"]["file"]
    if tfile and not Path(tfile).is_absolute():
        doc["trajectory"]["file"] = str(cfg.path(tfile).resolve())
    return doc
