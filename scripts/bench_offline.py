#!/usr/bin/env python3
"""Speed of the offline loop: control steps per second against the Pinocchio floor.

Prints

* the offline loop's rate: :meth:`Experiment.run_trial` over ``--trials`` trials of
  ``--duration`` s of the configuration (default config/paper.yaml);
* the floor: a bare Python loop of ``substeps`` ``pinocchio.aba`` calls per control step
  with semi-implicit Euler (``v += h a; q += h v``) on the same (plant) model, i.e. the
  least any Python loop with this integrator can do, and the ratio of the two (the figure
  to keep >= 0.3); also the ratio to the ``aba`` calls alone, with no integration;
* the projected wall time of the paper run (11 trials of 20 s at 1 kHz = 220,000 steps);
* sweep points per second on one core: ``run_offline`` of a point of ``--point-iterations``
  and ``--point-duration`` (what one Dask worker of ``scripts/sweep.py`` does per row);
* the model law's update time for a trial of ``--duration`` s at 1 kHz, and its
  preparation at start-up (linearisation along q_d), beside one trial of the loop;
* with ``--full``, the measured wall time of the whole 11-trial ``run_offline``;
* with ``--profile``, the top functions of a cProfile of one trial;
* with ``--ensemble B``, ``pinocchio.abaInParallel`` over a ``ModelPool`` on a batch of B
  states (1 and 2 threads) against B single ``pinocchio.aba`` calls, interleaved.

Run from the repository root: ``.venv/bin/python scripts/bench_offline.py [--full]``
(with ``PYTHONPATH=ilc_ros`` to measure the source tree rather than the installed copy).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
from pathlib import Path
from typing import Any

import _bench
import numpy as np
import pinocchio as pin
from _bench import ROOT, Clocks
from ilc_ros.core.config.schema import load_config
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.runner.offline import run_offline

PAPER_STEPS = 11 * 20 * 1000  # trials 0..10, 20 s at 1 kHz


def bench_offline_loop(exp: Experiment, trials: int) -> tuple[float, float]:
    """Steps per second of ``run_trial`` over ``trials`` trials: (by wall, by CPU time)."""
    plant, pd = exp.make_plant(), exp.make_pd()
    memory = exp.zero_memory()
    with Clocks() as c:
        for k in range(trials):
            exp.run_trial(memory, k, plant, pd)
    steps = trials * exp.n_samples
    return steps / c.wall, steps / c.cpu


def _floor_start(exp: Experiment) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray]:
    """A plant of ``exp`` and the contiguous (q, v, tau) its floor loops start from."""
    start = (np.ascontiguousarray(x[0], dtype=np.float64)
             for x in (exp.ref.q, exp.ref.qd, exp.tau_id))
    return (exp.make_plant(), *start)


def bench_aba_floor(exp: Experiment, steps: int) -> tuple[float, float]:
    """Steps per second of a loop that only calls ``pinocchio.aba`` ``substeps`` times."""
    plant, q, v, tau = _floor_start(exp)
    model, data, substeps, aba = plant.model.model, plant.model.data, plant.substeps, pin.aba
    with Clocks() as c:
        for _ in range(steps):
            for _ in range(substeps):
                aba(model, data, q, v, tau)
    return steps / c.wall, steps / c.cpu


def bench_euler_floor(exp: Experiment, steps: int) -> tuple[float, float]:
    """Steps per second of a bare loop of ``substeps`` x (``pinocchio.aba`` + semi-implicit
    Euler): the plant's stepping with nothing else (no friction, limits, checks, logs)."""
    plant, q, v, tau = _floor_start(exp)
    model, data, substeps, aba = plant.model.model, plant.model.data, plant.substeps, pin.aba
    h = plant.h
    with Clocks() as c:
        for _ in range(steps):
            for _ in range(substeps):
                v = v + h * aba(model, data, q, v, tau)
                q = q + h * v
    return steps / c.wall, steps / c.cpu


def bench_points(cfg: dict, iterations: int, duration: float, points: int) -> float:
    """Sweep points per second on this core: ``run_offline`` of one point, ``points``
    times (the model built once, as a sweep worker's cache does)."""
    from ilc_ros.core.sim.experiment import build_model

    model = build_model(cfg)
    with Clocks() as c:
        for _ in range(points):
            run_offline(cfg, iterations, duration, model=model)
    return points / c.wall


def bench_ensemble(exp: Experiment, batch: int, rounds: int = 3) -> list[str]:
    """Per-state cost of ``abaInParallel`` on ``batch`` states against single calls."""
    plant = exp.make_plant()
    model, data = plant.model.model, plant.model.data
    q, v, tau = exp.ref.q[0].copy(), exp.ref.qd[0].copy(), exp.tau_id[0].copy()
    pool = pin.ModelPool(model, 2)
    big = [np.asfortranarray(np.tile(x[:, None], (1, batch))) for x in (q, v, tau)]
    acc = np.asfortranarray(np.zeros((model.nv, batch)))
    n = 100 * batch
    lines = []
    for r in range(rounds):
        with Clocks() as c:
            for _ in range(n):
                pin.aba(model, data, q, v, tau)
        single = c.wall / n
        per = []
        for threads in (1, 2):
            with Clocks() as c:
                for _ in range(n // batch):
                    pin.abaInParallel(threads, pool, *big, acc)
            per.append(c.wall / n)
        lines.append(f"round {r + 1}: single aba {single * 1e6:.2f} us/state; abaInParallel "
                     f"of {batch}: 1 thread {per[0] * 1e6:.2f} us ({single / per[0]:.2f} x), "
                     f"2 threads {per[1] * 1e6:.2f} us ({single / per[1]:.2f} x)")
    return lines


def bench_model_update(duration: float) -> tuple[float, float, float]:
    """The model law's update for a ``duration`` s trial of config/model.yaml at 1 kHz.

    Returns the law's preparation (linearisation along q_d and the design check's Q, once
    per trial length, at start-up), an update, and one trial of ``run_trial`` as the
    control [s].
    """
    cfg = load_config(ROOT / "config" / "model.yaml", [f"trial.duration={duration}"])
    exp = Experiment(cfg)
    plant, pd = exp.make_plant(), exp.make_pd()
    with Clocks() as prep:
        law = exp.make_law()
    with Clocks() as trial:
        data = exp.run_trial(exp.zero_memory(), 0, plant, pd)
    with Clocks() as update:
        law.update(data.tau_ilc, data.tau_fb)
    return prep.wall, update.wall, trial.wall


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
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "paper.yaml")
    ap.add_argument("--trials", type=int, default=3,
                    help="trials timed, each beside its floors (default 3)")
    ap.add_argument("--duration", type=float, default=20.0, help="trial length [s]")
    ap.add_argument("--full", action="store_true", help="also time the 11-trial run_offline")
    ap.add_argument("--profile", action="store_true", help="cProfile one trial")
    ap.add_argument("--ensemble", type=int, default=0, metavar="B",
                    help="also time abaInParallel on B states against single aba calls")
    ap.add_argument("--top", type=int, default=25, help="profile lines to print")
    ap.add_argument("--point-iterations", type=int, default=2,
                    help="sweep point: trials 0..N (default 2)")
    ap.add_argument("--point-duration", type=float, default=2.0,
                    help="sweep point: trial length [s] (default 2)")
    ap.add_argument("--points", type=int, default=3, help="sweep points timed (default 3)")
    args = ap.parse_args(argv)

    cfg = load_config(args.config)
    exp = Experiment(cfg, args.duration)
    substeps = cfg.plant.substeps
    print(_bench.machine_line())
    print(f"config {args.config} | {cfg.plant.integrator} with {substeps} substeps | "
          f"{exp.n_samples} steps per trial at {exp.rate:g} Hz | python {sys.version.split()[0]}"
          f" | pinocchio {pin.__version__}")

    # The loop and its floors interleaved trial by trial, each ratio taken between
    # neighbours, so that a neighbour's load (this machine is shared) hits both alike.
    steps = max(2000, exp.n_samples)
    rates, floors, abas, ratios, cpu_ratios = [], [], [], [], []
    for _ in range(args.trials):
        rate, rate_cpu = bench_offline_loop(exp, 1)
        floor, floor_cpu = bench_euler_floor(exp, steps)
        aba_only, _ = bench_aba_floor(exp, steps)
        rates.append(rate)
        floors.append(floor)
        abas.append(aba_only)
        ratios.append(rate / floor)
        cpu_ratios.append(rate_cpu / floor_cpu)
    rate, floor, aba_only = (float(np.median(x)) for x in (rates, floors, abas))
    print(f"offline loop (Experiment.run_trial): {rate:12,.0f} steps/s  "
          f"(median of {args.trials} trials of {args.duration:g} s; {1e6 / rate:.1f} us/step)")
    print(f"floor ({substeps} x pinocchio.aba + semi-implicit Euler/step): {floor:10,.0f} "
          f"steps/s  ({1e6 / floor:.1f} us/step)")
    print(f"  ({substeps} x pinocchio.aba alone/step: {aba_only:10,.0f} steps/s, "
          f"{1e6 / aba_only:.1f} us/step)")
    print(f"ratio offline / floor:               {float(np.median(ratios)):12.3f}  "
          f"(median of trial-by-trial ratios {' '.join(f'{r:.3f}' for r in ratios)}; "
          f"to aba alone {rate / aba_only:.3f})")
    print(f"ratio offline / floor by CPU time:   {float(np.median(cpu_ratios)):12.3f}  "
          f"(trials {' '.join(f'{r:.3f}' for r in cpu_ratios)}; the time the scheduler "
          f"gave other processes left out)")
    print(f"projected paper run ({PAPER_STEPS:,} steps): {PAPER_STEPS / rate:8.1f} s wall")
    pps = bench_points(cfg, args.point_iterations, args.point_duration, args.points)
    print(f"sweep points per second, one core (trials 0..{args.point_iterations} of "
          f"{args.point_duration:g} s): {pps:8.2f}")

    prep, update, trial = bench_model_update(args.duration)
    print(f"model law ({args.duration:g} s at 1 kHz): preparation {prep:.2f} s at start-up "
          f"(linearisation + design Q), update {update:.2f} s; one trial {trial:.2f} s "
          f"(ratio update / trial {update / trial:.3f})")

    if args.full:
        with Clocks() as c:
            res = run_offline(cfg)
        print(f"measured run_offline, trials 0..{len(res.rmse) - 1} of "
              f"{cfg.trial.duration:g} s: {c.wall:8.1f} s wall")
        print("  trial 10 rmse [rad]: " + " ".join(f"{x:.6f}" for x in res.rmse[-1]))

    if args.ensemble:
        print("\n".join(bench_ensemble(exp, args.ensemble)))

    if args.profile:
        print()
        print(profile_trial(exp, args.top))
    return 0


if __name__ == "__main__":
    sys.exit(main())
