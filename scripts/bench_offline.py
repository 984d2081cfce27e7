#!/usr/bin/env python3
"""Speed of the offline loop: control steps per second against the Pinocchio floor.

Prints

* the offline loop's rate: :meth:`Experiment.run_trial` over ``--trials`` trials of
  ``--duration`` s of the configuration (default config/paper.yaml);
* the floor: a bare loop calling only ``pinocchio.aba`` ``substeps`` times per control
  step on the same (plant) model, i.e. the least any loop with this integrator can do;
* their ratio, and the projected wall time of the paper run (11 trials of 20 s at
  1 kHz = 220,000 steps);
* the model law's update time for a trial of ``--duration`` s at 1 kHz, and its
  preparation at start-up (linearisation along q_d), beside one trial of the loop;
* with ``--full``, the measured wall time of the whole 11-trial ``run_offline``;
* with ``--profile``, the top functions of a cProfile of one trial.

Run from the repository root: ``.venv/bin/python scripts/bench_offline.py [--full]``
(with ``PYTHONPATH=ilc_ros`` to measure the source tree rather than the installed copy).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from ilc_ros.core.config import load_config
from ilc_ros.core.experiment import Experiment
from ilc_ros.offline import run_offline

REPO = Path(__file__).resolve().parents[1]
PAPER_STEPS = 11 * 20 * 1000  # trials 0..10, 20 s at 1 kHz


def bench_offline_loop(exp: Experiment, trials: int) -> tuple[float, float]:
    """Steps per second of ``run_trial`` over ``trials`` trials, and the seconds taken."""
    plant, pd = exp.make_plant(), exp.make_pd()
    memory = exp.zero_memory()
    t0 = time.perf_counter()
    for k in range(trials):
        exp.run_trial(memory, k, plant, pd)
    dt = time.perf_counter() - t0
    return trials * exp.n_samples / dt, dt


def bench_aba_floor(exp: Experiment, steps: int) -> float:
    """Steps per second of a loop that only calls ``pinocchio.aba`` ``substeps`` times."""
    plant = exp.make_plant()
    model, data = plant.model.model, plant.model.data
    substeps = plant.substeps
    q = np.ascontiguousarray(exp.ref.q[0], dtype=np.float64)
    v = np.ascontiguousarray(exp.ref.qd[0], dtype=np.float64)
    tau = np.ascontiguousarray(exp.tau_id[0], dtype=np.float64)
    aba = pin.aba
    t0 = time.perf_counter()
    for _ in range(steps):
        for _ in range(substeps):
            aba(model, data, q, v, tau)
    return steps / (time.perf_counter() - t0)


def bench_model_update(duration: float) -> tuple[float, float, float]:
    """The model law's update for a ``duration`` s trial of config/model.yaml at 1 kHz.

    Returns the law's preparation (linearisation along q_d and the design check's Q, once
    per trial length, at start-up), an update, and one trial of ``run_trial`` as the
    control [s].
    """
    cfg = load_config(REPO / "config" / "model.yaml")
    cfg["trial"]["duration"] = duration
    exp = Experiment(cfg)
    plant, pd = exp.make_plant(), exp.make_pd()
    t = time.perf_counter()
    law = exp.make_law()
    prep = time.perf_counter() - t
    t0 = time.perf_counter()
    data = exp.run_trial(exp.zero_memory(), 0, plant, pd)
    t1 = time.perf_counter()
    law.update(data.tau_ilc, data.tau_fb)
    return prep, time.perf_counter() - t1, t1 - t0


def profile_trial(exp: Experiment, top: int) -> str:
    plant, pd = exp.make_plant(), exp.make_pd()
    prof = cProfile.Profile()
    prof.enable()
    exp.run_trial(exp.zero_memory(), 0, plant, pd)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(top)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=REPO / "config" / "paper.yaml")
    ap.add_argument("--trials", type=int, default=2, help="trials timed (default 2)")
    ap.add_argument("--duration", type=float, default=20.0, help="trial length [s]")
    ap.add_argument("--full", action="store_true", help="also time the 11-trial run_offline")
    ap.add_argument("--profile", action="store_true", help="cProfile one trial")
    ap.add_argument("--top", type=int, default=25, help="profile lines to print")
    args = ap.parse_args(argv)

    cfg = load_config(args.config)
    exp = Experiment(cfg, args.duration)
    substeps = cfg["plant"]["substeps"]
    print(f"config {args.config} | {cfg['plant']['integrator']} with {substeps} substeps | "
          f"{exp.n_samples} steps per trial at {exp.rate:g} Hz | python {sys.version.split()[0]}"
          f" | pinocchio {pin.__version__}")

    rate, secs = bench_offline_loop(exp, args.trials)
    floor = bench_aba_floor(exp, max(2000, exp.n_samples))
    print(f"offline loop (Experiment.run_trial): {rate:12,.0f} steps/s  "
          f"({args.trials} x {args.duration:g} s trials in {secs:.2f} s; "
          f"{1e6 / rate:.1f} us/step)")
    print(f"floor ({substeps} x pinocchio.aba/step): {floor:10,.0f} steps/s  "
          f"({1e6 / floor:.1f} us/step)")
    print(f"ratio offline / floor:               {rate / floor:12.3f}  "
          f"(overhead {1e6 / rate - 1e6 / floor:.1f} us/step)")
    print(f"projected paper run ({PAPER_STEPS:,} steps): {PAPER_STEPS / rate:8.1f} s wall")

    prep, update, trial = bench_model_update(args.duration)
    print(f"model law ({args.duration:g} s at 1 kHz): preparation {prep:.2f} s at start-up "
          f"(linearisation + design Q), update {update:.2f} s; one trial {trial:.2f} s "
          f"(ratio update / trial {update / trial:.3f})")

    if args.full:
        t0 = time.perf_counter()
        res = run_offline(cfg)
        wall = time.perf_counter() - t0
        print(f"measured run_offline, trials 0..{len(res.rmse) - 1} of "
              f"{cfg['trial']['duration']:g} s: {wall:8.1f} s wall")
        print("  trial 10 rmse [rad]: " + " ".join(f"{x:.6f}" for x in res.rmse[-1]))

    if args.profile:
        print()
        print(profile_trial(exp, args.top))
    return 0


if __name__ == "__main__":
    sys.exit(main())
