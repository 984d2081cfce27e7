"""System tier: --resume after the manager was killed gives an unbroken run's figures."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import PYTHON, ROOT, RUNNER, processes_mentioning, run_runner

pytestmark = pytest.mark.graph

PAPER = str(ROOT / "config" / "paper.yaml")
ARGS = ["--mode", "lockstep", "--config", PAPER, "--iterations", "4", "--duration", "1",
        "--set", "learning.law=robust", "--set", "learning.gamma=1.0",
        "--set", "learning.monitor=rollback"]


def _trials(out: Path) -> list[dict]:
    return json.loads((out / "summary.json").read_text())["trials"]


def test_resume_after_killing_the_manager(tmp_path: Path, ros_graph: dict[str, str]) -> None:
    whole = tmp_path / "whole"
    res = run_runner([*ARGS, "--out", str(whole)], env=ros_graph)
    assert res.returncode == 0, res.stdout + res.stderr

    broken = tmp_path / "broken"
    proc = subprocess.Popen([PYTHON, str(RUNNER), *ARGS, "--out", str(broken)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=ros_graph, cwd=ROOT)
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end:
            try:
                if len(_trials(broken)) >= 2:
                    break
            except (OSError, ValueError, KeyError):
                pass
            time.sleep(0.02)
        for pid, cmd in processes_mentioning(str(broken)):
            if "iteration_manager_node" in cmd:
                os.kill(pid, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    assert "node iteration_manager_node was killed by signal 9" in stderr
    done_before = len(_trials(broken))
    assert 2 <= done_before < 5

    res = run_runner(["--resume", str(broken)], env=ros_graph)
    assert res.returncode == 0, res.stdout + res.stderr
    doc = json.loads((broken / "summary.json").read_text())
    assert doc["finished"] is True and doc["resumed"]
    got = [(t["index"], t["rmse"], t["status"]) for t in doc["trials"]]
    want = [(t["index"], t["rmse"], t["status"]) for t in _trials(whole)]
    assert got == want
    for k in range(5):
        np.testing.assert_array_equal(np.load(broken / "memory" / f"trial_{k:04d}.npy"),
                                      np.load(whole / "memory" / f"trial_{k:04d}.npy"))
    assert sorted(p.name for p in (broken / "bags").iterdir()
                  if ".interrupted" not in p.name) == [f"trial_{k:04d}" for k in range(5)]


def test_resume_refuses_a_finished_run(tmp_path: Path, ros_graph: dict[str, str]) -> None:
    out = tmp_path / "run"
    assert run_runner([*ARGS[:-6], "--iterations", "0", "--duration", "0.2", "--out",
                       str(out), "--no-record"], env=ros_graph).returncode == 0
    res = run_runner(["--resume", str(out)], env=ros_graph)
    assert res.returncode == 2 and "nothing to do" in res.stderr
