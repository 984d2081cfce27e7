"""Integration tier: ``ilc_identify`` from a lockstep run's bag equals it from offline."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_runner

pytestmark = pytest.mark.graph

PLANT = ["plant.mass_scale=1.5", "plant.viscous=[0.24, 0.56, 0.37, 0.30]",
         "plant.coulomb=0.1", "plant.sensor_resolution=1.5339808e-3"]


def test_identification_from_the_bag_equals_offline(tmp_path: Path,
                                                    ros_graph: dict[str, str]) -> None:
    from ilc_ros.runner.identify import main

    sets = [a for k in PLANT for a in ("--set", k)]
    config = str(ROOT / "config" / "model.yaml")
    res = run_runner(["--mode", "lockstep", "--processes", "composed", "--config", config,
                      "--iterations", "0", "--duration", "2", *sets, "--no-report",
                      "--out", str(tmp_path / "run")], env=ros_graph)
    assert res.returncode == 0, res.stdout + res.stderr
    assert main([str(tmp_path / "run")]) == 0
    assert main(["--config", config, "--set", "trial.duration=2", *sets,
                 "--out", str(tmp_path / "off")]) == 0
    graph, off = (json.loads((d / "identification.json").read_text())
                  for d in (tmp_path / "run" / "identified", tmp_path / "off"))
    assert graph["samples"] == off["samples"] > 1000
    for key in ("identified", "armature", "viscous", "coulomb", "residual"):
        np.testing.assert_allclose(graph[key], off[key], rtol=1e-9, atol=1e-12, err_msg=key)
    # and it found the friction the model lacks
    assert np.all(np.array(graph["residual"]) < 0.2 * np.array(graph["residual_nominal"]))
