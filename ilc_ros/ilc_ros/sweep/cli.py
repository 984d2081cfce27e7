"""Command line of ``scripts/sweep.py`` (also ``ilc_sweep``): offline experiments over a
grid or a search, on Dask.

Exit codes: 0 done (failed points are results, recorded with their reason), 1 the
cluster could not be used, 2 bad input (one line naming the key or flag, before any
task is submitted), 130 interrupted (every finished row is on disk: run the same
command again to continue).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from ilc_ros.core.errors import IlcConfigError, IlcError, error_line, exit_code
from ilc_ros.sweep.drivers import ListDriver, OptunaDriver
from ilc_ros.sweep.execute import check_address, open_client, run_rows
from ilc_ros.sweep.objective import AGGREGATES, parse_objective
from ilc_ros.sweep.plan import Plan
from ilc_ros.sweep.report import best_point, score_points, summary_lines
from ilc_ros.sweep.space import (
    corner_points,
    grid_points,
    parse_param,
    random_points,
    value_text,
)
from ilc_ros.sweep.store import ResultsStore, write_best
from ilc_ros.sweep.task import PointTask

__all__ = ["main", "parse_args"]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse the sweep's arguments."""
    ap = argparse.ArgumentParser(
        prog="sweep.py",
        description="Offline ILC experiments over a grid or a search of configuration keys, "
                    "on Dask distributed; results.csv, best.yaml and plots in --out.")
    ap.add_argument("--config", type=Path, required=True, help="base experiment YAML")
    ap.add_argument("--param", action="append", default=[], metavar="SECTION.KEY=VALUES",
                    help="a swept key: v1,v2,... (YAML; vectors as [a,b,c,d]) or lo:hi:n "
                         "(lo:hi:n:log geometric; searches sample lo:hi); repeatable")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="SECTION.KEY=VALUE", help="fixed override of the base (repeatable)")
    ap.add_argument("--iterations", type=int, default=None, help="trials 0..N per row")
    ap.add_argument("--duration", type=float, default=None, help="trial length [s]")
    ap.add_argument("--seeds", type=int, default=1, help="rows per point: seeds s..s+N-1")
    ap.add_argument("--search", choices=("grid", "random", "optuna"), default="grid")
    ap.add_argument("--n", type=int, default=None, help="random/optuna: points to run")
    ap.add_argument("--objective", default="worst",
                    help="worst[@K] | mean[@K] (RMSE at trial K, default the last) | "
                         "trials@TARGET (first trial with worst RMSE <= TARGET rad) | "
                         "regrowth (default worst)")
    ap.add_argument("--aggregate", choices=AGGREGATES, default="mean",
                    help="a point's score over its seeds (default mean)")
    ap.add_argument("--sample-seed", type=int, default=0, help="random/optuna sampler seed")
    ap.add_argument("--workers", type=int, default=None,
                    help="embedded LocalCluster: worker processes (default one per core)")
    ap.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                    help="join this Dask scheduler instead of starting a LocalCluster")
    ap.add_argument("--out", type=Path, default=None,
                    help="sweep directory (default sweeps/<name>-<search>-<time>); the same "
                         "--out again resumes")
    ap.add_argument("--storage", default=None,
                    help="optuna: RDB URL of the study (default sqlite:///OUT/optuna.db)")
    ap.add_argument("--study", default=None, help="optuna: study name (default from the plan)")
    ap.add_argument("--top", type=int, default=10, help="rows of the summary table")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    ap.add_argument("--quiet", action="store_true", help="no per-row progress lines")
    args = ap.parse_args(argv)
    if args.workers is not None and args.scheduler is not None:
        ap.error("--workers is for the embedded cluster; a --scheduler has its own workers")
    args.workers = args.workers or os.cpu_count() or 1
    for flag, value, least in (("--seeds", args.seeds, 1), ("--workers", args.workers, 1),
                               ("--top", args.top, 0)):
        if value < least:
            ap.error(f"{flag} must be >= {least}, got {value}")
    if args.search != "grid" and (args.n is None or args.n < 1):
        ap.error(f"--search {args.search} needs --n >= 1")
    if args.search == "grid" and args.n is not None:
        ap.error("--n is for --search random|optuna; a grid runs every combination")
    return args


def _base_overrides(args: argparse.Namespace) -> list[str]:
    base = list(args.overrides)
    if args.iterations is not None:
        base.append(f"trial.iterations={args.iterations}")
    if args.duration is not None:
        base.append(f"trial.duration={args.duration}")
    return base


def _setup(args: argparse.Namespace) -> tuple[Plan, Any, ResultsStore, Any, Path]:
    """Everything that can be wrong with the input, checked before a cluster exists."""
    params = [parse_param(p) for p in args.param]
    plan = Plan(args.config, _base_overrides(args), params, args.seeds)
    objective = parse_objective(args.objective, plan.iterations)
    if args.search == "grid":
        points = grid_points(params)
    elif args.search == "random":
        points = random_points(params, args.n, args.sample_seed)
    else:
        if not params:
            raise IlcConfigError("--param", "", "an optuna search needs a swept key")
        points = corner_points(params)
    plan.preflight(points)
    if args.scheduler is not None:
        check_address(args.scheduler)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = args.out or Path("sweeps") / f"{plan.base_cfg.name}-{args.search}-{stamp}"
    if out.exists() and not out.is_dir():
        raise IlcConfigError("--out", str(out), "is a file, not a directory")
    out.mkdir(parents=True, exist_ok=True)
    store = ResultsStore(out / "results.csv", plan.keys, plan.iterations, plan.joints)
    done = store.done()
    if args.search == "optuna":
        storage = args.storage or f"sqlite:///{(out / 'optuna.db').resolve()}"
        name = args.study or "ilc-sweep-" + hashlib.sha1(json.dumps(
            [plan.point_id({}), args.param, args.seeds]).encode()).hexdigest()[:10]

        def score(pid: str) -> float:
            pts = [p for p in score_points(store, objective, args.aggregate)
                   if p.point_id == pid]
            return pts[0].value if pts else math.nan

        driver: Any = OptunaDriver(plan, done, storage, name, args.n, score,
                                   args.sample_seed)
    else:
        driver = ListDriver(plan, points, done)
    return plan, objective, store, driver, out


def _fmt_point(point: dict[str, Any]) -> str:
    return " ".join(f"{k}={value_text(v)}" for k, v in point.items())


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    args = parse_args(argv)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        plan, objective, store, driver, out = _setup(args)
    except IlcConfigError as exc:
        print(f"sweep: {error_line(exc)}", file=sys.stderr)
        return exit_code(exc)
    on_disk = len(store.rows)
    todo = driver.total
    print(f"sweep: {plan.base_cfg.name} | {args.search} over {plan.keys or 'no key'} | "
          f"{plan.seeds} seed(s) | trials 0..{plan.iterations} of "
          f"{plan.base_cfg.trial.duration:g} s | out {out}", flush=True)
    print(f"sweep: {on_disk} rows already in results.csv, {todo} rows to run", flush=True)
    pl = plan.base_cfg.plant
    random_parts = pl.sensor_noise or pl.velocity_noise or any(pl.noise_torque_std)
    if plan.seeds > 1 and not random_parts and not any(
            k in ("plant.sensor_noise", "plant.velocity_noise", "plant.noise_torque_std")
            for k in plan.keys):
        print("sweep: note: the plant has no random part (plant.sensor_noise, "
              "velocity_noise, noise_torque_std): every seed gives the same rows", flush=True)
    t_start = time.perf_counter()
    stats = {"rows": 0, "t0": t_start, "builds": 0}

    def on_result(task: PointTask, result: dict[str, Any]) -> None:
        ok = result["status"] == "ok"
        value = objective(result["rmse"], plan.iterations) if ok else math.nan
        store.append(result, task.point, value)
        stats["rows"] += 1
        stats["builds"] += int(bool(result.get("model_built")))
        if args.quiet:
            return
        rate = stats["rows"] / max(1e-9, time.perf_counter() - stats["t0"])
        left = max(0, todo - stats["rows"])
        what = f"objective {value:.4g}" if ok else f"FAILED: {result['reason'][:90]}"
        print(f"[{stats['rows']:>4}/{todo}] {task.point_id} seed {task.seed} "
              f"{_fmt_point(task.point)}  {what}  {result.get('wall_s', 0):.2f} s "
              f"on {result.get('worker', '?')} | {rate:.2f} rows/s, "
              f"ETA {left / rate if rate > 0 else 0:.0f} s", flush=True)

    try:
        if todo > 0:
            with open_client(args.scheduler, args.workers) as (client, threads, where):
                print(f"sweep: {where} (up in {time.perf_counter() - t_start:.1f} s)",
                      flush=True)
                stats["t0"] = time.perf_counter()
                run_rows(client, driver, max(2, 2 * threads), on_result)
                stats["t1"] = time.perf_counter()  # before the cluster's teardown
    except (IlcError, KeyboardInterrupt) as exc:
        more = f"; {len(store.rows)} rows in {store.path}: run the same command again to " \
            "continue" if isinstance(exc, KeyboardInterrupt) else ""
        print(f"sweep: {error_line(exc)}{more}", file=sys.stderr)
        return exit_code(exc)
    return _finish(args, plan, objective, store, out, stats)


def _finish(args: argparse.Namespace, plan: Plan, objective: Any, store: ResultsStore,
            out: Path, stats: dict[str, Any]) -> int:
    """Summary table, best.yaml, plots."""
    elapsed = stats.get("t1", time.perf_counter()) - stats["t0"]
    if stats["rows"]:
        rows_s = stats["rows"] / max(elapsed, 1e-9)
        print(f"sweep: {stats['rows']} rows in {elapsed:.1f} s: {rows_s:.2f} rows/s, "
              f"{rows_s / plan.seeds:.2f} points/s; {stats['builds']} model builds "
              f"(once per worker)")
    points = score_points(store, objective, args.aggregate)
    print("\n".join(summary_lines(points, plan.keys, objective, args.top)))
    best = best_point(points)
    if best is None:
        print("sweep: no point succeeded; no best.yaml", file=sys.stderr)
    else:
        cfg = plan.resolve(best.point).replace(
            name=f"{plan.base_cfg.name}-best",
            description=f"best point of the sweep in {out.resolve()}")
        note = (f"Best point of sweep {out.resolve()}: {objective.label} = {best.value:.6g} "
                f"({args.aggregate} over seeds {best.seeds})\n"
                + "\n".join(f"  {k} = {value_text(v)}" for k, v in best.point.items())
                + "\nRun it: scripts/run_experiment.py --config best.yaml")
        write_best(out / "best.yaml", cfg, note)
        print(f"sweep: best point {best.point_id} ({_fmt_point(best.point) or 'the base'}) "
              f"-> {out / 'best.yaml'}")
    if not args.no_plots and points:
        from ilc_ros.sweep.plots import plot_sweep  # matplotlib only when plotting

        paths = plot_sweep(out, points, plan.keys, objective)
        print("sweep: plots " + ", ".join(str(p) for p in paths))
    print(f"sweep: results {store.path}")
    return 0
