"""Integration tier: the model law in the lockstep graph equals the offline loop."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_runner

pytestmark = pytest.mark.graph

MODEL = str(ROOT / "config" / "model.yaml")


def test_model_law_lockstep_equals_offline(tmp_path: Path, ros_graph: dict[str, str]) -> None:
    args = ["--config", MODEL, "--iterations", "2", "--duration", "1", "--no-report"]
    off = run_runner(["--mode", "offline", *args, "--out", str(tmp_path / "off")])
    assert off.returncode == 0, off.stderr
    assert "design check: PD at 1000 Hz" in off.stdout and "law model" in off.stdout
    res = run_runner(["--mode", "lockstep", "--processes", "composed", *args, "--no-record",
                      "--out", str(tmp_path / "graph")], env=ros_graph)
    assert res.returncode == 0, res.stdout + res.stderr
    trials = [json.loads((tmp_path / d / "summary.json").read_text())["trials"]
              for d in ("off", "graph")]
    assert len(trials[0]) == len(trials[1]) == 3
    for o, g in zip(*trials, strict=True):
        np.testing.assert_allclose(g["rmse"], o["rmse"], rtol=0, atol=1e-9)
    rm = np.array([t["rmse"] for t in trials[1]])
    assert rm[2].max() < 0.5 * rm[0].max(), rm
