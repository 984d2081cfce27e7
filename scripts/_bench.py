"""What the benchmarks share: the runner, a private ROS graph, load, timers, percentiles and
the machine's description line.

``scripts/bench_*.py`` import it as ``import _bench`` (a script's own folder is first on
its path, so no ``sys.path`` change is needed). What the tests share with the benchmarks
(the stand-in arms, the fuzzer, the CPU cap, the offline core's speed) is in
:mod:`ilc_ros.testing`, not here.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RUNNER = ROOT / "scripts" / "run_experiment.py"
#: The configuration of the machine's control (the offline core's speed).
PAPER = ROOT / "config" / "paper.yaml"


def run_runner(args: Sequence[str], out: Path, env: dict[str, str] | None = None,
               what: str = "", cwd: Path | None = None) -> dict[str, Any]:
    """Run ``scripts/run_experiment.py ARGS --out OUT`` (in ``cwd``, default this
    process's) and return its ``summary.json``.

    On a non-zero exit the benchmark stops (:class:`SystemExit`) with ``what`` (default:
    the command) and the end of the runner's stderr.
    """
    cmd = [sys.executable, str(RUNNER), *args, "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=env)
    if res.returncode != 0:
        raise SystemExit(f"{what or ' '.join(cmd)} failed (exit {res.returncode}):\n"
                         f"{res.stderr[-3000:]}")
    doc: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return doc


def ros_env(domain: int | None = None) -> dict[str, str]:
    """This process's environment for a ROS child: discovery on this host only, and
    ``ROS_DOMAIN_ID`` ``domain`` when given."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    if domain is not None:
        env["ROS_DOMAIN_ID"] = str(domain)
    return env


@dataclass(frozen=True)
class Graph:
    """A private ROS graph: its domain and the environment its processes run in."""

    domain: int
    env: dict[str, str]


@contextlib.contextmanager
def private_graph() -> Iterator[Graph]:
    """A ``ROS_DOMAIN_ID`` no other ilc_ros run here holds, locked while the block runs,
    with :func:`ros_env`; afterwards the Fast DDS files its processes left in /dev/shm are
    removed (a killed process leaves them)."""
    from ilc_ros.runner.domain import cleanup_shm, private_domain

    started = time.time()
    try:
        with private_domain(None) as domain:
            yield Graph(domain, ros_env(domain))
    finally:
        cleanup_shm(started)


class Load:
    """Load beside a measurement: ``hogs`` CPU-bound processes at normal priority (one per
    core loads every core) and, with ``fuzz_rate`` > 0 and a graph's ``env``, one
    :mod:`ilc_ros.testing.fuzzer` per hardware topic sending that many malformed
    messages/s. A context manager; :meth:`stop` ends them all."""

    def __init__(self, hogs: int = 0, fuzz_rate: float = 0.0,
                 env: dict[str, str] | None = None) -> None:
        self.procs: list[subprocess.Popen[bytes]] = []
        for _ in range(hogs):
            self.procs.append(subprocess.Popen([sys.executable, "-c", "while True: pass"]))
        if fuzz_rate > 0 and env is not None:
            for topic in ("states", "commands"):
                self.procs.append(subprocess.Popen(
                    [sys.executable, "-m", "ilc_ros.testing.fuzzer", "--topics", topic,
                     "--count", "100000000", "--rate", str(fuzz_rate), "--seconds", "100000",
                     "--report", os.devnull], env=env,
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))

    def stop(self) -> None:
        """End every process of the load (SIGKILL) and reap it."""
        for p in self.procs:
            p.kill()
            p.wait()
        self.procs = []

    def __enter__(self) -> Load:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()


class Clocks:
    """Wall and CPU time of one stretch of code, read together: ``with Clocks() as c:``,
    then ``c.wall`` and ``c.cpu`` [s].

    The CPU time (this thread's) leaves out the time the scheduler gave other processes,
    so on a shared machine its ratios are the steadier figure; on an idle one both agree.
    """

    wall: float
    cpu: float

    def __enter__(self) -> Clocks:
        self.wall, self.cpu = time.perf_counter(), time.thread_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall = time.perf_counter() - self.wall
        self.cpu = time.thread_time() - self.cpu


def percentiles(x: Any, qs: Sequence[float] = (50, 99),
                empty: float = float("nan")) -> list[float]:
    """The ``qs`` percentiles of the values ``x``; ``empty`` for each when there are none."""
    a = np.asarray(x, dtype=np.float64).ravel()
    if a.size == 0:
        return [empty] * len(qs)
    return [float(v) for v in np.percentile(a, list(qs))]


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), or what the platform says."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "Model", "Hardware") and value.strip():
                return " ".join(value.split())
    return platform.processor() or platform.machine() or "unknown CPU"


def machine_line() -> str:
    """``machine: CPU, N cores, python X.Y.Z, offline core N steps/s``: the machine a
    benchmark's figures are from, with the control docs/benchmarks.md reads them against
    (:func:`ilc_ros.testing.machine.offline_steps_per_second`, CPU time, the paper's
    configuration)."""
    from ilc_ros.testing.machine import offline_steps_per_second

    rate = offline_steps_per_second(PAPER)
    return (f"machine: {cpu_model()}, {os.cpu_count()} cores, python "
            f"{platform.python_version()}, offline core {rate:,.0f} steps/s")
