"""Shared fixtures: every test that starts ROS processes gets its own graph.

Each graph test runs under a private ``ROS_DOMAIN_ID`` (locked, so parallel runs never
share one) with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, and afterwards asserts that
no process it started is left and removes the Fast DDS files in /dev/shm it leaked.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from ilc_ros.testing.cpucap import processes_mentioning

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
PYTHON = sys.executable
RUNNER = ROOT / "scripts" / "run_experiment.py"
#: The wall-clock tests' learning and timing floors (99.5 % on time, a 20 ms hold, the
#: stand-ins' 2 mrad without a rollback) were set where the offline core ran 24,000-27,000
#: steps/s (docs/benchmarks.md, 2026-12-15) and hold where it ran about 1.7x slower. On a
#: machine where it runs below this, those floors are left out, with the figure printed;
#: every other assertion of the test, its safety ones first, runs on any machine.
WALLCLOCK_MIN_STEPS = 10_000.0


def offline_steps_per_second() -> float:
    """The control: CPU-time rate of the offline core's paper trial (1 s at 1 kHz) here."""
    from ilc_ros.testing.machine import offline_steps_per_second as rate

    return rate(ROOT / "config" / "paper.yaml")


def fast_machine() -> bool:
    """Whether this machine is fast enough for the wall-clock floors (see above); prints
    the measured control either way, so a run's log says which assertions ran."""
    rate = offline_steps_per_second()
    fast = rate >= WALLCLOCK_MIN_STEPS
    print(f"machine: offline core {rate:,.0f} steps/s; wall-clock floors "
          f"{'asserted' if fast else 'left out'} (they need {WALLCLOCK_MIN_STEPS:,.0f})")
    return fast


@pytest.fixture
def ros_graph(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[dict[str, str]]:
    """A private ROS graph for one test: yields the environment for subprocesses."""
    from ilc_ros.runner.domain import cleanup_shm, private_domain

    started = time.time()
    with private_domain(None) as domain:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        env = dict(os.environ)
        yield env
        left = processes_mentioning(str(tmp_path))
        for pid, _ in left:
            try:
                os.kill(pid, 9)
            except ProcessLookupError:
                pass
        cleanup_shm(started)
        assert not left, f"processes outlived the test: {left}"


def run_runner(args: list[str], env: dict[str, str] | None = None,
               timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """``scripts/run_experiment.py ARGS`` in a subprocess, output captured."""
    return subprocess.run([PYTHON, str(RUNNER), *args], capture_output=True, text=True,
                          env=env, timeout=timeout, cwd=ROOT)


def run_and_kill(args: list[str], env: dict[str, str], out: Path, victim: str,
                 started: Callable[[], bool], delay: float = 0.0,
                 timeout: float = 120, stall: float = 0.0) -> subprocess.CompletedProcess[str]:
    """Run the runner with ``args``; SIGKILL every process of ``victim`` in the run.

    The kill comes once ``started()`` holds (polled for up to ``timeout`` s) and then
    ``delay`` s more. With ``stall`` > 0 the victim is stopped (SIGSTOP) for ``stall`` s
    and continued instead: a stall of the whole process, as a machine gives now and then.
    Returns the runner's result with its output captured; the test fails if the victim
    never ran.
    """
    proc = subprocess.Popen([PYTHON, str(RUNNER), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not started():
            time.sleep(0.02)
        time.sleep(delay)
        pids = [pid for pid, cmd in processes_mentioning(str(out))
                if victim in cmd and "run_experiment" not in cmd]
        assert pids, f"{victim} never ran"
        for pid in pids:
            os.kill(pid, signal.SIGSTOP if stall > 0 else signal.SIGKILL)
        if stall > 0:
            time.sleep(stall)
            for pid in pids:
                os.kill(pid, signal.SIGCONT)
        stdout, stderr = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
