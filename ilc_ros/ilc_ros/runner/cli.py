"""Command-line front end of ``scripts/run_experiment.py`` (also ``ilc_run_experiment``).

Exit codes: 0 success, 1 a run failed or went wrong on the way (a node crashed, a trial
timed out or was aborted, the arm was held or braked, a homing move failed; the first
cause is the last line printed), 2 bad input (configuration or arguments, or a host the
hardware calibration refused), 130 interrupted.
"""

from __future__ import annotations

import json
import shutil
import signal
import sys
import time
from pathlib import Path

import numpy as np

from ilc_ros.core.config import Config
from ilc_ros.core.config.schema import load_config, validate_config
from ilc_ros.core.errors import IlcConfigError, IlcError, error_line, exit_code
from ilc_ros.recording.summary import is_paper_scenario
from ilc_ros.runner.options import MODES, Options, default_layout, parse_args
from ilc_ros.runner.progress import print_table2, progress_line

__all__ = ["main", "parse_args", "MODES"]


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    # Ctrl-C (SIGINT) stops the run even where it was inherited ignored: a shell starts a
    # background job so, and Python then keeps ignoring it (the run went on, nodes and all).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    opts = parse_args(argv)
    try:
        from ilc_ros.live.progress import check_live

        check_live(opts)  # a port in use: one line, exit 2, before any node starts
        cfg, opts = _settle(opts)
        out = opts.out
        assert out is not None  # _settle chose it
        print(f"ilc_ros: {cfg.name} | mode {opts.mode} | trials 0..{cfg.trial.iterations}"
              f" of {cfg.trial.duration:g} s at {cfg.trial.rate:g} Hz | out {out}",
              flush=True)
        _design_check(cfg)
        if opts.mode == "hardware" and cfg.hardware.interface == "effort" \
                and cfg.safety.calibration > 0:
            from ilc_ros.runner.calibrate import calibrate

            calibrate(cfg, opts)  # before the arm moves; IlcConfigError refuses the host
        t0 = time.perf_counter()
        if opts.mode == "offline":
            code = _run_offline(cfg, out, opts.quiet)
        else:
            from ilc_ros.runner.supervisor import run_graph

            code = run_graph(cfg, out, opts)
    except (IlcError, KeyboardInterrupt) as exc:
        print(error_line(exc), file=sys.stderr)
        return exit_code(exc)
    print(f"wall time {time.perf_counter() - t0:.1f} s; summary: {out / 'summary.json'}")
    if code != 0:
        if (cause := first_cause(out)) is not None:  # after the nodes' reports: the cause
            print(f"error: {cause}", file=sys.stderr, flush=True)
        return code
    if opts.mode != "offline":
        if opts.record and not opts.no_report:
            from ilc_ros.report.run_report import make_report

            make_report(out)  # recomputes from the bags and prints Table 2 beside them
        else:
            trials = json.loads((out / "summary.json").read_text())["trials"]
            print_table2(list(cfg.robot.joints), trials, is_paper_scenario(cfg))
    if (cause := first_cause(out)) is not None:
        print(f"error: {cause}", file=sys.stderr, flush=True)
        return 1
    return code


def first_cause(out: Path) -> str | None:
    """What first went wrong in the run at ``out`` (summary.json), or None.

    A run that failed names its error; one that finished names the first aborted trial,
    or the first incident the manager wrote (a hold, a failed homing move).
    """
    try:
        doc = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    causes: list[str] = []
    for t in doc.get("trials", []):
        if t.get("status") == "aborted":
            causes.append(f"trial {t['index']} aborted"
                          + (f": {t['abort_reason']}" if t.get("abort_reason") else ""))
            break
    incidents = [str(x) for x in doc.get("incidents", []) or []]
    if doc.get("error"):
        return str(doc["error"])
    first = incidents[:1] + causes
    return first[0] if first else None


def _design_check(cfg: Config) -> None:
    """Print the PD loop's stability margin and the law's convergence before anything moves.

    Raises
    ------
    IlcConfigError
        On an unstable design (the message names the keys to change).
    """
    from ilc_ros.core.laws.design import design_check
    from ilc_ros.core.sim.experiment import Experiment

    exp = Experiment(cfg)
    print("\n".join(design_check(cfg, exp.model, exp.ref).lines), flush=True)


def _settle(opts: Options) -> tuple[Config, Options]:
    """The resolved configuration, and the options with mode and run directory settled."""
    overrides = list(opts.overrides)
    if opts.seed is not None:
        overrides.append(f"seed={opts.seed}")
    if opts.resume is not None:
        cfg, mode = _resumed(opts)
        opts = opts.with_(mode=mode, out=opts.resume)
    else:
        assert opts.config is not None  # parse_args insists on one of the two
        cfg = load_config(opts.config, overrides)
        opts = opts.with_(mode=opts.mode or "lockstep")
    if opts.processes is None:
        opts = opts.with_(processes=default_layout(str(opts.mode)))
    # --iterations and --duration are keys like any other: checked by the schema.
    if opts.iterations is not None:
        cfg = cfg.replace(trial={"iterations": opts.iterations})
    if opts.duration is not None:
        cfg = cfg.replace(trial={"duration": opts.duration})
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = opts.out or Path("runs") / f"{cfg.name}-{opts.mode}-{stamp}"
    if (out / "summary.json").exists() and not opts.force and opts.resume is None:
        raise IlcConfigError("--out", str(out), "already holds a run (summary.json); "
                             "choose another directory or pass --force")
    if opts.force:
        for stale in ("summary.json", "memory", "bags", "report"):
            _remove(out / stale)
    out.mkdir(parents=True, exist_ok=True)
    return cfg, opts.with_(out=out)


def _resumed(opts: Options) -> tuple[Config, str]:
    """The configuration and mode of the run to resume."""
    run = opts.resume
    assert run is not None
    try:
        doc = json.loads((run / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        raise IlcConfigError("--resume", str(run), f"no summary.json there: {exc}") from exc
    if doc.get("finished"):
        raise IlcConfigError("--resume", str(run), "that run finished; nothing to do")
    if opts.duration is not None or opts.overrides or opts.seed is not None:
        raise IlcConfigError("--resume", str(run), "a resumed run keeps its "
                             "configuration: no --duration, --set or --seed")
    cfg = doc["config"]
    mode = opts.mode or doc.get("mode", "lockstep")
    if mode == "offline":
        raise IlcConfigError("--resume", str(run), "offline runs are not resumable")
    return validate_config(cfg), mode  # (the record holds its config_dir)


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def _run_offline(cfg: Config, out: Path, quiet: bool) -> int:
    from ilc_ros.runner.offline import run_offline

    def progress(k: int, n: int, rmse: np.ndarray, dt: float, status: str) -> None:
        if not quiet:
            print(progress_line(k, n, rmse, dt, status), flush=True)

    res = run_offline(cfg, out_dir=out, progress=progress)
    print_table2(list(cfg.robot.joints), [{"index": i, "rmse": list(r)}
                                          for i, r in enumerate(res.rmse)],
                 is_paper_scenario(cfg))
    return 0
