"""Fixtures of the recording tests: a run directory of synthetic trial bags (no ROS node)."""

from __future__ import annotations

from pathlib import Path

import pytest
from ilc_ros.testing import synth


@pytest.fixture(scope="session")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[synth.Trial]]:
    """``RUN_DIR/bags/trial_0000..0002``: 3 trials of 0.5 s at 1 kHz, 4 joints."""
    run_dir = tmp_path_factory.mktemp("run")
    trials = synth.write_run(run_dir, n_trials=3, n_samples=500)
    return run_dir, trials


def bag_of(run_dir: Path, k: int) -> Path:
    """The bag directory of trial ``k``."""
    return run_dir / "bags" / f"trial_{k:04d}"
