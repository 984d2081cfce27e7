"""The lines the runner prints: one per finished trial, and Table 2 at the end."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ilc_ros.recording.summary import rmse_table_lines

__all__ = ["progress_line", "TrialPrinter", "print_table2"]


def _fmt(r: np.ndarray) -> str:
    return "[" + " ".join(f"{x:.5f}" for x in r) + "]"


def progress_line(k: int, n: int, rmse: Any, seconds: float, status: str) -> str:
    """The live line printed after each trial (``rmse`` per joint [rad], ``seconds`` wall)."""
    return f"trial {k:>3}/{n}  rmse {_fmt(np.asarray(rmse))} rad  {seconds:6.2f} s  {status}"


class TrialPrinter:
    """Prints each trial ``summary.json`` gained since the last call, once."""

    def __init__(self, out: Path, quiet: bool) -> None:
        self.out = out
        self.quiet = quiet
        self.shown = 0

    def __call__(self) -> None:
        try:
            doc = json.loads((self.out / "summary.json").read_text())
        except (OSError, ValueError):
            return  # not written yet, or being replaced: the next call reads it
        trials = doc.get("trials", [])
        n = doc.get("iterations", len(trials) - 1)
        for t in trials[self.shown:]:
            if not self.quiet:
                extra = ""
                if "on_time_fraction" in t:
                    extra = (f"  on-time {100 * t['on_time_fraction']:.2f} %  jitter p99 "
                             f"{t['jitter_p99_ms']:.3f} ms  skipped {t['skipped_samples']}")
                    if t.get("stall_period_s"):
                        extra += (f"  PERIODIC stalls every {t['stall_period_s']:.2f} s (a "
                                  "kernel's throttling, not noise)")
                print(progress_line(t["index"], n, t["rmse"], t.get("wall_s", 0.0),
                                    t["status"]) + extra, flush=True)
        self.shown = len(trials)


def print_table2(joints: list[str], trials: list[dict[str, Any]], paper: bool) -> None:
    """The run's RMSE table: beside the paper's Table 2 when the run is its scenario
    (:func:`ilc_ros.recording.summary.is_paper_scenario`), else trial 0 against the last."""
    print()
    print("\n".join(rmse_table_lines(joints, trials, paper)))
