#!/usr/bin/env python3
"""Hardware mode against the stand-in arms: the worst joint's RMSE per trial, and the cut.

Each run starts ``python -m ilc_ros.testing.standin_hardware --variant V`` (a wall-clock
arm with its own masses, friction, payload, gearbox armature and quantised sensors, at its
own start pose, no reset service) and the runner in hardware mode beside it, composed, in a private
ROS domain, then prints the arm's figures: worst joint's RMSE per trial [mrad] (``r``:
rolled back by the monitor, ``a``: aborted), the cut from trial 0 to the last, and how
many trials were announced again. With ``--identify`` trial 0 is run alone first, the
arm is identified from its bag (``scripts/identify.py``), and the trials run with the
identified model. The controls are the offline emulations of the same
arms (``docs/benchmarks.md``); the machine's load is printed before and after.

Usage: ``.venv/bin/python scripts/bench_standin.py [--variant project unseen]
[--iterations 5] [--arm-rate 200] [--config config/hardware.yaml] [--set KEY=VALUE ...]
[--identify]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import _bench
from _bench import ROOT

STANDIN = [sys.executable, "-m", "ilc_ros.testing.standin_hardware"]
MARK = {"rolled_back": "r", "aborted": "a"}


def run(variant: str, a: argparse.Namespace, out: Path, config: str,
        iterations: int) -> dict[str, object]:
    """One run of ``config`` against the stand-in ``variant``; its figures."""
    with _bench.private_graph() as graph:
        arm = subprocess.Popen([*STANDIN, "--rate", str(a.arm_rate), "--seconds", "3600",
                                "--variant", variant], env=graph.env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        sets = [x for kv in a.set for x in ("--set", kv)]
        try:
            doc = _bench.run_runner(
                ["--mode", "hardware", "--config", config, "--processes", "composed",
                 "--domain-id", str(graph.domain), "--iterations", str(iterations),
                 "--no-report", *sets], out, env=graph.env,
                what=f"bench_standin: the {variant} run")
        finally:
            arm.terminate()
            arm.wait(timeout=30)
    trials = doc["trials"]
    worst = [1e3 * max(t["rmse"]) for t in trials]
    log = (out / "logs" / "composed.log").read_text()
    return {"variant": variant, "worst_mrad": [round(w, 3) for w in worst],
            "status": [t["status"] for t in trials], "cut": round(worst[0] / worst[-1], 1),
            "announced_again": log.count("announced again")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", nargs="+", default=["project", "unseen"],
                    choices=["project", "unseen"])
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--arm-rate", type=float, default=200.0, help="the arm's rate [Hz]")
    ap.add_argument("--config", default=str(ROOT / "config" / "hardware.yaml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", type=Path, default=None, help="keep the runs here")
    ap.add_argument("--identify", action="store_true",
                    help="identify the arm from a first trial 0, then learn with that model")
    a = ap.parse_args()
    if a.iterations < 1 or not a.arm_rate > 0:
        ap.error("--iterations must be >= 1 and --arm-rate > 0")
    base = a.out or Path(tempfile.mkdtemp(prefix="bench_standin_"))
    print(_bench.machine_line(), flush=True)
    for variant in a.variant:
        config = a.config
        if a.identify:
            from ilc_ros.runner.identify import main as identify

            first = base / f"{variant}-identify"
            print(f"{variant:8s} trial 0 for the identification: "
                  f"{run(variant, a, first, config, 0)['worst_mrad']} mrad", flush=True)
            if identify([str(first)]) != 0:
                sys.exit(f"bench_standin: identifying the {variant} arm failed")
            config = str(first / "identified" / "config.yaml")
        load0 = os.getloadavg()[0]
        fig = run(variant, a, base / variant, config, a.iterations)
        cells = " ".join(f"{w:.2f}{MARK.get(s, '')}"
                         for w, s in zip(fig["worst_mrad"], fig["status"], strict=True))
        print(f"{variant:8s} worst joint [mrad] per trial: {cells}  cut {fig['cut']}x  "
              f"announced again {fig['announced_again']}  load {load0:.1f} -> "
              f"{os.getloadavg()[0]:.1f}", flush=True)
        print(json.dumps(fig), flush=True)


if __name__ == "__main__":
    main()
