"""The runner's flags, parsed once into a typed, frozen :class:`Options`."""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["MODES", "LAYOUTS", "Options", "default_layout", "parse_args"]

MODES = ("offline", "lockstep", "realtime", "hardware")
LAYOUTS = ("separate", "composed")


@dataclass(frozen=True)
class Options:
    """What one run of the runner was asked to do (see ``run_experiment.py --help``).

    ``mode`` is None until the configuration (or the resumed run) settles it.
    """

    config: Path | None = None
    resume: Path | None = None
    mode: str | None = None
    iterations: int | None = None
    duration: float | None = None  # [s]
    seed: int | None = None
    out: Path | None = None
    overrides: tuple[str, ...] = field(default_factory=tuple)
    processes: str | None = None  #: None until the mode settles it (default_layout)
    domain_id: int | None = None
    discovery_range: str = "localhost"
    no_record: bool = False
    rt_priority: int = 20
    no_report: bool = False
    quiet: bool = False
    force: bool = False
    live: str | None = None  #: HOST:PORT of the Foxglove server (--live)

    @property
    def record(self) -> bool:
        """Whether a graph run records bags."""
        return not self.no_record

    def with_(self, **changes: object) -> Options:
        """A copy with ``changes`` (the options are frozen)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="run_experiment.py",
        description="Run an ILC experiment: trials 0..N, a summary.json and (graph modes) "
                    "one rosbag2 directory per trial.",
    )
    ap.add_argument("--config", type=Path, help="experiment YAML (required unless --resume)")
    ap.add_argument("--resume", type=Path, metavar="RUN_DIR",
                    help="continue RUN_DIR from its last complete trial (its config and mode)")
    ap.add_argument("--mode", choices=MODES, default=None,
                    help="offline (no ROS), lockstep (deterministic graph; default), "
                         "realtime (1 kHz wall clock) or hardware (no plant node)")
    ap.add_argument("--iterations", type=int, default=None,
                    help="learning iterations N: trials 0..N (default: the config's)")
    ap.add_argument("--duration", type=float, default=None, help="trial length [s]")
    ap.add_argument("--seed", type=int, default=None, help="seed of the random plant parts")
    ap.add_argument("--out", type=Path, default=None,
                    help="run directory (default runs/<name>-<mode>-<time>)")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="SECTION.KEY=VALUE", help="override one config key (repeatable)")
    ap.add_argument("--processes", choices=LAYOUTS, default=None,
                    help="graph layout: one process per node, or all in one process "
                         "(default: composed in realtime and hardware, separate otherwise)")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS_DOMAIN_ID (default: a free one)")
    ap.add_argument("--discovery-range", choices=("localhost", "subnet"), default="localhost",
                    help="ROS_AUTOMATIC_DISCOVERY_RANGE (default localhost)")
    ap.add_argument("--no-record", action="store_true", help="graph modes: no bags")
    ap.add_argument("--rt-priority", type=int, default=20, metavar="P",
                    help="realtime and hardware: run the nodes SCHED_FIFO at priority P where "
                         "permitted "
                         "(0: normal scheduling; default 20)")
    ap.add_argument("--no-report", action="store_true", help="skip the report at the end")
    ap.add_argument("--quiet", action="store_true", help="no per-trial lines")
    ap.add_argument("--force", action="store_true",
                    help="overwrite a run directory that already holds a run")
    ap.add_argument("--live", nargs="?", const="127.0.0.1:8765", default=None,
                    metavar="HOST:PORT", help="graph modes: stream the run to Foxglove "
                    "(WebSocket; default 127.0.0.1:8765); layout foxglove/ilc_ros.json")
    return ap


def default_layout(mode: str) -> str:
    """The layout of a run that names none: ``composed`` in real time, where only it holds
    1 kHz on 2 cores (docs/benchmarks.md), and on hardware, whose feedback must close in
    time (one process: no hop between PD, mixer and the arm's topics); ``separate`` (as
    ``ros2 run``) otherwise."""
    return "composed" if mode in ("realtime", "hardware") else "separate"


def parse_args(argv: list[str] | None = None) -> Options:
    """Parse and check the runner's flags; a bad one exits 2 with a one-line message."""
    ap = _parser()
    ns = ap.parse_args(argv)
    if ns.config is None and ns.resume is None:
        ap.error("--config is required (or --resume RUN_DIR)")
    if ns.iterations is not None and ns.iterations < 0:
        ap.error(f"--iterations must be >= 0, got {ns.iterations}")
    if ns.duration is not None and not ns.duration > 0:
        ap.error(f"--duration must be > 0 s, got {ns.duration}")
    if ns.domain_id is not None and not 0 <= ns.domain_id <= 232:
        ap.error(f"--domain-id must be in 0..232, got {ns.domain_id}")
    values = vars(ns)
    values["overrides"] = tuple(values["overrides"])
    return Options(**values)
