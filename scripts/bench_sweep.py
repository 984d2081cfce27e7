#!/usr/bin/env python3
"""Speed of sweeps: points per second on an embedded LocalCluster, and the scaling with workers.

Runs the same grid with ``scripts/sweep.py`` (embedded cluster, one thread per worker)
for each ``--workers`` count, interleaved and repeated (``--repeats``), each into a fresh
directory, and prints per run the rows per second of the compute phase (from the first
submission to the last row on disk; the cluster's start and teardown are not in it), and
per worker count the median, the speed-up against one worker, and the load average, since
on a shared machine the other tenants' load decides how much a second worker can get.
The control, measured before every run: the machine's own parallel factor just then, the
throughput of two CPU-bound Python processes side by side over that of one alone (2.0 on
two idle cores; what any two workers could get at best).

With ``--paired N`` it also runs, on one embedded cluster of two workers, N pairs of the
same rows: all pinned to one worker, then spread over both, back to back (a few seconds
apart, so that the machine's load drifts little between the two halves of a pair), and
prints the median of the pairs' speed-ups.

Run from the repository root: ``.venv/bin/python scripts/bench_sweep.py``.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import _bench
from _bench import ROOT, Clocks

RATE = re.compile(r"sweep: (\d+) rows in ([\d.]+) s: ([\d.]+) rows/s, ([\d.]+) points/s")


_SPIN = ("import time; t = time.perf_counter(); x = 0\n"
         "for i in range(3_000_000): x += i\n"
         "print(time.perf_counter() - t)")


def parallel_factor() -> float:
    """Throughput of two CPU-bound processes at once over one alone (2.0: two free cores)."""
    def spin(n: int) -> list[float]:
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN], stdout=subprocess.PIPE,
                                  text=True) for _ in range(n)]
        return [float(p.communicate()[0]) for p in procs]

    alone = spin(1)[0]
    pair = spin(2)
    return 2 * alone / statistics.mean(pair)


def one_run(workers: int, grid: list[str], iterations: int, duration: float,
            config: Path, out: Path) -> tuple[float, float, float]:
    """(points/s, compute seconds, wall seconds of the whole command) of one sweep."""
    cmd = [sys.executable, str(ROOT / "scripts" / "sweep.py"), "--config", str(config),
           "--iterations", str(iterations), "--duration", str(duration), "--workers",
           str(workers), "--out", str(out), "--no-plots", "--quiet"]
    for p in grid:
        cmd += ["--param", p]
    with Clocks() as c:
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=1800)
    if res.returncode != 0:
        raise SystemExit(f"sweep failed ({res.returncode}): {res.stderr.strip()}")
    m = RATE.search(res.stdout)
    if m is None:
        raise SystemExit(f"no rate line in the sweep's output:\n{res.stdout}")
    return float(m.group(4)), float(m.group(2)), c.wall


def paired(pairs: int, grid: list[str], iterations: int, duration: float,
           config: Path) -> list[float]:
    """Speed-ups of two workers over one, each from a pair of back-to-back batches."""
    from ilc_ros.sweep.execute import open_client
    from ilc_ros.sweep.plan import Plan
    from ilc_ros.sweep.space import grid_points, parse_param
    from ilc_ros.sweep.task import run_point

    plan = Plan(config, [f"trial.iterations={iterations}", f"trial.duration={duration}"],
                [parse_param(p) for p in grid])
    tasks = [t for pt in grid_points(plan.params) for t in plan.tasks(pt, set())]
    out = []
    with open_client(None, 2) as (client, _threads, _where):
        workers = sorted(client.scheduler_info(n_workers=-1)["workers"])
        for i in range(pairs):
            secs = []
            for mode, allowed in (("one", workers[:1]), ("two", workers)):
                with Clocks() as c:
                    futs = [client.submit(run_point, t, key=f"{t.key}-{i}-{mode}",
                                          pure=False, workers=allowed,
                                          allow_other_workers=False) for t in tasks]
                    client.gather(futs)
                secs.append(c.wall)
            out.append(secs[0] / secs[1])
            print(f"pair {i + 1}: one worker {len(tasks) / secs[0]:.2f} points/s, two "
                  f"{len(tasks) / secs[1]:.2f} points/s: {secs[0] / secs[1]:.2f} x", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "paper.yaml")
    ap.add_argument("--param", action="append", default=None,
                    help="grid keys (default controller.kp=4,6,8,10 learning.gamma=0.2,0.4)")
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--paired", type=int, default=0, metavar="N",
                    help="also N back-to-back pairs on one two-worker cluster")
    args = ap.parse_args(argv)
    grid = args.param or ["controller.kp=4,6,8,10", "learning.gamma=0.2,0.4"]
    print(_bench.machine_line(), flush=True)
    print(f"grid {' '.join(grid)} | trials 0..{args.iterations} of {args.duration:g} s | "
          f"{os.cpu_count()} cores | python {sys.version.split()[0]}")
    rates: dict[int, list[float]] = {w: [] for w in args.workers}
    factors: list[float] = []
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        for rep in range(args.repeats):
            # Alternate the order, so that a drift of the machine's load hits both alike.
            for w in args.workers if rep % 2 == 0 else args.workers[::-1]:
                factor = parallel_factor()
                factors.append(factor)
                load = os.getloadavg()[0]
                pps, secs, wall = one_run(w, grid, args.iterations, args.duration,
                                          args.config, Path(tmp) / f"r{rep}w{w}")
                rates[w].append(pps)
                print(f"run {rep + 1} workers {w}: {pps:6.2f} points/s  (compute {secs:5.1f} s,"
                      f" command {wall:5.1f} s; before it: load average {load:.1f}, machine "
                      f"parallel factor {factor:.2f})", flush=True)
    if args.repeats > 0:
        base = statistics.median(rates[args.workers[0]])
        print(f"\n{'workers':>7}  {'points/s (median)':>17}  {'speed-up':>8}  runs")
        for w in args.workers:
            med = statistics.median(rates[w])
            runs = " ".join(f"{r:.2f}" for r in rates[w])
            print(f"{w:>7}  {med:17.2f}  {med / base:8.2f}  {runs}")
    if factors:
        print(f"machine parallel factor (two spinning processes / one): median "
              f"{statistics.median(factors):.2f}, range {min(factors):.2f}-{max(factors):.2f}")
    if args.paired:
        ups = paired(args.paired, grid, args.iterations, args.duration, args.config)
        print(f"paired: two workers / one, median {statistics.median(ups):.2f} x "
              f"(range {min(ups):.2f}-{max(ups):.2f}, {len(ups)} pairs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
