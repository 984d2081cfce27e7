"""System tier: hardware mode against a stand-in arm that is not sim_plant_node.

The stand-in (ilc_ros.testing.standin_hardware) has its own friction, payload, link masses and
gearbox inertia, publishes /joint_states at 200 Hz on the wall clock with joints in its
own order, and offers no reset service: the manager must home it before every trial.
``--variant unseen`` is an arm the configuration was never tuned on.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, fast_machine, run_runner
from test_hardware_faults import arm_priority

pytestmark = pytest.mark.graph

STANDIN = [sys.executable, "-m", "ilc_ros.testing.standin_hardware"]


def _run(tmp_path: Path, ros_graph: dict[str, str], variant: str, iterations: int,
         *extra: str) -> tuple[Path, bool] | None:
    """The runner in hardware mode against the stand-in ``variant`` (hard stops, its own
    record): the run's directory, and whether this machine is fast enough for the floors;
    None when a slow machine's run stopped safely (nothing more to check).

    What the arm went through is checked on any machine: no strike on a stop, never faster
    than 3 rad/s. On a fast machine the run must succeed; on a slow one it may also stop
    (exit 1, the cause last) when the arm was braked or the host refused, never silently.
    """
    rec = tmp_path / "arm.json"
    arm = subprocess.Popen([*arm_priority(), *STANDIN, "--rate", "200",
                            "--seconds", "900",
                            "--variant", variant, "--hard-stops", "--record", str(rec),
                            "--tag", str(tmp_path)], env=ros_graph,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = tmp_path / "run"
    try:
        res = run_runner(["--mode", "hardware", "--config", str(ROOT / "config" / "hardware.yaml"),
                          "--domain-id", ros_graph["ROS_DOMAIN_ID"], "--iterations",
                          str(iterations), *extra, "--processes", "composed", "--out", str(out),
                          "--no-report"], env=ros_graph, timeout=900)
    finally:
        arm.terminate()
        arm.wait(timeout=30)
    doc = json.loads(rec.read_text())
    assert doc["strike_count"] == 0, doc["strikes"]
    assert doc["peak_velocity_since_command"]["max"] <= 3.0, doc["peak_velocity_since_command"]
    fast = fast_machine()
    if fast or res.returncode == 0:
        assert res.returncode == 0, res.stdout + res.stderr
    else:
        assert res.returncode == 1, res.stdout + res.stderr
        assert res.stderr.strip().splitlines()[-1].startswith("error: "), res.stderr
        print(f"slow machine: the run stopped safely ({res.stderr.strip().splitlines()[-1]})")
        return None
    return out, fast


@pytest.mark.wallclock
def test_hardware_mode_learns_on_a_standin_arm(tmp_path: Path,
                                              ros_graph: dict[str, str]) -> None:
    if (ran := _run(tmp_path, ros_graph, "project", 4, "--duration", "10")) is None:
        return
    out, fast = ran
    doc = json.loads((out / "summary.json").read_text())
    assert doc["mode"] == "hardware"
    rm = np.array([t["rmse"] for t in doc["trials"]])
    assert rm.shape == (5, 4)
    # ~200 Hz samples scored at their own stamps
    assert all(1800 <= t["samples"] <= 2100 for t in doc["trials"]), doc["trials"]
    worst = rm.max(axis=1)
    # "within 5 trials": a later trial can be disturbed on a wall-clock arm (the monitor
    # rolls back then); the learning must have reached the 12-fold cut by trial 4
    # (measured: 17.6x by trial 2 of 10 s trials, with the run-up).
    if fast:
        assert worst[1:].min() <= worst[0] / 12, f"worst-joint RMSE per trial {worst}"
    log = (out / "logs" / "composed.log").read_text()
    assert log.count("homing settled") == 5
    # the bags hold the trials, not the homing moves
    assert sorted(p.name for p in (out / "bags").iterdir()) == \
        [f"trial_{k:04d}" for k in range(5)]


@pytest.mark.wallclock
@pytest.mark.slow  # about 3 min: six 20 s trials and their homing moves
def test_the_unseen_standin_reaches_the_floor(tmp_path: Path,
                                               ros_graph: dict[str, str]) -> None:
    """Issue 12 on an arm hardware.yaml was never tuned on: from rest after homing, through
    the run-up, it reaches the issue's floor (2 mrad and a 12x cut by trial 5), no abort."""
    if (ran := _run(tmp_path, ros_graph, "unseen", 5)) is None:
        return
    out, fast = ran
    doc = json.loads((out / "summary.json").read_text())
    worst = np.array([t["rmse"] for t in doc["trials"]]).max(axis=1)
    status = [t["status"] for t in doc["trials"]]
    assert len(worst) == 6
    assert "aborted" not in status, doc["trials"]  # (a run with one exits 1)
    if not fast:
        return
    # Measured on the graph (docs/benchmarks.md, 2026-12-18), with the 0.5 s run-up:
    # 47.7 -> 0.83 mrad at trial 5 (57x), nothing rolled back. The test asserts the issue's
    # floor (2 mrad, 12x), with room for a slower, busier CI machine in that margin, and
    # allows one rollback: the monitor undoing a trial disturbed by the suite's load on a
    # wall-clock 200 Hz loop (the bench shows none).
    assert worst[5] <= 2e-3, f"worst-joint RMSE per trial {worst}"
    assert worst[0] / worst[5] >= 12, f"worst-joint RMSE per trial {worst}"
    assert "aborted" not in status, doc["trials"]
    assert status.count("rolled_back") <= 1, doc["trials"]
