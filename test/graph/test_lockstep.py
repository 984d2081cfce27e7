"""Integration tier: the node graph in lockstep equals the offline loop.

ARCHITECTURE §1: a lockstep graph run and an offline run of one configuration give the
same RMSE per trial within 1e-9 rad; §3: both process layouts give identical figures.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_runner

pytestmark = pytest.mark.graph

PAPER = str(ROOT / "config" / "paper.yaml")


def _trials(run_dir: Path) -> list[dict]:
    return json.loads((run_dir / "summary.json").read_text())["trials"]


@pytest.fixture(scope="module")
def offline_short(tmp_path_factory: pytest.TempPathFactory) -> list[dict]:
    out = tmp_path_factory.mktemp("offline")
    res = run_runner(["--mode", "offline", "--config", PAPER, "--iterations", "4",
                      "--duration", "2", "--out", str(out)])
    assert res.returncode == 0, res.stderr
    return _trials(out)


@pytest.mark.parametrize("layout", ["separate", "composed"])
def test_lockstep_equals_offline(layout: str, tmp_path: Path, ros_graph: dict[str, str],
                                 offline_short: list[dict]) -> None:
    out = tmp_path / "run"
    res = run_runner(["--mode", "lockstep", "--processes", layout, "--config", PAPER,
                      "--iterations", "4", "--duration", "2", "--out", str(out),
                      "--no-record"], env=ros_graph)
    assert res.returncode == 0, res.stdout + res.stderr
    graph = _trials(out)
    assert [t["index"] for t in graph] == [0, 1, 2, 3, 4]
    for g, o in zip(graph, offline_short, strict=True):
        np.testing.assert_allclose(g["rmse"], o["rmse"], rtol=0, atol=1e-9)
    rm = np.array([t["rmse"] for t in graph])
    assert np.all(rm[-1] < 0.5 * rm[0]), f"learning did not cut the error: {rm}"
    assert np.all(np.diff(rm, axis=0) < 0), f"RMSE not falling every iteration: {rm}"
    # a progress line per trial
    assert res.stdout.count("trial ") >= 5
    # the memory of every trial is stored
    assert sorted(p.name for p in (out / "memory").iterdir()) == \
        [f"trial_{k:04d}.npy" for k in range(5)]


def test_two_lockstep_runs_identical(tmp_path: Path, ros_graph: dict[str, str]) -> None:
    figures = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        res = run_runner(["--mode", "lockstep", "--processes", "composed", "--config", PAPER,
                          "--iterations", "2", "--duration", "1", "--out", str(out),
                          "--no-record"], env=ros_graph)
        assert res.returncode == 0, res.stdout + res.stderr
        figures.append([(t["index"], t["rmse"], t["status"]) for t in _trials(out)])
    assert figures[0] == figures[1]


def test_summary_schema(tmp_path: Path, ros_graph: dict[str, str]) -> None:
    out = tmp_path / "run"
    res = run_runner(["--mode", "lockstep", "--processes", "composed", "--config", PAPER,
                      "--iterations", "0", "--duration", "0.5", "--out", str(out),
                      "--no-record"], env=ros_graph)
    assert res.returncode == 0, res.stdout + res.stderr
    doc = json.loads((out / "summary.json").read_text())
    assert doc["mode"] == "lockstep"
    assert doc["joints"] == ["joint1", "joint2", "joint3", "joint4"]
    assert doc["finished"] is True
    assert doc["config"]["learning"]["gamma"] == 0.3
    assert len(doc["trials"]) == 1 and doc["trials"][0]["samples"] == 500


def test_refuses_to_overwrite_a_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    res = run_runner(["--mode", "offline", "--config", PAPER, "--iterations", "0",
                      "--duration", "0.1", "--out", str(out)])
    assert res.returncode == 2
    assert "--out" in res.stderr and "Traceback" not in res.stderr
