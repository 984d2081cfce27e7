"""System tier: the runner under faults: a killed node, a bad parameter, a dead mixer."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import PYTHON, ROOT, RUNNER, processes_mentioning, run_and_kill

pytestmark = pytest.mark.graph

PAPER = str(ROOT / "config" / "paper.yaml")


def _wait_for(pred: Callable[[], object], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.1)
    return False


@pytest.mark.slow
@pytest.mark.parametrize("victim", ["pd_controller_node", "effort_mixer_node"])
def test_killed_node_is_named_and_nothing_is_left(victim: str, tmp_path: Path,
                                                   ros_graph: dict[str, str]) -> None:
    out = tmp_path / "run"

    def started() -> bool:  # trial 0's memory is stored and the node is up
        return (out / "memory" / "trial_0000.npy").exists() and any(
            victim in cmd for _, cmd in processes_mentioning(str(out)))

    res = run_and_kill(["--mode", "lockstep", "--config", PAPER, "--iterations", "3",
                        "--duration", "20", "--out", str(out), "--no-record"], ros_graph, out,
                       victim, started, delay=1.0)
    assert res.returncode == 1, res.stdout + res.stderr
    assert f"node {victim} was killed by signal 9" in res.stderr
    assert _wait_for(lambda: not processes_mentioning(str(out)), 10), \
        processes_mentioning(str(out))


def test_node_rejects_a_bad_parameter(tmp_path: Path, ros_graph: dict[str, str]) -> None:
    params = tmp_path / "bad.yaml"
    params.write_text("/**:\n  ros__parameters:\n    controller.kp: [8.0, 8.0, -1.0, 8.0]\n")
    exe = Path(sys.executable).parent / "pd_controller_node"
    res = subprocess.run([str(exe), "--ros-args", "--params-file", str(params)],
                         capture_output=True, text=True, env=ros_graph, timeout=60)
    assert res.returncode == 2
    text = res.stdout + res.stderr
    assert "controller.kp" in text and "-1.0" in text, text
    assert "Traceback" not in text


def test_node_rejects_a_wrongly_typed_parameter(tmp_path: Path,
                                                ros_graph: dict[str, str]) -> None:
    # 1000 (an integer) against the declared 1000.0: rclpy refuses it; the node must say so.
    params = tmp_path / "bad.yaml"
    params.write_text("/**:\n  ros__parameters:\n    trial.rate: 1000\n")
    exe = Path(sys.executable).parent / "sim_plant_node"
    res = subprocess.run([str(exe), "--ros-args", "--params-file", str(params)],
                         capture_output=True, text=True, env=ros_graph, timeout=60)
    assert res.returncode == 2
    text = res.stdout + res.stderr
    assert "trial.rate" in text and "wrong type" in text, text
    assert "Traceback" not in text


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("inherited", ["default", "ignored"])
def test_ctrl_c_stops_everything(inherited: str, tmp_path: Path,
                                 ros_graph: dict[str, str]) -> None:
    """Also when SIGINT came ignored, as a shell starts a background job (the run went
    on, nodes and all, until the test killed it)."""
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [PYTHON, str(RUNNER), "--mode", "lockstep", "--config", PAPER, "--iterations", "3",
         "--duration", "20", "--out", str(out), "--no-record"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ros_graph, cwd=ROOT,
        preexec_fn=_ignore_sigint if inherited == "ignored" else None)
    try:
        assert _wait_for(lambda: (out / "memory" / "trial_0000.npy").exists(), 60)
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert _wait_for(lambda: not processes_mentioning(str(out)), 10)
