#!/usr/bin/env python3
"""CPU of the running processes over a window: which part of a run costs what.

Usage: ``scripts/bench_proc_cpu.py [SECONDS] [--match TEXT]`` prints, for every process
whose command line contains TEXT (default ``python``), the cores it used on average over
SECONDS (default 15): utime + stime from ``/proc/PID/stat`` at both ends. Start it while a
run is in its trials, e.g. a hardware run against ``ilc_ros.testing.standin_hardware``.
"""

from __future__ import annotations

import argparse
import time

from ilc_ros.testing.cpucap import cpu_seconds, processes_mentioning


def snapshot(match: str) -> dict[int, tuple[str, float]]:
    """``{pid: (command line, utime + stime [s])}`` of the matching processes (this one
    aside)."""
    out: dict[int, tuple[str, float]] = {}
    for pid, cmd in processes_mentioning(match):
        try:
            out[pid] = (cmd.strip(), cpu_seconds(pid))
        except (OSError, IndexError, ValueError):
            continue  # gone meanwhile
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seconds", nargs="?", type=float, default=15.0)
    ap.add_argument("--match", default="python", help="part of the command line")
    a = ap.parse_args()
    if a.seconds <= 0:
        ap.error(f"SECONDS must be > 0, not {a.seconds:g}")
    before, t0 = snapshot(a.match), time.monotonic()
    time.sleep(a.seconds)
    after, dt = snapshot(a.match), time.monotonic() - t0
    rows = sorted(((after[p][1] - before[p][1]) / dt, after[p][0])
                  for p in after if p in before)
    print(f"cores used over {dt:.1f} s (utime + stime), busiest first:")
    for cores, cmd in reversed(rows):
        if cores > 0:
            print(f"{cores:6.3f}  {cmd[:140]}")


if __name__ == "__main__":
    main()
