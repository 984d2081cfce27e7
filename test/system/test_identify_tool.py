"""System tier: ``ilc_identify`` on a simulated arm the model does not know, with faults."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from ilc_ros.core.config.schema import load_config
from ilc_ros.runner.identify import main
from ilc_ros.runner.offline import run_offline

HARDWARE = Path(__file__).resolve().parents[2] / "config" / "hardware.yaml"
#: ilc_ros.testing.standin_hardware's "unseen" arm (VARIANTS), as plant keys
UNSEEN = ["plant.mass_scale=1.3", "plant.inertia_scale=1.1",
          "plant.viscous=[0.15, 0.45, 0.3, 0.12]", "plant.coulomb=[0.05, 0.1, 0.08, 0.04]",
          "plant.payload_mass=0.06", "plant.payload_com=[0.03, 0.0, 0.01]",
          "plant.armature=[0.006, 0.005, 0.003, 0.0025]",
          "plant.sensor_resolution=1.5339808e-3", "plant.velocity_resolution=0.023981"]
SHORT = ["trial.duration=8", "learning.monitor=none"]


def _sets(keys: list[str]) -> list[str]:
    return [a for k in keys for a in ("--set", k)]


def test_identified_model_cuts_trial_0_on_an_unseen_arm(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    out = tmp_path / "id"
    assert main(["--config", str(HARDWARE), *_sets(UNSEEN + SHORT), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "armature" in printed and "run with it:" in printed
    for name in ("identified.urdf", "config.yaml", "identification.json",
                 "identification.png"):
        assert (out / name).stat().st_size > 0, name
    doc = yaml.safe_load((out / "config.yaml").read_text())
    assert doc["robot"]["urdf"] == "identified.urdf" and doc["plant"]["urdf"]
    np.testing.assert_allclose(doc["robot"]["viscous"], [0.15, 0.45, 0.3, 0.12], atol=0.03)
    before = run_offline(load_config(HARDWARE, UNSEEN + SHORT), iterations=0).rmse[0]
    after = run_offline(load_config(out / "config.yaml"), iterations=0).rmse[0]
    # Measured: worst joint 46 -> 0.3 mrad (the friction and payload fed forward).
    assert after.max() < 0.05 * before.max(), (before, after)


def test_bad_invocations_exit_with_one_line(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "give a RUN_DIR or --config" in capsys.readouterr().err
    assert main(["--config", str(HARDWARE)]) == 2
    assert "--config needs --out" in capsys.readouterr().err
    assert main([str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no bag of trial 0" in err, err
    assert main(["--config", str(HARDWARE), "--set", "trial.rate=-1", "--out",
                 str(tmp_path / "x")]) == 2  # bad input, as every command exits
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "trial.rate" in err, err
    assert main(["--config", str(HARDWARE), *_sets(SHORT), "--cutoff", "500",
                 "--out", str(tmp_path / "y")]) == 1
    assert "cutoff 500" in capsys.readouterr().err
    assert not (tmp_path / "y" / "config.yaml").exists()
