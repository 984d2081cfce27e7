"""System tier: the paper's full experiment on the graph, and the real-time mode."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_and_kill, run_runner
from ilc_ros.core.config.schema import load_config
from ilc_ros.core.metrics import PAPER_TABLE2
from ilc_ros.runner.offline import run_offline

pytestmark = [pytest.mark.graph, pytest.mark.slow]  # each test > ~20 s

PAPER = ROOT / "config" / "paper.yaml"


def test_full_paper_run_in_lockstep_gives_table2(tmp_path: Path,
                                                 ros_graph: dict[str, str]) -> None:
    out = tmp_path / "run"
    res = run_runner(["--mode", "lockstep", "--processes", "composed", "--config", str(PAPER),
                      "--out", str(out), "--no-record"], env=ros_graph, timeout=1200)
    assert res.returncode == 0, res.stdout + res.stderr
    graph = json.loads((out / "summary.json").read_text())["trials"]
    assert len(graph) == 11
    offline = run_offline(load_config(PAPER))
    for g, o in zip(graph, offline.rmse, strict=True):
        np.testing.assert_allclose(g["rmse"], o, rtol=0, atol=1e-9)
    before, after = np.array(PAPER_TABLE2["before"]), np.array(PAPER_TABLE2["after_10"])
    r0, r10 = np.array(graph[0]["rmse"]), np.array(graph[10]["rmse"])
    assert np.all(np.abs(r0 / before - 1) <= 0.30), r0
    assert np.all((r10 >= after / 2) & (r10 <= after * 2)), r10
    assert "paper before" in res.stdout  # the Table 2 comparison is printed


@pytest.mark.wallclock
def test_realtime_mode_runs_and_reports_its_timing(tmp_path: Path,
                                                   ros_graph: dict[str, str]) -> None:
    # How closely real time tracks lockstep, and how many commands arrive in time, are
    # timing figures: scripts/bench_graph.py measures them. This test checks the mode
    # works: every sample is produced and scored, the timing is reported, and the arm is
    # tracked (not held or lost).
    out = tmp_path / "realtime"
    res = run_runner(["--mode", "realtime", "--processes", "composed", "--config", str(PAPER),
                      "--iterations", "1", "--duration", "2", "--out", str(out),
                      "--no-record"], env=ros_graph)
    assert res.returncode == 0, res.stdout + res.stderr
    trials = json.loads((out / "summary.json").read_text())["trials"]
    assert len(trials) == 2
    for t in trials:
        assert t["samples"] == 2000
        for key in ("on_time_fraction", "jitter_p99_ms", "latency_p50_ms"):
            assert key in t and np.isfinite(t[key])
        assert 0 < t["on_time_fraction"] <= 1
        assert np.all(np.asarray(t["rmse"]) < 0.2), t["rmse"]  # tracked, not run away
    assert "on-time" in res.stdout


@pytest.mark.wallclock
def test_realtime_stall_skips_the_missed_samples_and_learns_on(
        tmp_path: Path, ros_graph: dict[str, str]) -> None:
    # The whole composed graph stopped for 0.15 s early in trial 1 (it starts about
    # 0.5 s after its memory is stored; 2 s later leaves 1.5 s for a slow handshake): the plant
    # integrates the periods it missed under the held command and publishes only the
    # current sample, the controllers answer the sample they did not see coming (no
    # watchdog fault, no hold), every sample is still scored, and the learning fills the
    # skipped samples' feedback.
    out = tmp_path / "run"
    res = run_and_kill(["--mode", "realtime", "--processes", "composed", "--config",
                        str(PAPER), "--iterations", "2", "--duration", "4", "--out", str(out),
                        "--no-record", "--no-report"], ros_graph, out, "ilc_ros.runner.composed",
                       (out / "memory" / "trial_0001.npy").exists, delay=2.0, stall=0.15)
    assert res.returncode == 0, res.stdout + res.stderr
    trials = json.loads((out / "summary.json").read_text())["trials"]
    assert len(trials) == 3 and all(t["status"] != "aborted" for t in trials), trials
    stalled = max(trials, key=lambda t: t["skipped_samples"])
    assert stalled["index"] == 1, trials
    assert stalled["samples"] == 4000
    longest = stalled["longest_stalls"][0]
    assert 100 <= longest[1] < longest[0] <= 3999, longest  # about 150 samples skipped
    # every sample counts: the skipped ones are late
    assert stalled["on_time_fraction"] <= 1 - stalled["skipped_samples"] / 4000
    for t in trials:
        assert np.all(np.asarray(t["rmse"]) < 0.2), t["rmse"]  # tracked through it
    log = (out / "logs" / "composed.log").read_text()
    assert "holding the arm" not in log
    filled = re.search(r"trial 1: (\d+) feedback samples interpolated", log)
    assert filled is not None and int(filled.group(1)) >= longest[1], log[-2000:]
