"""System tier: --resume after the manager was killed gives an unbroken run's figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_and_kill, run_runner

pytestmark = pytest.mark.graph

PAPER = str(ROOT / "config" / "paper.yaml")
ARGS = ["--mode", "lockstep", "--config", PAPER, "--iterations", "4", "--duration", "1",
        "--set", "learning.law=robust", "--set", "learning.gamma=1.0",
        "--set", "learning.monitor=rollback"]


def _trials(out: Path) -> list[dict]:
    return json.loads((out / "summary.json").read_text())["trials"]


@pytest.mark.slow
def test_resume_after_killing_the_manager(tmp_path: Path, ros_graph: dict[str, str]) -> None:
    whole = tmp_path / "whole"
    res = run_runner([*ARGS, "--out", str(whole)], env=ros_graph)
    assert res.returncode == 0, res.stdout + res.stderr

    broken = tmp_path / "broken"

    def two_done() -> bool:
        try:
            return len(_trials(broken)) >= 2
        except (OSError, ValueError, KeyError):
            return False

    res = run_and_kill([*ARGS, "--out", str(broken)], ros_graph, broken,
                       "iteration_manager_node", two_done)
    assert res.returncode == 1
    assert "node iteration_manager_node was killed by signal 9" in res.stderr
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
