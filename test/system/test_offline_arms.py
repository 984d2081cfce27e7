"""System tier: the example industrial arms (config/ur5.yaml, config/panda.yaml) offline.

Each is a public URDF (example-robot-data) with a stated model error (links, inertias and
armature 20 % heavier, unmodelled viscous and Coulomb friction), PD gains from one rule
and the model law; the floors are issue 23's: worst joint <= 0.1 mrad by trial 3, and no
trial worse than the one before it to trial 10. Their reports carry no paper column.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_runner

pytestmark = pytest.mark.slow  # about 15 s each: eleven 10 s trials of a 6- or 7-DOF arm

ARMS = {"ur5": 6, "panda": 7}


@pytest.mark.parametrize("arm", sorted(ARMS))
def test_an_industrial_arm_learns_to_a_tenth_of_a_milliradian_by_trial_3(
        arm: str, tmp_path: Path) -> None:
    out = tmp_path / arm
    res = run_runner(["--mode", "offline", "--config", str(ROOT / "config" / f"{arm}.yaml"),
                      "--out", str(out)], timeout=900)
    assert res.returncode == 0, res.stdout + res.stderr
    trials = json.loads((out / "summary.json").read_text())["trials"]
    rm = np.array([t["rmse"] for t in trials])
    assert rm.shape == (11, ARMS[arm])
    worst = rm.max(axis=1)
    print(arm, "worst joint per trial [mrad]:", np.round(1e3 * worst, 4))
    assert worst[3] <= 1e-4, worst
    assert np.all(worst[1:] <= worst[:-1] * (1 + 1e-3)), worst  # monotone to trial 10
    assert worst[10] <= worst[0] / 100, worst
    assert "paper" not in res.stdout and "nan" not in res.stdout, res.stdout
    assert "RMSE [rad], trial 0 and trial 10:" in res.stdout
