"""A sweep's results on disk: ``results.csv``, one row per point and seed, and ``best.yaml``.

Rows are appended as they come in, each with one ``write`` of the whole line on a file
opened for appending, then ``fsync``: a killed sweep leaves whole rows, at most a torn
last line, which the next start cuts off. A row on disk is a finished row; a sweep
started again with the same ``--out`` skips it. The header fixes the sweep's columns
(swept keys, trial count, joints): a directory holding another sweep's rows is refused.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from ilc_ros.core.config import Config
from ilc_ros.core.config.yaml_doc import config_to_yaml
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.sweep.space import value_text

__all__ = ["ResultsStore", "columns", "write_best", "config_to_yaml"]

FIXED = ["point_id", "seed"]
OUTCOME = ["status", "reason", "objective", "worst_last", "trials_run", "wall_s", "worker"]


def columns(keys: Sequence[str], iterations: int, joints: Sequence[str]) -> list[str]:
    """The header: identity, swept keys, outcome, then ``rmse_t<k>_<joint>`` [rad]."""
    rm = [f"rmse_t{k}_{j}" for k in range(iterations + 1) for j in joints]
    return [*FIXED, *keys, *OUTCOME, *rm, "trial_status"]


def _num(x: float) -> str:
    return "" if not math.isfinite(x) else f"{x:.10g}"


class ResultsStore:
    """``results.csv`` of one sweep.

    Parameters
    ----------
    path : Path
    keys : sequence of str
        Swept keys, in column order.
    iterations : int
        N (trials 0..N).
    joints : sequence of str

    Raises
    ------
    IlcConfigError
        If the file holds rows of a sweep with other columns.
    """

    def __init__(self, path: Path, keys: Sequence[str], iterations: int,
                 joints: Sequence[str]) -> None:
        self.path = path
        self.keys = list(keys)
        self.iterations = iterations
        self.joints = list(joints)
        self.header = columns(keys, iterations, joints)
        self.rows: list[dict[str, str]] = []
        if path.exists() and path.stat().st_size > 0:
            self._load()
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._append_line(self.header)

    def _load(self) -> None:
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):  # a line torn by a kill: that row was never finished
            with open(self.path, "r+b") as fh:
                fh.truncate(end)
            data = data[:end]
        reader = csv.reader(io.StringIO(data.decode()))
        header = next(reader, None)
        if header != self.header:
            raise IlcConfigError("--out", str(self.path.parent),
                                 "holds results.csv of another sweep (other swept keys, "
                                 "--iterations or joints); choose another --out")
        self.rows = [dict(zip(header, r, strict=True)) for r in reader if r]

    def _append_line(self, fields: Sequence[str]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(fields)
        line = buf.getvalue().encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line)  # one write: the row is on disk whole or not at all
            os.fsync(fd)
        finally:
            os.close(fd)

    def done(self) -> set[tuple[str, int]]:
        """``(point_id, seed)`` of every row on disk."""
        return {(r["point_id"], int(r["seed"])) for r in self.rows}

    def append(self, result: dict[str, Any], point: dict[str, Any], objective: float) -> dict:
        """Write the row of one finished task and return it as read back (strings)."""
        rmse: list[list[float]] = result["rmse"]
        worst_last = max(rmse[-1]) if rmse else math.nan
        row: dict[str, str] = {
            "point_id": result["point_id"], "seed": str(result["seed"]),
            **{k: value_text(point[k]) for k in self.keys},
            "status": result["status"], "reason": result["reason"],
            "objective": _num(objective), "worst_last": _num(worst_last),
            "trials_run": str(len(rmse)), "wall_s": f"{result.get('wall_s', 0.0):.3f}",
            "worker": result.get("worker", ""),
            "trial_status": ";".join(result.get("trial_status", [])),
        }
        for k in range(self.iterations + 1):
            for j, name in enumerate(self.joints):
                row[f"rmse_t{k}_{name}"] = _num(rmse[k][j]) if k < len(rmse) else ""
        self._append_line([row[c] for c in self.header])
        self.rows.append(row)
        return row

    def rmse_of(self, row: dict[str, str]) -> list[list[float]]:
        """Per-trial, per-joint RMSE [rad] of a row, for the trials it ran."""
        out = []
        for k in range(self.iterations + 1):
            cells = [row[f"rmse_t{k}_{j}"] for j in self.joints]
            if any(c == "" for c in cells):
                break
            out.append([float(c) for c in cells])
        return out

    def point_of(self, row: dict[str, str]) -> dict[str, Any]:
        """The swept keys' values of a row."""
        return {k: json.loads(row[k]) for k in self.keys}


def write_best(path: Path, cfg: Config, comment: str) -> None:
    """Write ``cfg`` to ``path`` atomically (temporary file, then rename)."""
    doc = config_to_yaml(cfg)
    text = "".join(f"# {line}\n" for line in comment.splitlines())
    text += yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=99)
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
