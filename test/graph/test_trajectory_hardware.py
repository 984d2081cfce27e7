"""System tier: hardware mode through a JointTrajectoryController stand-in (issue 13).

``hardware.interface: trajectory`` with ``config/hardware_trajectory.yaml`` against the
JTC-like arm of ilc_ros.testing.standin_jtc (position servos at 500 Hz, a 100 Hz bus on the wall
clock, quantised sensors, the JTC's rules), in two variants with their own servo gains,
payload and friction. Each learns a reference correction; every trial's bag holds the
trajectory sent and /joint_states, the report reads them, and the export replays one.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_runner

pytestmark = [pytest.mark.graph, pytest.mark.slow]

STANDIN = [sys.executable, "-m", "ilc_ros.testing.standin_jtc"]
TOPIC = "/arm_controller/joint_trajectory"
VARIANTS = {
    "vendor_like": [],
    "stiffer_heavier": ["--kp", "40", "--ki", "80", "--kd", "0.8", "--profile-ms", "0",
                        "--payload", "0.12", "--viscous", "0.35", "--coulomb", "0.1",
                        "--armature", "0.02", "--mass-scale", "1.3"],
}


def run_with_standin(tmp_path: Path, env: dict[str, str], arm_args: list[str],
                     runner_args: list[str]) -> tuple[subprocess.CompletedProcess[str], str]:
    arm = subprocess.Popen([*STANDIN, "--seconds", "400", "--tag", str(tmp_path), *arm_args],
                           env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        res = run_runner(["--mode", "hardware", "--domain-id", env["ROS_DOMAIN_ID"],
                          "--processes", "composed", *runner_args], env=env, timeout=600)
    finally:
        arm.terminate()
        out, _ = arm.communicate(timeout=30)
    return res, out


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_reference_ilc_learns_through_a_jtc(variant: str, tmp_path: Path,
                                           ros_graph: dict[str, str]) -> None:
    out = tmp_path / "run"
    res, arm_log = run_with_standin(
        tmp_path, ros_graph, VARIANTS[variant],
        ["--config", str(ROOT / "config" / "hardware_trajectory.yaml"), "--iterations", "4",
         "--duration", "12", "--out", str(out)])
    assert res.returncode == 0, res.stdout + res.stderr + arm_log
    assert "rejected trajectory" not in arm_log, arm_log
    doc = json.loads((out / "summary.json").read_text())
    trials = doc["trials"]
    assert [t["status"] for t in trials if t["status"] == "aborted"] == [], trials
    worst = np.array([max(t["rmse"]) for t in trials])
    assert worst[1:].min() <= worst[0] / 10, f"worst-joint RMSE per trial {worst}"
    design = trials[0]["design"]
    assert design["design"] == "identify" and max(design["rho"]) < 1

    from ilc_ros.recording import rmse_from_bag
    from ilc_ros.recording.export import export_trial, sent_trajectory
    from ilc_ros.recording.reader import read_trial_bag
    from ilc_ros.transport.joint_trajectory import from_yaml, points_from_msg

    for t in trials:  # every bag: the trajectory sent, the arm's samples, the same RMSE
        bag = out / "bags" / f"trial_{t['index']:04d}"
        rec = read_trial_bag(bag, topics=("/joint_states",))
        assert rec.message_counts[TOPIC] == 1 and rec.message_counts["/joint_states"] > 1200
        np.testing.assert_allclose(rmse_from_bag(bag), t["rmse"], rtol=1e-9, atol=1e-12)
    assert (out / "report" / "fig4_rmse.png").is_file()  # the runner's report, from the bags

    k = int(np.argmin(worst))
    y, c, topic = export_trial(out)  # default: the best trial
    assert topic == TOPIC and y.name == f"trial_{k:04d}.yaml"
    sent, joints, _ = sent_trajectory(out / "bags" / f"trial_{k:04d}")
    replay = points_from_msg(from_yaml(y.read_text()), joints)  # through rclpy's message
    assert replay.start_ns == 0 and np.array_equal(replay.t_ns, sent.t_ns + 3_000_000_000)
    for a, b in ((sent.q, replay.q), (sent.qd, replay.qd), (sent.qdd, replay.qdd)):
        assert np.array_equal(a, b)
    rows = list(csv.reader(c.open()))
    assert rows[0][:5] == ["time_from_start_s", *(f"pos_{j}" for j in joints)]
    table = np.array(rows[1:], dtype=np.float64)
    np.testing.assert_allclose(table[:, 0], sent.t_ns * 1e-9, rtol=0, atol=1e-12)
    assert np.array_equal(table[:, 1:5], sent.q) and np.array_equal(table[:, 5:9], sent.qd)
