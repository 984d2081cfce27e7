"""System tier: hardware mode against a stand-in arm that is not sim_plant_node.

The stand-in (standin_hardware.py) has its own friction, payload, link masses and
gearbox inertia, publishes /joint_states at 200 Hz on the wall clock with joints in its
own order, and offers no reset service: the manager must home it before every trial.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_runner

pytestmark = pytest.mark.graph

STANDIN = Path(__file__).with_name("standin_hardware.py")


def test_hardware_mode_learns_on_a_standin_arm(tmp_path: Path,
                                              ros_graph: dict[str, str]) -> None:
    env = dict(ros_graph, PYTHONPATH=str(ROOT / "ilc_ros"))
    arm = subprocess.Popen([sys.executable, str(STANDIN), "--rate", "200", "--seconds", "400",
                            "--tag", str(tmp_path)], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    out = tmp_path / "run"
    try:
        res = run_runner(["--mode", "hardware", "--config", str(ROOT / "config" / "hardware.yaml"),
                          "--domain-id", ros_graph["ROS_DOMAIN_ID"], "--iterations", "4",
                          "--duration", "10", "--processes", "composed", "--out", str(out),
                          "--no-report"], env=ros_graph, timeout=600)
    finally:
        arm.terminate()
        arm.wait(timeout=30)
    assert res.returncode == 0, res.stdout + res.stderr
    doc = json.loads((out / "summary.json").read_text())
    assert doc["mode"] == "hardware"
    rm = np.array([t["rmse"] for t in doc["trials"]])
    assert rm.shape == (5, 4)
    # ~200 Hz samples scored at their own stamps
    assert all(1800 <= t["samples"] <= 2100 for t in doc["trials"]), doc["trials"]
    worst = rm.max(axis=1)
    # "within 5 trials": a later trial can be disturbed on a wall-clock arm (the monitor
    # rolls back then); the learning must have reached a five-fold cut by trial 4.
    assert worst[1:].min() <= worst[0] / 5, f"worst-joint RMSE per trial {worst}"
    log = (out / "logs" / "composed.log").read_text()
    assert log.count("homing settled") == 5
    # the bags hold the trials, not the homing moves
    assert sorted(p.name for p in (out / "bags").iterdir()) == \
        [f"trial_{k:04d}" for k in range(5)]
