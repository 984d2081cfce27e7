"""Integration tier: the example industrial arms on the composed lockstep graph equal the
offline loop to 1e-9 rad, and their bags give the summary's figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_runner

pytestmark = [pytest.mark.graph, pytest.mark.slow]  # about 40 s each

SHORT = ["--iterations", "2", "--duration", "3"]


@pytest.mark.parametrize("arm", ["panda", "ur5"])
def test_an_industrial_arm_on_the_graph_equals_offline(arm: str, tmp_path: Path,
                                                       ros_graph: dict[str, str]) -> None:
    cfg = str(ROOT / "config" / f"{arm}.yaml")
    off = run_runner(["--mode", "offline", "--config", cfg, *SHORT, "--out",
                      str(tmp_path / "offline")])
    assert off.returncode == 0, off.stdout + off.stderr
    res = run_runner(["--mode", "lockstep", "--processes", "composed", "--config", cfg, *SHORT,
                      "--out", str(tmp_path / "graph")], env=ros_graph, timeout=900)
    assert res.returncode == 0, res.stdout + res.stderr
    graph, offline = (json.loads((tmp_path / d / "summary.json").read_text())["trials"]
                      for d in ("graph", "offline"))
    assert len(graph) == len(offline) == 3
    for g, o in zip(graph, offline, strict=True):
        np.testing.assert_allclose(g["rmse"], o["rmse"], rtol=0, atol=1e-9)
    # the report recomputes every trial from its bag and compares with the summary
    assert "max |bag - summary| = 0 rad over 3 trials" in res.stdout, res.stdout
    assert "paper" not in res.stdout and "nan" not in res.stdout, res.stdout
