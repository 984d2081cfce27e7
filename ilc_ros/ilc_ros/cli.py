"""Command-line front end of ``scripts/run_experiment.py`` (also ``ilc_run_experiment``).

Exit codes: 0 success, 1 a run failed (a node crashed, a trial timed out), 2 bad
input (configuration or arguments), 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ilc_ros.core.config import load_config
from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.summary import table2_lines

__all__ = ["main", "parse_args", "MODES"]

MODES = ("offline", "lockstep", "realtime", "hardware")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse the runner's arguments."""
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
    ap.add_argument("--processes", choices=("separate", "composed"), default="separate",
                    help="graph layout: one process per node, or all in one process")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS_DOMAIN_ID (default: a free one)")
    ap.add_argument("--discovery-range", choices=("localhost", "subnet"), default="localhost",
                    help="ROS_AUTOMATIC_DISCOVERY_RANGE (default localhost)")
    ap.add_argument("--no-record", action="store_true", help="graph modes: no bags")
    ap.add_argument("--rt-priority", type=int, default=20, metavar="P",
                    help="realtime: run the nodes SCHED_FIFO at priority P where permitted "
                         "(0: normal scheduling; default 20)")
    ap.add_argument("--no-report", action="store_true", help="skip the report at the end")
    ap.add_argument("--quiet", action="store_true", help="no per-trial lines")
    ap.add_argument("--live", nargs="?", const="127.0.0.1:8765", default=None,
                    metavar="HOST:PORT", help="graph modes: stream the run to Foxglove "
                    "(WebSocket; default 127.0.0.1:8765); layout foxglove/ilc_ros.json")
    ap.add_argument("--force", action="store_true",
                    help="overwrite a run directory that already holds a run")
    args = ap.parse_args(argv)
    if args.config is None and args.resume is None:
        ap.error("--config is required (or --resume RUN_DIR)")
    if args.iterations is not None and args.iterations < 0:
        ap.error(f"--iterations must be >= 0, got {args.iterations}")
    if args.duration is not None and not args.duration > 0:
        ap.error(f"--duration must be > 0 s, got {args.duration}")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        ap.error(f"--domain-id must be in 0..232, got {args.domain_id}")
    return args


def _fmt(r: np.ndarray) -> str:
    return "[" + " ".join(f"{x:.5f}" for x in r) + "]"


def progress_line(k: int, n: int, rmse: Any, seconds: float, status: str) -> str:
    """The live line printed after each trial."""
    return f"trial {k:>3}/{n}  rmse {_fmt(np.asarray(rmse))} rad  {seconds:6.2f} s  {status}"


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    args = parse_args(argv)
    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    try:
        if args.resume is not None:
            cfg, args.mode = _resumed(args)
        else:
            cfg = load_config(args.config, overrides)
            args.mode = args.mode or "lockstep"
        if args.iterations is not None:
            cfg["trial"]["iterations"] = args.iterations
        if args.duration is not None:
            cfg["trial"]["duration"] = args.duration
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out = args.out or Path("runs") / f"{cfg['name']}-{args.mode}-{stamp}"
        from ilc_ros.live.progress import check_live

        check_live(args)  # a port in use: one line, exit 2, before any node starts
        if (out / "summary.json").exists() and not args.force and args.resume is None:
            raise IlcConfigError("--out", str(out), "already holds a run (summary.json); "
                                 "choose another directory or pass --force")
        if args.force:
            for stale in ("summary.json", "memory", "bags", "report"):
                _remove(out / stale)
        out.mkdir(parents=True, exist_ok=True)
        print(f"ilc_ros: {cfg['name']} | mode {args.mode} | trials 0..{cfg['trial']['iterations']}"
              f" of {cfg['trial']['duration']:g} s at {cfg['trial']['rate']:g} Hz | out {out}",
              flush=True)
        t0 = time.perf_counter()
        if args.mode == "offline":
            code = _run_offline(cfg, out, args.quiet)
        else:
            from ilc_ros.graph import run_graph

            code = run_graph(cfg, out, args)
    except IlcConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    except IlcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    print(f"wall time {time.perf_counter() - t0:.1f} s; summary: {out / 'summary.json'}")
    if code == 0 and args.mode != "offline":
        if not args.no_record and not args.no_report:
            from ilc_ros.report import make_report

            make_report(out)  # recomputes from the bags and prints Table 2 beside them
        else:
            _print_table2(cfg, out)
    return code


def _print_table2(cfg: dict[str, Any], out: Path) -> None:
    import json

    trials = json.loads((out / "summary.json").read_text())["trials"]
    print("\nRMSE [rad] against the paper's Table 2:")
    print("\n".join(table2_lines(cfg["robot"]["joints"], trials)))


def _resumed(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    """The configuration and mode of the run to resume; ``--out`` becomes that run."""
    import json

    from ilc_ros.core.config import validate_config

    path = args.resume / "summary.json"
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise IlcConfigError("--resume", str(args.resume), f"no summary.json there: {exc}") \
            from exc
    if doc.get("finished"):
        raise IlcConfigError("--resume", str(args.resume), "that run finished; nothing to do")
    if args.duration is not None or args.overrides or args.seed is not None:
        raise IlcConfigError("--resume", str(args.resume), "a resumed run keeps its "
                             "configuration: no --duration, --set or --seed")
    cfg = doc["config"]
    mode = args.mode or doc.get("mode", "lockstep")
    if mode == "offline":
        raise IlcConfigError("--resume", str(args.resume), "offline runs are not resumable")
    args.out = args.resume
    return validate_config(cfg, Path(cfg.get("config_dir", "."))), mode


def _remove(path: Path) -> None:
    import shutil

    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def _run_offline(cfg: dict[str, Any], out: Path, quiet: bool) -> int:
    from ilc_ros.offline import run_offline

    def progress(k: int, n: int, rmse: np.ndarray, dt: float, status: str) -> None:
        if not quiet:
            print(progress_line(k, n, rmse, dt, status), flush=True)

    res = run_offline(cfg, out_dir=out, progress=progress)
    trials = [{"index": i, "rmse": list(r)} for i, r in enumerate(res.rmse)]
    print("\nRMSE [rad] against the paper's Table 2:")
    print("\n".join(table2_lines(cfg["robot"]["joints"], trials)))
    return 0
