"""The runner's in-trial progress line on a terminal, and the live view's hooks in it.

The live-view node writes ``logs/progress.json`` (trial, sample k of N, RMSE so far)
five times a second; on a TTY the runner redraws one line from it between the lines of
finished trials. Without a TTY nothing changes. Also here: what ``--live`` adds to the
runner (the port check before any node starts, the node's command-line parameters), so
the runner keeps only hook lines.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.live.server import DEFAULT_ADDRESS, check_port, parse_address

__all__ = ["TrialLine", "check_live", "live_params", "wants_live_node", "with_trial_line",
           "DEFAULT_ADDRESS"]


def check_live(args: Any) -> None:
    """``--live``: a bad address or a port in use raises, naming the flag (exit 2)."""
    if getattr(args, "live", None):
        if args.mode == "offline":
            raise IlcConfigError("--live", args.live, "the offline mode runs no graph to "
                                 "show; use --mode lockstep, or scripts/view_run.py on a run")
        check_port(*parse_address(args.live))


def wants_live_node(args: Any) -> bool:
    """Whether the graph gets a live-view node: ``--live``, or a terminal's progress line."""
    return bool(getattr(args, "live", None)) or progress_wanted(args)


def progress_wanted(args: Any) -> bool:
    return sys.stdout.isatty() and not getattr(args, "quiet", False)


def live_params(args: Any) -> list[str]:
    """The live-view node's ``-p`` parameters (after ``--ros-args``)."""
    address = getattr(args, "live", None)  # none: the node's default, no server
    return [*(["-p", f"live.address:={address}"] if address else []),
            "-p", f"live.progress:={'true' if progress_wanted(args) else 'false'}"]


class TrialLine:
    """One terminal line redrawn in place: ``trial k  sample i/N  rmse so far [..] rad``."""

    def __init__(self, out: Path, stream: IO[str] | None = None) -> None:
        self.path = out / "logs" / "progress.json"
        self.stream = stream or sys.stdout
        self.shown = False

    def clear(self) -> None:
        """Erase the line (before a finished trial's line is printed)."""
        if self.shown:
            self.stream.write("\r\x1b[K")
            self.shown = False

    def show(self) -> None:
        try:
            doc = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return
        if doc.get("done") or not doc.get("of") or doc.get("trial", -1) < 0:
            return
        rmse = " ".join(f"{x:.5f}" for x in np.asarray(doc["rmse"], dtype=float))
        self.stream.write(f"\r\x1b[Ktrial {doc['trial']:>3}  sample {doc['sample']:>6}/"
                          f"{doc['of']}  rmse so far [{rmse}] rad")
        self.stream.flush()
        self.shown = True


def with_trial_line(printer: Callable[[], None], out: Path, opts: Any) -> Callable[[], None]:
    """``printer`` (the finished trials' lines) with the in-trial line below them, on a
    terminal; ``printer`` itself otherwise."""
    if not progress_wanted(opts):
        return printer
    line = TrialLine(out)

    def both() -> None:
        line.clear()
        printer()
        line.show()

    return both
