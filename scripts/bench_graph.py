#!/usr/bin/env python3
"""Benchmark of the node graph: lockstep real-time factors and real-time timing figures.

Prints, from one run on this machine:

* the offline real-time factor (simulated s per wall s) of the same configuration;
* the lockstep real-time factor of the full graph, ``composed`` and ``separate``,
  with and without recording (when the recorder is installed);
* real-time mode: the share of samples whose command arrived within one period (1 ms)
  of the state that caused it, and the p99 period jitter, for both layouts;
* the size of one trial's bag;
* what this machine allows a real-time loop at all: a bare SCHED_FIFO 1 kHz loop that
  does nothing, alone for one trial's length (``--baseline``), with the same skip rule
  and jitter figure as the plant.

The real-time figures count every sample of a trial: a sample the plant skipped (its
tick came more than a period late, after a stall) is a sample without its command in
time. The jitter is that of the periods between the samples published.

Usage: ``.venv/bin/python scripts/bench_graph.py [--duration 20] [--iterations 1]
[--realtime-iterations 3] [--skip-realtime] [--skip-separate] [--repeat 3] [--live]``
(``--live``: only the cost of the Foxglove view, see ``scripts/bench_live.py``)
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNNER = ROOT / "scripts" / "run_experiment.py"


#: The real-time floors of issue #3 (composed layout; printed for both).
FLOORS = {"on_time": 0.99, "jitter_p99_ms": 0.5, "rmse_dev": 0.15}


def longest(fig: dict) -> str:
    """``, longest 150`` (samples skipped at once) from a timing report's ``longest_stalls``."""
    stalls = fig.get("longest_stalls") or []
    return f", longest {stalls[0][1]}" if stalls else ""


def run(mode: str, out: Path, config: Path, duration: float, iterations: int,
        layout: str = "composed", record: bool = False, extra: Sequence[str] = ()) -> dict:
    """One runner invocation; returns its summary.json (raises on failure)."""
    cmd = [sys.executable, str(RUNNER), "--mode", mode, "--config", str(config),
           "--duration", str(duration), "--iterations", str(iterations), "--out", str(out),
           "--processes", layout, "--quiet", "--no-report", *extra]
    if not record:
        cmd.append("--no-record")
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({res.returncode}):\n{res.stderr[-3000:]}")
    doc = json.loads((out / "summary.json").read_text())
    doc["_wall_total"] = time.perf_counter() - t0
    return doc


def rtf(doc: dict, duration: float) -> float:
    """Simulated seconds per wall second over the trials (excludes start-up)."""
    walls = [t["wall_s"] for t in doc["trials"]]
    return duration * len(walls) / sum(walls)


def bag_size(run_dir: Path) -> float:
    """Mean size of a trial's bag directory [MB]."""
    bags = sorted((run_dir / "bags").glob("trial_*"))
    if not bags:
        return float("nan")
    return sum(sum(f.stat().st_size for f in b.iterdir()) for b in bags) / len(bags) / 1e6


def recorder_installed() -> bool:
    """Whether the recording node exists in this installation."""
    return (Path(sys.executable).parent / "bag_recorder_node").exists()


def baseline(duration: float, priority: int = 20) -> dict:
    """A bare 1 kHz loop under SCHED_FIFO ``priority`` for ``duration`` [s], in this process.

    It waits for each tick as the plant's spin loop does (sleeps until 0.5 ms before it,
    then polls) and does nothing else; a tick more than a period late skips the ticks it
    missed, and :class:`~ilc_ros.core.timing.TickStats` scores it as it scores the plant,
    every tick counting as answered at once. What the machine allows any 1 kHz loop.
    """
    import os

    from ilc_ros.core.timing import TickStats
    from ilc_ros.nodes._common import POLL_GUARD

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        sched = f"SCHED_FIFO {priority}"
    except (OSError, AttributeError) as exc:
        sched = f"normal scheduling ({exc})"
    period_ns, n = 1_000_000, round(duration * 1e3)
    period, stats = period_ns * 1e-9, TickStats(period_ns, n)
    due, i = time.perf_counter() + period, -1
    while i < n - 1:
        while (rem := due - time.perf_counter()) > 0:
            if rem > POLL_GUARD:
                time.sleep(rem - POLL_GUARD)
        now = time.perf_counter()
        if i >= 0:
            stats.tick(i * period_ns)
        missed = stats.catch_up(now - due, i)
        i += missed + 1
        stats.published(i * period_ns, now)
        stats.answer(i * period_ns, now)
        due += (missed + 1) * period
    stats.tick(i * period_ns)
    return dict(stats.report(), sched=sched)


def main() -> int:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "paper.yaml")
    ap.add_argument("--duration", type=float, default=20.0, help="trial length [s]")
    ap.add_argument("--iterations", type=int, default=1, help="lockstep: trials 0..N")
    ap.add_argument("--realtime-iterations", type=int, default=3)
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--skip-separate", action="store_true")
    ap.add_argument("--repeat", type=int, default=3,
                    help="lockstep runs per layout and recording setting (medians printed)")
    ap.add_argument("--live", action="store_true",
                    help="only the cost of --live (scripts/bench_live.py): no view, no "
                         "client, one client, per layout; real time with one client")
    ap.add_argument("--baseline", action="store_true",
                    help="only the bare 1 kHz loop, one trial long (JSON on stdout)")
    a = ap.parse_args()
    if a.baseline:
        print(json.dumps(baseline(a.duration)))
        return 0
    d = a.duration
    tmp = Path(tempfile.mkdtemp(prefix="ilc_bench_"))
    print(f"bench_graph: {a.config.name}, {d:g} s trials, results under {tmp}", flush=True)

    if a.live:
        from bench_live import live_part

        live_part(run, rtf, FLOORS, tmp, a.config, d, a.iterations, a.repeat,
                  ["composed"] + ([] if a.skip_separate else ["separate"]), not a.skip_realtime)
        return 0
    off = run("offline", tmp / "offline", a.config, d, a.iterations)
    print(f"offline                       RTF {rtf(off, d):6.2f}", flush=True)
    layouts = ["composed"] + ([] if a.skip_separate else ["separate"])
    records = [False] + ([True] if recorder_installed() else [])
    lock: dict[tuple[str, bool], list[float]] = {}
    for layout in layouts:
        # With and without recording in turn, --repeat times: this machine's speed drifts
        # by 10-20 % over minutes, more than the cost being measured.
        for rep in range(a.repeat):
            for rec in records:
                out = tmp / f"lockstep-{layout}-{'rec' if rec else 'norec'}-{rep}"
                doc = run("lockstep", out, a.config, d, a.iterations, layout, rec)
                got = lock.setdefault((layout, rec), [])
                got.append(rtf(doc, d))
                size = f"  bag {bag_size(out):.1f} MB/trial" if rec else ""
                print(f"lockstep {layout:<9} {'recording' if rec else 'no record':<10} "
                      f"RTF {got[-1]:6.2f}  ({got[-1] / rtf(off, d):.2f} of offline){size}",
                      flush=True)
    for layout in layouts:
        if (layout, True) in lock:
            with_rec = statistics.median(lock[(layout, True)])
            without = statistics.median(lock[(layout, False)])
            print(f"lockstep {layout:<9} median of {a.repeat}: RTF {without:.2f} without "
                  f"recording, {with_rec:.2f} with; recording costs "
                  f"{100 * (1 - with_rec / without):.1f} % of the lockstep RTF", flush=True)
    if not a.skip_realtime:
        for _ in range(2):  # in a child: its scheduling must not leak into this process
            res = subprocess.run([sys.executable, __file__, "--baseline", "--duration", str(d)],
                                 capture_output=True, text=True, check=True)
            b = json.loads(res.stdout)
            print(f"bare 1 kHz loop ({b['sched']}, {d:g} s, by itself): on time "
                  f"{100 * b['on_time_fraction']:6.2f} % ({b['skipped_samples']} ticks skipped"
                  f" in {b['stalls']} stalls{longest(b)})  jitter p99 "
                  f"{b['jitter_p99_ms']:.3f} ms (max {b['jitter_max_ms']:.2f})", flush=True)
        lock_doc = run("lockstep", tmp / "rt-reference", a.config, d, a.realtime_iterations)
        ref = [t["rmse"] for t in lock_doc["trials"]]
        for layout in layouts:
            doc = run("realtime", tmp / f"realtime-{layout}", a.config, d,
                      a.realtime_iterations, layout)
            learned = 0  # updates so far: an aborted trial repeats the memory it played
            met = 0
            for t in doc["trials"]:
                figures = (f"realtime {layout:<9} trial {t['index']}: on time "
                           f"{100 * t['on_time_fraction']:6.2f} %  jitter p99 "
                           f"{t['jitter_p99_ms']:.3f} ms (max {t['jitter_max_ms']:.2f})  "
                           f"latency p50 {t['latency_p50_ms']:.3f} p99 "
                           f"{t['latency_p99_ms']:.3f} ms  skipped {t['skipped_samples']} "
                           f"in {t['stalls']} stalls{longest(t)}")
                if t["status"] == "aborted":
                    print(f"{figures}  ABORTED after {t.get('samples')} samples: "
                          f"{t.get('abort_reason')}", flush=True)
                    continue
                dev = max(abs(x - y) / y for x, y in zip(t["rmse"], ref[learned], strict=True))
                learned += 1
                met += (t["on_time_fraction"] >= FLOORS["on_time"]
                        and t["jitter_p99_ms"] <= FLOORS["jitter_p99_ms"]
                        and dev <= FLOORS["rmse_dev"])
                print(f"{figures}  RMSE vs lockstep trial {learned - 1} max {100 * dev:.1f} %",
                      flush=True)
            print(f"realtime {layout:<9} {met} of {len(doc['trials'])} trials meet every floor "
                  f"(on time >= {100 * FLOORS['on_time']:g} %, jitter p99 <= "
                  f"{FLOORS['jitter_p99_ms']:g} ms, RMSE within "
                  f"{100 * FLOORS['rmse_dev']:g} % of lockstep)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
