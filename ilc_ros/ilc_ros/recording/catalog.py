"""A run's bags and what a bag says about itself: trial indices, the bag list, the MCAP
metadata records, the stored configuration, and the run's own summary for cross-checks."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from ilc_ros.core.checks import FloatArray
from ilc_ros.recording.layout import CONFIG_ATTACHMENT, CONFIG_METADATA, BagError, mcap_file
from ilc_ros.recording.recovery import has_footer, scan

__all__ = ["trial_index_of", "list_trial_bags", "mcap_metadata", "read_config_yaml",
           "summary_rmse"]

_TRIAL_DIR = re.compile(r"^trial_(\d+)$")


def trial_index_of(path: Path) -> int | None:
    """The index in a ``trial_XXXX`` directory name, or None."""
    m = _TRIAL_DIR.match(Path(path).name)
    return int(m.group(1)) if m else None


def list_trial_bags(run_dir: Path) -> list[Path]:
    """The trial bag directories of a run, ``RUN_DIR/bags/trial_XXXX``, by trial index.

    Parameters
    ----------
    run_dir : Path
        A run directory (as ``run_experiment.py --out`` writes it).

    Returns
    -------
    list of Path
        Every ``trial_XXXX`` directory, whatever its state (see
        :func:`~ilc_ros.recording.recovery.bag_status`); empty if there is no ``bags/``.
    """
    bags = Path(run_dir) / "bags"
    if not bags.is_dir():
        return []
    found = [p for p in bags.iterdir() if p.is_dir() and _TRIAL_DIR.match(p.name)]
    return sorted(found, key=lambda p: (trial_index_of(p), p.name))


def mcap_metadata(path: Path) -> dict[str, dict[str, str]]:
    """The MCAP metadata records of a bag by name; the config attachment as a fallback.

    Works on an interrupted file too (read front to back, up to where it is cut).
    """
    f = mcap_file(path)
    if has_footer(f):
        with f.open("rb") as fh:
            reader = make_reader(fh)
            records = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
            attachments = [(a.name, bytes(a.data)) for a in reader.iter_attachments()]
    else:
        found = scan(f)
        records = [(m.name, dict(m.metadata)) for m in found.metadata]
        attachments = [(a.name, bytes(a.data)) for a in found.attachments]
    out = dict(records)
    if CONFIG_METADATA not in out:
        for name, data in attachments:
            if name == CONFIG_ATTACHMENT:
                out[CONFIG_METADATA] = {CONFIG_ATTACHMENT: data.decode()}
                break
    return out


def read_config_yaml(path: Path) -> str:
    """The experiment configuration text stored in a bag (metadata record or attachment).

    Raises
    ------
    BagError
        The bag holds no configuration.
    """
    meta = mcap_metadata(Path(path))
    try:
        return meta[CONFIG_METADATA][CONFIG_ATTACHMENT]
    except KeyError:
        raise BagError(f"{path}: no {CONFIG_METADATA} record or {CONFIG_ATTACHMENT}") from None



def summary_rmse(run_dir: Path) -> Mapping[int, FloatArray]:
    """Per-trial RMSE stored in ``RUN_DIR/summary.json`` (for cross-checks), {} if none."""
    f = Path(run_dir) / "summary.json"
    if not f.is_file():
        return {}
    try:
        doc = json.loads(f.read_text())
        return {int(t["index"]): np.asarray(t["rmse"], dtype=np.float64)
                for t in doc.get("trials", [])}
    except (json.JSONDecodeError, KeyError, TypeError, ValueError):
        return {}
