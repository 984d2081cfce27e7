"""System tier: the model law's acceptance figures offline (issue 12), with faults."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ilc_ros.core.config.schema import load_config
from ilc_ros.runner.offline import run_offline

pytestmark = pytest.mark.slow

CONFIG = Path(__file__).resolve().parents[2] / "config" / "model.yaml"
PAPER_AFTER_10 = np.array([0.75, 1.03, 0.95, 0.63]) * 1e-3  # config/paper.yaml, trial 10


def _worst(overrides: list[str], iterations: int) -> np.ndarray:
    cfg = load_config(CONFIG, ["learning.monitor=none", *overrides])
    res = run_offline(cfg, iterations=iterations)
    rm = np.array(res.rmse)
    worst = rm.max(axis=1)
    for k in range(1, len(worst)):  # no trial above 1.1x the best before it
        assert worst[k] <= 1.1 * worst[:k].min(), f"trial {k}: {worst}"
    return rm


def test_model_law_on_the_paper_plant() -> None:
    rm = _worst([], 10)
    assert np.all(rm[2] <= PAPER_AFTER_10), rm[2]
    assert rm[10].max() <= 0.1e-3, rm[10]
    assert rm[3].max() <= 0.5e-3, rm[3]


def test_model_law_robust_to_a_heavier_arm_with_twice_the_friction() -> None:
    rm = _worst(["plant.mass_scale=1.5", "plant.inertia_scale=1.5",
                 "plant.viscous=[0.24, 0.56, 0.37, 0.30]", "plant.coulomb=0.1"], 10)
    assert rm[10].max() <= 0.5e-3, rm[10]


def test_model_law_with_the_xm430_encoder() -> None:
    rm = _worst(["plant.sensor_resolution=1.5339808e-3",
                 "plant.velocity_resolution=0.023981"], 5)
    assert rm[5].max() <= 0.5e-3, rm[5]
