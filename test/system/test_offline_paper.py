"""System-level acceptance of the offline mode against the paper's Table 2.

Full-length runs of config/paper.yaml (11 trials of 20 s) and config/robust.yaml
(51 trials, with and without the XM430's encoder quantisation). Each run is made once
per module and shared by the checks that read it.

Table 2 comes from ``../shared/reference/paper_table2.csv`` when that is present, else
from the package's copy :data:`ilc_ros.core.metrics.PAPER_TABLE2`.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ilc_ros.core.config.schema import load_config
from ilc_ros.core.metrics import PAPER_TABLE2
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.runner.offline import OfflineResult, run_offline

# The paper's 11 trials and the robust law's 50, offline: minutes on a loaded machine.
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
TABLE2_CSV = REPO.parent / "shared" / "reference" / "paper_table2.csv"
JOINTS = ["joint1", "joint2", "joint3", "joint4"]
XM430_RESOLUTION = "1.5339808e-3"  # rad/count: 12 bit, 4096 counts/rev


def read_table2_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as fh:
        rows = {r["joint"]: r for r in csv.DictReader(fh)}
    return {
        "before": np.array([float(rows[j]["rmse_before_rad"]) for j in JOINTS]),
        "after_10": np.array([float(rows[j]["rmse_after_10_iterations_rad"]) for j in JOINTS]),
    }


@pytest.fixture(scope="module")
def table2() -> dict[str, np.ndarray]:
    if TABLE2_CSV.is_file():
        return read_table2_csv(TABLE2_CSV)
    return {k: np.array(v) for k, v in PAPER_TABLE2.items()}


def config(name: str, *overrides: str) -> dict[str, Any]:
    return load_config(REPO / "config" / f"{name}.yaml", list(overrides))


@pytest.fixture(scope="module")
def paper_run() -> OfflineResult:
    """config/paper.yaml as shipped: trials 0..10 (about 12 s)."""
    return run_offline(config("paper"))


@pytest.fixture(scope="module")
def robust_run() -> OfflineResult:
    """config/robust.yaml, trials 0..50 (about 55 s)."""
    return run_offline(config("robust"), iterations=50)


@pytest.fixture(scope="module")
def robust_quantised_run() -> OfflineResult:
    """config/robust.yaml with the XM430 encoder and the filtered velocity, trials 0..50."""
    return run_offline(config("robust", f"plant.sensor_resolution={XM430_RESOLUTION}",
                              "controller.velocity=filtered"), iterations=50)


def rmse_table(res: OfflineResult) -> np.ndarray:
    return np.array(res.rmse)


def test_table2_copy_matches_the_reference_csv() -> None:
    if not TABLE2_CSV.is_file():
        pytest.skip(f"reference material not available: {TABLE2_CSV} does not exist")
    ref = read_table2_csv(TABLE2_CSV)
    assert set(PAPER_TABLE2) == set(ref)
    for k, v in ref.items():
        np.testing.assert_array_equal(np.array(PAPER_TABLE2[k]), v, err_msg=k)


# -- (1) before learning ------------------------------------------------------------------------
def test_trial0_matches_table2_before(paper_run: OfflineResult,
                                      table2: dict[str, np.ndarray]) -> None:
    r0 = paper_run.rmse[0]
    ratio = r0 / table2["before"]
    assert np.all(np.abs(ratio - 1) <= 0.30), f"trial 0 {r0} vs paper {table2['before']}"


def test_robust_trial0_is_the_paper_trial0(paper_run: OfflineResult,
                                           robust_run: OfflineResult) -> None:
    # Same arm, plant and PD with no memory yet: the learning law cannot matter.
    np.testing.assert_array_equal(robust_run.rmse[0], paper_run.rmse[0])


# -- (2) the paper's law --------------------------------------------------------------------------
def test_paper_law_trial10_within_factor_2_of_table2(paper_run: OfflineResult,
                                                     table2: dict[str, np.ndarray]) -> None:
    r = rmse_table(paper_run)
    assert r.shape == (11, 4)
    ratio = r[10] / table2["after_10"]
    assert np.all((ratio >= 0.5) & (ratio <= 2.0)), f"trial 10 {r[10]} vs {table2['after_10']}"
    assert np.all(r[10] < 0.1 * r[0])  # and it did learn


# -- (3) and (4) the robust law -----------------------------------------------------------------
def check_robust(res: OfflineResult, table2: dict[str, np.ndarray]) -> None:
    r = rmse_table(res)
    assert r.shape == (51, 4)
    after10 = table2["after_10"]
    assert np.all(r[3] <= after10), f"trial 3 {r[3]} vs paper after 10 {after10}"
    assert np.all(r[10] <= 0.5 * after10), f"trial 10 {r[10]} vs half of {after10}"
    best_before = np.minimum.accumulate(r, axis=0)[:-1]  # best of trials 0..k-1
    growth = r[1:] / best_before
    worst = np.unravel_index(np.argmax(growth), growth.shape)
    assert growth.max() <= 1.10, (
        f"trial {worst[0] + 1} {JOINTS[worst[1]]}: RMSE {r[worst[0] + 1, worst[1]]:.3e} is "
        f"{growth.max():.3f} x its best earlier value")
    assert res.status == ["learning"] * 51, res.status


def test_robust_law_converges_and_stays_flat(robust_run: OfflineResult,
                                             table2: dict[str, np.ndarray]) -> None:
    check_robust(robust_run, table2)


def test_robust_law_with_quantised_encoder(robust_quantised_run: OfflineResult,
                                           table2: dict[str, np.ndarray]) -> None:
    check_robust(robust_quantised_run, table2)
    # The quantisation is really on: the run differs from the ideal-sensor one.
    assert robust_quantised_run.last is not None
    res = float(XM430_RESOLUTION)
    qm = robust_quantised_run.last.q_meas
    np.testing.assert_allclose(qm / res, np.round(qm / res), rtol=0, atol=1e-6)


# -- (5) integration accuracy ---------------------------------------------------------------------
def test_halving_the_integration_step_changes_trial0_by_under_1_percent(
    paper_run: OfflineResult,
) -> None:
    exp = Experiment(config("paper", "plant.substeps=8"))
    assert exp.duration == 20.0
    fine = exp.run_trial(exp.zero_memory(), 0, exp.make_plant(), exp.make_pd()).rmse
    coarse = paper_run.rmse[0]  # paper.yaml runs 4 substeps
    assert config("paper").plant.substeps == 4
    change = np.abs(fine / coarse - 1)
    assert np.all(change < 0.01), f"substeps 4 {coarse} vs 8 {fine}: {change}"


# -- the command line ----------------------------------------------------------------------------
def run_cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    if env.get("PYTHONPATH"):
        env["PYTHONPATH"] = os.pathsep.join(os.path.abspath(p)
                                            for p in env["PYTHONPATH"].split(os.pathsep) if p)
    venv = REPO / ".venv" / "bin" / "python"
    exe = str(venv) if venv.exists() else sys.executable
    return subprocess.run([exe, str(REPO / "scripts" / "run_experiment.py"), *map(str, args)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=300,
                          check=False)


def test_cli_offline_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = run_cli("--mode", "offline", "--config", REPO / "config" / "paper.yaml",
                  "--iterations", "1", "--duration", "1", "--out", out)
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""
    doc = json.loads((out / "summary.json").read_text())
    assert {"joints", "mode", "config", "trials"} <= set(doc)
    assert doc["joints"] == JOINTS and doc["mode"] == "offline"
    assert doc["config"]["name"] == "paper"
    assert [t["index"] for t in doc["trials"]] == [0, 1]
    for t in doc["trials"]:
        assert {"index", "rmse", "status"} <= set(t)
        assert len(t["rmse"]) == 4 and all(x > 0 for x in t["rmse"])
        assert t["status"] == "learning"
    assert (out / "memory" / "trial_0000.npy").is_file()
    lines = res.stdout.splitlines()
    assert any(ln.startswith("trial   0/1") for ln in lines), res.stdout
    assert any(ln.startswith("trial   1/1") for ln in lines), res.stdout
    assert "against the paper's Table 2" in res.stdout
    head = next(i for i, ln in enumerate(lines) if ln.startswith("joint "))
    assert "paper before" in lines[head] and "ours trial 0" in lines[head]
    table = lines[head + 1: head + 5]
    assert [ln.split()[0] for ln in table] == JOINTS
    for j, ln in enumerate(table):
        cells = ln.split()
        assert float(cells[1]) == PAPER_TABLE2["before"][j]
        assert float(cells[2]) == pytest.approx(doc["trials"][0]["rmse"][j], abs=5e-5)
