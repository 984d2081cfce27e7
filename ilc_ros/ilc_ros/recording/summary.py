"""The run directory's ``summary.json`` and ILC memory files, written atomically.

Shared by the offline runner and the iteration manager so both modes write the same
file. Each write goes to a temporary file that is then renamed, so a crash leaves the
previous complete version in place.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ilc_ros import __version__
from ilc_ros.core.config import Config
from ilc_ros.core.metrics import PAPER_EQ33, PAPER_TABLE2

__all__ = ["RunSummary", "atomic_write_bytes", "save_memory", "load_memory", "table2_lines",
           "resume_point", "is_paper_scenario", "rmse_table_lines"]


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a fsynced temporary file and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_memory(run_dir: Path, trial: int, tau_ilc: np.ndarray) -> Path:
    """Store the ILC memory used in ``trial`` as ``memory/trial_XXXX.npy`` (N, n) [N·m]."""
    import io

    buf = io.BytesIO()
    np.save(buf, np.asarray(tau_ilc, dtype=np.float64))
    path = run_dir / "memory" / f"trial_{trial:04d}.npy"
    atomic_write_bytes(path, buf.getvalue())
    return path


def load_memory(run_dir: Path, trial: int) -> np.ndarray:
    """Read back what :func:`save_memory` wrote."""
    return np.asarray(np.load(run_dir / "memory" / f"trial_{trial:04d}.npy"))


class RunSummary:
    """Builds and rewrites ``DIR/summary.json`` after every trial.

    Parameters
    ----------
    run_dir : Path
    mode : str
        ``offline``, ``lockstep``, ``realtime`` or ``hardware``.
    cfg : Config
        The resolved configuration.
    """

    def __init__(self, run_dir: Path, mode: str, cfg: Config, **extra: Any) -> None:
        self.path = run_dir / "summary.json"
        self.doc: dict[str, Any] = {
            "version": __version__,
            "mode": mode,
            "joints": list(cfg.robot.joints),
            "rmse_of": "true joint position of the plant (sim) / measured position (hardware)",
            "units": {"rmse": "rad", "max_error": "rad", "wall_s": "s"},
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "config": cfg.to_dict(),
            "paper_table2": {k: list(v) for k, v in PAPER_TABLE2.items()},
            "trials": [],
            **extra,
        }

    def resume_from(self, trials: list[dict[str, Any]]) -> None:
        """Continue a run: keep its completed ``trials`` and its start time."""
        old = json.loads(self.path.read_text())
        self.doc["trials"] = list(trials)
        self.doc["started"] = old.get("started", self.doc["started"])
        self.doc["resumed"] = [*old.get("resumed", []), {
            "at_trial": len(trials), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}]
        self.write(finished=False)

    def add_trial(self, index: int, rmse: np.ndarray, status: str, **fields: Any) -> None:
        """Append trial ``index`` and rewrite the file."""
        entry: dict[str, Any] = {"index": index, "rmse": [float(x) for x in rmse],
                                 "status": status}
        for k, v in fields.items():
            entry[k] = [float(x) for x in v] if isinstance(v, np.ndarray) else v
        self.doc["trials"].append(entry)
        self.write()

    def write(self, **fields: Any) -> None:
        """Rewrite the file, optionally setting top-level ``fields``."""
        self.doc.update(fields)
        atomic_write_bytes(self.path, json.dumps(self.doc, indent=2).encode() + b"\n")


def resume_point(run_dir: Path) -> tuple[int, list[dict[str, Any]]]:
    """The trial a resumed run starts at, and the completed trials before it.

    Trial k counts as complete when summary.json holds it and the memory for trial k + 1
    is stored (both written as trial k ends); otherwise trial k runs again.
    """
    trials = json.loads((run_dir / "summary.json").read_text())["trials"]
    k = len(trials)
    while k > 0 and not (run_dir / "memory" / f"trial_{k:04d}.npy").exists():
        k -= 1
    return k, trials[:k]


def is_paper_scenario(cfg: Config | Mapping[str, Any]) -> bool:
    """Whether a resolved configuration is the scenario of the paper's Table 2: four joints
    following eq. 33 (a sine with its amplitudes and frequencies, no phase, no offset).
    Any other arm or trajectory has no published figures to compare with."""
    if isinstance(cfg, Config):
        cfg = cfg.to_dict()
    traj = cfg.get("trajectory")
    if not isinstance(traj, dict) or traj.get("kind") != "sine" \
            or len(cfg.get("robot", {}).get("joints", [])) != 4:
        return False
    try:
        same = all(np.allclose(np.asarray(traj[k], dtype=float), v, rtol=0, atol=1e-9)
                   for k, v in PAPER_EQ33.items())
        still = all(np.allclose(np.asarray(traj.get(k, [0.0] * 4), dtype=float), 0.0)
                    for k in ("phase", "offset"))
    except (KeyError, TypeError, ValueError):
        return False
    return bool(same and still)


def _name_width(joints: list[str]) -> int:
    """The joint-name column of the RMSE tables: 10, or the longest name and two spaces."""
    return max(10, 2 + max((len(j) for j in joints), default=0))


def table2_lines(joints: list[str], trials: list[dict[str, Any]]) -> list[str]:
    """Lines comparing trial 0 and trial 10 with the paper's Table 2."""
    by_index = {t["index"]: t for t in trials}
    first, tenth = by_index.get(0), by_index.get(10)
    w = _name_width(joints)
    lines = [f"{'joint':<{w}}{'paper before':>14}{'ours trial 0':>14}"
             f"{'paper after 10':>16}{'ours trial 10':>15}"]
    for j, name in enumerate(joints):
        pb = PAPER_TABLE2["before"][j] if j < 4 else float("nan")
        pa = PAPER_TABLE2["after_10"][j] if j < 4 else float("nan")
        o0 = f"{first['rmse'][j]:.4f}" if first else "-"
        o10 = f"{tenth['rmse'][j]:.4f}" if tenth else "-"
        lines.append(f"{name:<{w}}{pb:>14.4f}{o0:>14}{pa:>16.4f}{o10:>15}")
    return lines


def rmse_table_lines(joints: list[str], trials: list[dict[str, Any]],
                     paper: bool) -> list[str]:
    """The run's RMSE table with its title: beside the paper's Table 2 when ``paper``
    (:func:`is_paper_scenario`), else trial 0 against the last trial, with the cut."""
    if paper:
        return ["RMSE [rad] against the paper's Table 2:", *table2_lines(joints, trials)]
    if not trials:
        return ["RMSE [rad]: no trial completed"]
    by_index = {t["index"]: t for t in trials}
    first, last = by_index.get(0), by_index[max(by_index)]
    w = _name_width(joints)
    k = last["index"]
    lines = [f"RMSE [rad], trial 0 and trial {k}:",
             f"{'joint':<{w}}{'trial 0':>12}{f'trial {k}':>12}{'cut':>9}"]
    for j, name in enumerate(joints):
        r0 = float(first["rmse"][j]) if first else float("nan")
        rk = float(last["rmse"][j])
        cut = f"{r0 / rk:.1f}x" if first and rk > 0 else "-"
        lines.append(f"{name:<{w}}{(f'{r0:.5f}' if first else '-'):>12}{rk:>12.5f}{cut:>9}")
    return lines
