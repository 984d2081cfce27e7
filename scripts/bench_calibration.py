#!/usr/bin/env python3
"""What hardware mode's host calibration measures under CPU caps, and what it decides.

Usage: ``scripts/bench_calibration.py [--caps 1,0.6,0.45,0.35] [--repeat 3] [--config C]``
runs the calibration alone (no arm: it only needs its private simulated one) in a cgroup
capped at each share of one core (``ilc_ros.testing.cpucap``; root and cgroup v1 or v2),
``--repeat`` times, and prints one row per run: the cap, the verdict and its figures.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import _bench
from _bench import ROOT

CHILD = """
import json, sys
from pathlib import Path
from ilc_ros.runner.calibrate import HostTooSlowError, calibrate
from ilc_ros.runner.cli import _settle, parse_args
cfg, opts = _settle(parse_args(["--mode", "hardware", "--config", sys.argv[1], "--out",
                                 sys.argv[2], "--force", *sys.argv[3:]]))
try:
    fig, why = calibrate(cfg, opts), None
except HostTooSlowError as exc:
    fig, why = exc.figures, str(exc)
print("RESULT " + json.dumps({"figures": fig, "refused": why}), flush=True)
"""


def main() -> None:
    from ilc_ros.testing.cpucap import cpu_cap

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--caps", default="1,0.6,0.45,0.35")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--config", default=str(ROOT / "config" / "hardware.yaml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a configuration override, as the runner takes it")
    a = ap.parse_args()
    print(_bench.machine_line(), flush=True)
    print(f"{'cap':>5} {'verdict':>8} {'cpu':>6} {'p50':>7} {'p99':>7} {'bound':>6} "
          f"{'on time':>8} {'answered':>8} {'throttled':>9}")
    for cap in (float(c) for c in a.caps.split(",")):
        for _ in range(a.repeat):
            with cpu_cap(cap) as cg:
                out = subprocess.run(
                    [sys.executable, "-c", CHILD, a.config, "/tmp/ilc_bench_calibration",
                     *(x for kv in a.set for x in ("--set", kv))],
                    capture_output=True, text=True, preexec_fn=cg.enter, timeout=600)
            line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
            if not line:
                print(f"{cap:5.2f} no result (exit {out.returncode}): {out.stderr[-300:]}")
                continue
            doc = json.loads(line[-1][7:])
            f = doc["figures"]
            print(f"{cap:5.2f} {'refused' if doc['refused'] else 'accepted':>8} "
                  f"{f.get('cpu_fraction') or -1:6.3f} {f.get('latency_p50_ms') or -1:7.2f} "
                  f"{f.get('latency_p99_ms') or -1:7.2f} {f.get('bound_ms') or -1:6.2f} "
                  f"{f.get('on_time_fraction') or 0:8.4f} {f.get('answered_fraction') or 0:8.4f} "
                  f"{f.get('throttled_fraction') or 0:9.4f}",
                  flush=True)


if __name__ == "__main__":
    main()
