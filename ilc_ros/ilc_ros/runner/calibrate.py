"""The host check before a hardware run moves the arm: can this machine close the loop?

The PD and the hold are feedback loops closed through this host, stable only while the
state-to-command latency stays inside the budget the design check computes at the arm's
rate (:func:`ilc_ros.core.laws.design.latency_budget`). Before homing, a short real-time trial
of the same configuration, layout and scheduling runs against a simulated arm, on a
private ROS domain the arm cannot hear, and its latency is measured the way the plant
measures it (publish to command). A host that cannot hold the rate with margin is refused
in one line that names the figure and what would fit.

Why the trial runs at :data:`OVERLOAD` times the arm's rate. At the arm's own rate a host
with no margin left looks healthy: under a CPU quota the graph batches its wake-ups, so
its CPU time understates its need, and a 3 s trial rarely meets a burst. Measured on the
2-core VM (``scripts/bench_calibration.py``, docs/benchmarks.md): at 200 Hz a graph
capped at 35 % of a core was on time in 97.8-100 % of samples and throttled in 3-37 % of
its quota periods, overlapping a 45 % cap; at 300 Hz it was throttled in 65-97 % of them,
against 0-14 % at a 60 % cap. Holding 1.5 times the rate is the margin itself.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any

from ilc_ros.core.config import Config
from ilc_ros.core.errors import IlcError
from ilc_ros.core.laws.design import latency_budget
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.host.realtime import cpu_share
from ilc_ros.runner.options import Options

__all__ = ["HostTooSlowError", "calibrate", "cpu_share", "verdict"]

#: The calibration trial runs at this multiple of ``trial.rate``: a host that holds it has
#: that much margin at the arm's rate.
OVERLOAD = 1.5
#: Fewer samples on time than this in the calibration trial refuses the host.
MIN_ON_TIME = 0.99
#: A larger share of the CPU quota's periods run out of quota refuses the host.
MAX_THROTTLED = 0.25
#: A hardware run's processes cost this much more CPU than the calibration's (the arm's
#: samples cross DDS from another process, the recorder and the standing-by safe stop;
#: measured on the 2-core VM: 0.30-0.37 of a core in trials against 0.25-0.31 in the
#: calibration trial at the same rate).
HARDWARE_COST = 1.25
#: The graph may use at most this share of the CPU it can have: the rest is the margin
#: for the bursts between phases (a homing plan, a learning update).
MAX_LOAD = 0.75


class HostTooSlowError(IlcError):
    """The calibration measured a host that cannot close the arm's loop in time.

    ``figures`` holds what it measured (the keys :func:`calibrate` returns)."""

    def __init__(self, message: str, figures: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.figures = dict(figures or {})


def calibration_config(cfg: Config) -> Config:
    """``cfg`` as a short real-time trial on a simulated arm like the model (no learning),
    at :data:`OVERLOAD` times ``trial.rate``."""
    return cfg.replace(
        trial={"duration": cfg.safety.calibration, "iterations": 0, "run_up": 0.0,
               "rate": OVERLOAD * cfg.trial.rate},
        plant={"armature": list(cfg.robot.armature), "viscous": list(cfg.robot.viscous),
               "urdf": ""},
        learning={"monitor": "none"})


def hardware_demand(stats: dict[str, Any]) -> float:
    """The CPU a hardware run needs at the arm's rate [cores], from the calibration trial's
    ``cpu_fraction`` at :data:`OVERLOAD` times it (per-sample cost has a fixed part, so
    dividing by OVERLOAD overstates it a little: the safe side)."""
    return HARDWARE_COST * float(stats.get("cpu_fraction", 0.0)) / OVERLOAD


def verdict(stats: dict[str, Any], bound: float, rate: float, layout: str,
            share: float = 1.0) -> str | None:
    """Why the host is refused, in one line, or None when it may run the arm.

    Parameters
    ----------
    stats : dict
        The calibration trial's real-time figures at :data:`OVERLOAD` times ``rate``
        (``latency_p99_ms``, ``on_time_fraction``, ``answered_fraction``,
        ``cpu_fraction``, ``throttled_fraction``; :class:`ilc_ros.core.sim.timing.TickStats`).
    bound : float [s]
        The latency budget at ``rate``.
    rate : float [Hz]
        The arm's rate.
    layout : str
        ``composed`` or ``separate``, for the advice.
    share : float
        The CPU the graph may have [cores] (:func:`ilc_ros.host.realtime.cpu_share`).
    """
    p99 = float(stats.get("latency_p99_ms", -1.0))
    on_time = float(stats.get("on_time_fraction", 0.0))
    answered = float(stats.get("answered_fraction", 0.0))
    throttled = float(stats.get("throttled_fraction", 0.0))
    demand = hardware_demand(stats)
    more = f"lower trial.rate (now {rate:g} Hz) or give the graph more CPU"
    if demand > MAX_LOAD * share:
        return (f"this host cannot close the arm's loop at {rate:g} Hz with margin: the graph "
                f"needs {demand:.2f} of a core and may have {share:.2f} (at most "
                f"{100 * MAX_LOAD:.0f} % of it leaves room for the bursts between phases): "
                f"{more}")
    at = f"at {OVERLOAD * rate:g} Hz, {OVERLOAD:g} times the arm's rate"
    if throttled > MAX_THROTTLED:
        return (f"this host cannot close the arm's loop at {rate:g} Hz with margin: {at}, "
                f"the graph ran out of its CPU quota ({share:.2f} of a core) in "
                f"{100 * throttled:.0f} % of the quota's periods (at most "
                f"{100 * MAX_THROTTLED:.0f} %): {more}")
    if p99 >= 0 and p99 <= 1e3 * bound and on_time >= MIN_ON_TIME and answered >= MIN_ON_TIME:
        return None
    advice = "run --processes composed" if layout == "separate" else \
        f"lower trial.rate (now {rate:g} Hz), give the graph SCHED_FIFO (--rt-priority) " \
        "or close what else runs on this machine"
    figure = (f"latency p99 {p99:.2f} ms against the {1e3 * bound:.2f} ms the loop "
              "tolerates" if p99 >= 0 else "no command came back")
    return (f"this host cannot close the arm's loop at {rate:g} Hz with margin ({layout} "
            f"layout, {at}: {figure}, {100 * on_time:.1f} % of samples on time, "
            f"{100 * answered:.1f} % answered): {advice}")


def calibrate(cfg: Config, opts: Options) -> dict[str, Any]:
    """Measure the host as the run will use it; returns the figures, or raises.

    Raises
    ------
    HostTooSlowError
        With the one-line verdict, when the host cannot close the loop in time.
    """
    from ilc_ros.runner.supervisor import run_graph

    exp = Experiment(cfg)
    budget = latency_budget(cfg, exp.model, exp.ref)
    rate = cfg.trial.rate
    layout = str(opts.processes)
    seconds = cfg.safety.calibration
    print(f"calibration: {seconds:g} s of real time at {OVERLOAD * rate:g} Hz ({OVERLOAD:g} "
          f"times the arm's {rate:g} Hz) on a simulated arm ({layout} layout, private ROS "
          "domain) before the arm moves", flush=True)
    with tempfile.TemporaryDirectory(prefix="ilc_calibration_") as tmp:
        out = Path(tmp)
        code = run_graph(calibration_config(cfg), out, opts.with_(
            mode="realtime", domain_id=None, quiet=True, live=None,
            resume=None, out=out))
        try:
            doc = json.loads((out / "summary.json").read_text())
            stats = dict(doc["trials"][0])
        except (OSError, ValueError, KeyError, IndexError):
            stats = {}
        if code != 0 and not stats:
            raise HostTooSlowError(f"the calibration trial failed (exit {code}): see its log "
                                   "above")
    share = cpu_share()
    why = verdict(stats, budget.bound, rate, layout, share)
    figures = {k: stats.get(k) for k in ("latency_p50_ms", "latency_p99_ms",
                                          "on_time_fraction", "answered_fraction",
                                          "skipped_samples", "cpu_fraction",
                                          "throttled_fraction")}
    figures.update(share=share, bound_ms=1e3 * budget.bound)
    if why is not None:
        raise HostTooSlowError(why, figures)
    print(f"calibration: latency p50 {stats.get('latency_p50_ms', -1):.2f} / p99 "
          f"{stats.get('latency_p99_ms', -1):.2f} ms against {1e3 * budget.bound:.2f} ms, "
          f"{100 * float(stats.get('on_time_fraction', 0)):.1f} % on time, "
          f"{100 * float(stats.get('throttled_fraction', 0)):.0f} % of quota periods "
          f"throttled; at the arm's rate the graph needs about "
          f"{hardware_demand(stats):.2f} of the "
          f"{share:.2f} core(s) it may have: the host may run the arm", flush=True)
    return figures
