"""The host check before a hardware run moves the arm: can this machine close the loop?

The PD and the hold are feedback loops closed through this host, stable only while the
state-to-command latency stays inside the budget the design check computes at the arm's
rate (:func:`ilc_ros.core.design.latency_budget`). Before homing, a short real-time trial
of the same configuration, layout and scheduling runs against a simulated arm at the
arm's rate, on a private ROS domain the arm cannot hear, and its latency is measured the
way the plant measures it (publish to command). A host that cannot hold the rate with
margin is refused in one line that names the figure and what would fit.
"""

from __future__ import annotations

import copy
import json
import tempfile
from pathlib import Path
from typing import Any

from ilc_ros.core.config import validate_config
from ilc_ros.core.design import latency_budget
from ilc_ros.core.errors import IlcError
from ilc_ros.core.experiment import Experiment
from ilc_ros.runner.options import Options

__all__ = ["HostTooSlowError", "calibrate", "cpu_share", "verdict"]

#: Fewer samples on time than this in the calibration trial refuses the host.
MIN_ON_TIME = 0.99
#: A hardware run's composed process costs this much more CPU than the calibration's (the
#: arm's samples cross DDS to every node; measured on the 2-core VM: 0.36 of a core during
#: homing and trials against 0.29 in the calibration trial).
HARDWARE_COST = 1.25
#: The graph may use at most this share of the CPU it can have: the rest is the margin
#: for the bursts between phases (a homing plan, a learning update).
MAX_LOAD = 0.75


def cpu_share(cgroup_file: Path = Path("/proc/self/cgroup"),
              root: Path = Path("/sys/fs/cgroup")) -> float:
    """The CPU this process may have, in cores: its cgroup's quota (v1 ``cfs_quota_us``
    or v2 ``cpu.max``, the tightest up the hierarchy), else 1 (the composed graph runs on
    one thread)."""
    share = 1.0
    try:
        lines = cgroup_file.read_text().splitlines()
    except OSError:
        return share
    for line in lines:
        _, controllers, path = line.split(":", 2)
        names = controllers.split(",")
        if controllers and "cpu" not in names:
            continue
        bases = [root / d for d in ("cpu", "cpu,cpuacct", "cpuacct,cpu")] if controllers \
            else [root]
        for base in bases:
            here = base / path.lstrip("/")
            while here != base.parent and base in [here, *here.parents]:
                share = min(share, _quota(here))
                here = here.parent
    return share


def _quota(d: Path) -> float:
    try:
        if (d / "cpu.max").exists():
            quota, period = (d / "cpu.max").read_text().split()
            return float("inf") if quota == "max" else float(quota) / float(period)
        quota_us = float((d / "cpu.cfs_quota_us").read_text())
        period_us = float((d / "cpu.cfs_period_us").read_text())
    except (OSError, ValueError):
        return float("inf")
    return float("inf") if quota_us <= 0 else quota_us / period_us


class HostTooSlowError(IlcError):
    """The calibration measured a host that cannot close the arm's loop in time."""


def calibration_config(cfg: dict[str, Any]) -> dict[str, Any]:
    """``cfg`` as a short real-time trial on a simulated arm like the model (no learning)."""
    cal = copy.deepcopy(cfg)
    cal["trial"].update(duration=float(cfg["safety"]["calibration"]), iterations=0,
                        run_up=0.0)
    cal["plant"] = {**cal.get("plant", {}), "armature": list(cfg["robot"]["armature"]),
                    "viscous": list(cfg["robot"]["viscous"]), "urdf": ""}
    cal["learning"].update(monitor="none")
    return validate_config(cal, Path(cfg.get("config_dir", ".")))


def verdict(stats: dict[str, Any], bound: float, rate: float, layout: str,
            share: float = 1.0) -> str | None:
    """Why the host is refused, in one line, or None when it may run the arm.

    Parameters
    ----------
    stats : dict
        The calibration trial's real-time figures (``latency_p99_ms``,
        ``on_time_fraction``, ``skipped_samples``; :class:`ilc_ros.core.timing.TickStats`).
    bound : float [s]
        The latency budget.
    rate : float [Hz]
    layout : str
        ``composed`` or ``separate``, for the advice.
    share : float
        The CPU the graph may have [cores] (:func:`cpu_share`).
    """
    p99 = float(stats.get("latency_p99_ms", -1.0))
    on_time = float(stats.get("on_time_fraction", 0.0))
    answered = float(stats.get("answered_fraction", 1.0))
    demand = HARDWARE_COST * float(stats.get("cpu_fraction", 0.0))
    if demand > MAX_LOAD * share:
        return (f"this host cannot close the arm's loop at {rate:g} Hz with margin: the graph "
                f"needs {demand:.2f} of a core and may have {share:.2f} (at most "
                f"{100 * MAX_LOAD:.0f} % of it leaves room for the bursts between phases): "
                f"lower trial.rate (now {rate:g} Hz) or give the graph more CPU")
    if p99 >= 0 and p99 <= 1e3 * bound and on_time >= MIN_ON_TIME and answered >= MIN_ON_TIME:
        return None
    advice = "run --processes composed" if layout == "separate" else \
        f"lower trial.rate (now {rate:g} Hz), give the graph SCHED_FIFO (--rt-priority) " \
        "or close what else runs on this machine"
    figure = (f"latency p99 {p99:.2f} ms against the {1e3 * bound:.2f} ms the loop "
              "tolerates" if p99 >= 0 else "no command came back")
    return (f"this host cannot close the arm's loop at {rate:g} Hz with margin ({layout} "
            f"layout: {figure}, {100 * on_time:.1f} % of samples on time, "
            f"{100 * answered:.1f} % answered): {advice}")


def calibrate(cfg: dict[str, Any], opts: Options) -> dict[str, Any]:
    """Measure the host as the run will use it; returns the figures, or raises.

    Raises
    ------
    HostTooSlowError
        With the one-line verdict, when the host cannot close the loop in time.
    """
    from ilc_ros.runner.supervisor import run_graph

    exp = Experiment(cfg)
    budget = latency_budget(cfg, exp.model, exp.ref)
    rate = float(cfg["trial"]["rate"])
    layout = str(opts.processes)
    seconds = float(cfg["safety"]["calibration"])
    print(f"calibration: {seconds:g} s of real time at {rate:g} Hz on a simulated arm "
          f"({layout} layout, private ROS domain) before the arm moves", flush=True)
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
                                          "on_time_fraction", "skipped_samples",
                                          "cpu_fraction")}
    if why is not None:
        raise HostTooSlowError(why)
    print(f"calibration: latency p50 {stats.get('latency_p50_ms', -1):.2f} / p99 "
          f"{stats.get('latency_p99_ms', -1):.2f} ms against {1e3 * budget.bound:.2f} ms, "
          f"{100 * float(stats.get('on_time_fraction', 0)):.1f} % on time, "
          f"{HARDWARE_COST * float(stats.get('cpu_fraction', 0)):.2f} of the {share:.2f} "
          "core(s) it may have: the host may run the arm", flush=True)
    return figures
