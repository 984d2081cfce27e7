"""System tier: real time with the default flags beside CPU-bound processes.

A SCHED_FIFO node that never blocks is killed by RLIMIT_RTTIME (SIGXCPU) and loses 50 ms
of every second to the kernel's starvation guard while normal tasks wait. Beside one
CPU hog per core, a run with the default ``--rt-priority`` must complete, exit 0, and
say how late it was.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT, fast_machine, run_runner

pytestmark = [pytest.mark.graph, pytest.mark.slow, pytest.mark.wallclock]

PAPER = str(ROOT / "config" / "paper.yaml")


@pytest.mark.parametrize("layout", ["composed", "separate"])
def test_realtime_beside_a_hog_per_core_completes(tmp_path: Path, ros_graph: dict[str, str],
                                                  layout: str) -> None:
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(os.cpu_count() or 2)]
    out = tmp_path / "run"
    try:
        # 6 s trials: longer than RLIMIT_RTTIME's 5 s, so a node that never blocked
        # would be killed in the first trial.
        res = run_runner(["--mode", "realtime", "--processes", layout, "--config", PAPER,
                          "--iterations", "1", "--duration", "6", "--out", str(out),
                          "--domain-id", ros_graph["ROS_DOMAIN_ID"]], env=ros_graph)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert "SIGXCPU" not in res.stdout + res.stderr
    assert "real time: SCHED_FIFO 20" in res.stdout or "cannot be applied" in res.stderr
    trials = json.loads((out / "summary.json").read_text())["trials"]
    # a run with an aborted trial exits 1, naming the first cause last; else 0
    aborted = [t for t in trials if t["status"] == "aborted"]
    assert res.returncode == (1 if aborted else 0), res.stdout + res.stderr
    if aborted:
        assert res.stderr.strip().splitlines()[-1].startswith("error: trial"), res.stderr
    if layout == "separate" or not fast_machine():
        # Beside the hogs the separate layout's processes stalled for over 15 ms on a
        # 2-core AMD EPYC VM (2026-12-19: 5-20 % of samples on time), and the watchdog
        # then rightly aborts the trial: the run must still end cleanly, name the silent
        # contributor and account for the samples of the trials that ran to the end.
        # (Issue 10: the separate layout is blocked at 1 kHz; composed is the default.)
        # On a machine too slow for the wall-clock floors composed may be aborted too.
        for t in trials:
            assert t["status"] == "learning" or "watchdog (silent" in t.get(
                "abort_reason", ""), trials
        trials = [t for t in trials if t["status"] == "learning"]
    else:
        assert [t["status"] for t in trials] == ["learning", "learning"], trials
    for t in trials:
        # lateness is an output: every sample is accounted for, on time or skipped
        assert 0.0 < t["on_time_fraction"] <= 1.0
        assert t["skipped_samples"] >= 0 and "stall_period_s" in t
        assert t["samples"] == 6000
