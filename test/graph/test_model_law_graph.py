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


def test_run_up_lockstep_equals_offline_and_its_bags(tmp_path: Path,
                                                     ros_graph: dict[str, str]) -> None:
    """trial.run_up on the graph: the same figures as offline, which leave the run-up out,
    and the bags alone give them again."""
    from ilc_ros.core.metrics import score
    from ilc_ros.recording import list_trial_bags, read_trial_bag, rmse_from_bag

    args = ["--config", MODEL, "--iterations", "1", "--duration", "0.6", "--no-report",
            "--set", "trial.run_up=0.3"]
    off = run_runner(["--mode", "offline", *args, "--out", str(tmp_path / "off")])
    assert off.returncode == 0, off.stderr
    res = run_runner(["--mode", "lockstep", "--processes", "composed", *args,
                      "--out", str(tmp_path / "graph")], env=ros_graph)
    assert res.returncode == 0, res.stdout + res.stderr
    trials = [json.loads((tmp_path / d / "summary.json").read_text())["trials"]
              for d in ("off", "graph")]
    for o, g in zip(*trials, strict=True):
        assert o["samples"] == g["samples"] == 600  # scored: 0.6 s at 1 kHz, after 0.3 s
        np.testing.assert_allclose(g["rmse"], o["rmse"], rtol=0, atol=1e-9)
    bags = list_trial_bags(tmp_path / "graph")
    assert len(bags) == 2
    for bag, g in zip(bags, trials[1], strict=True):
        np.testing.assert_allclose(rmse_from_bag(bag), g["rmse"], rtol=0, atol=1e-9)
    rec = read_trial_bag(bags[0])
    assert rec.n_samples == 900 and rec.scored_from == 300  # the run-up is recorded
    # and left out of the figures: scored with it they differ
    whole = score(rec.q_des, rec.q)[0]
    assert np.abs(whole - np.array(trials[1][0]["rmse"])).max() > 1e-6, whole
