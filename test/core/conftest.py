"""Shared fixtures of the core unit tests.

Paths: the repository root is two levels up; the reference material (FACTS.md, the
vendor and no-mesh URDFs, Table 2) lives in ``../shared/reference`` next to it and is
optional: tests that need it skip with a reason when it is absent.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from ilc_ros.core.config.schema import load_config
from ilc_ros.core.model.robot import RobotModel

REPO = Path(__file__).resolve().parents[2]
REFERENCE = REPO.parent / "shared" / "reference"
PROJECT_URDF = REPO / "ilc_ros" / "urdf" / "open_manipulator_x.urdf"
TWO_LINK_URDF = REPO / "test" / "data" / "two_link.urdf"
OMX_JOINTS = ("joint1", "joint2", "joint3", "joint4")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root (holds config/, scripts/, ilc_ros/)."""
    return REPO


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """``../shared/reference``; skips the test when it is not there."""
    if not REFERENCE.is_dir():
        pytest.skip(f"reference material not available: {REFERENCE} does not exist")
    return REFERENCE


@pytest.fixture(scope="session")
def omx_joints() -> tuple[str, ...]:
    """The OpenManipulator-X arm joints, in config order."""
    return OMX_JOINTS


@pytest.fixture(scope="session")
def project_urdf() -> Path:
    """The URDF the package ships."""
    return PROJECT_URDF


@pytest.fixture(scope="session")
def omx() -> RobotModel:
    """Nominal OpenManipulator-X model from the project's URDF."""
    return RobotModel.from_urdf(PROJECT_URDF, OMX_JOINTS)


@pytest.fixture(scope="session")
def two_link_urdf() -> Path:
    """The 2-DOF planar test arm (joints shoulder, elbow)."""
    return TWO_LINK_URDF


@pytest.fixture
def rng() -> np.random.Generator:
    """A fixed-seed generator, fresh for every test."""
    return np.random.default_rng(20240611)


def random_configs(model: RobotModel, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` positions (count, n) drawn uniformly inside the model's joint limits."""
    return rng.uniform(model.lower, model.upper, size=(count, model.n))


@pytest.fixture
def sample_q() -> Callable[[RobotModel, int, np.random.Generator], np.ndarray]:
    """:func:`random_configs` as a fixture."""
    return random_configs


@pytest.fixture
def paper_config(repo_root: Path) -> Callable[..., dict[str, Any]]:
    """``paper_config(*overrides)``: config/paper.yaml resolved with ``--set`` overrides."""

    def load(*overrides: str) -> dict[str, Any]:
        return load_config(repo_root / "config" / "paper.yaml", list(overrides))

    return load


@pytest.fixture
def paper_raw(repo_root: Path) -> dict[str, Any]:
    """config/paper.yaml as parsed YAML (before validation), a fresh copy per test."""
    raw = yaml.safe_load((repo_root / "config" / "paper.yaml").read_text())
    return copy.deepcopy(raw)


@pytest.fixture
def write_yaml(tmp_path: Path) -> Callable[[dict[str, Any], str], Path]:
    """``write_yaml(doc, name)``: dump ``doc`` to ``tmp_path/name`` and return the path."""

    def write(doc: dict[str, Any], name: str = "config.yaml") -> Path:
        path = tmp_path / name
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        return path

    return write


def _subprocess_env() -> dict[str, str]:
    """The test's environment with relative PYTHONPATH entries made absolute."""
    env = dict(os.environ)
    if env.get("PYTHONPATH"):
        env["PYTHONPATH"] = os.pathsep.join(
            os.path.abspath(p) for p in env["PYTHONPATH"].split(os.pathsep) if p
        )
    return env


def python_exe() -> str:
    """The venv's interpreter when there is one, else the one running the tests."""
    venv = REPO / ".venv" / "bin" / "python"
    return str(venv) if venv.exists() else sys.executable


@pytest.fixture(scope="session")
def run_cli() -> Callable[..., subprocess.CompletedProcess[str]]:
    """``run_cli(*args)``: run scripts/run_experiment.py in the repository root."""

    def run(*args: str | Path, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
        cmd: Sequence[str] = [python_exe(), str(REPO / "scripts" / "run_experiment.py"),
                              *map(str, args)]
        return subprocess.run(cmd, cwd=REPO, env=_subprocess_env(), capture_output=True,
                              text=True, timeout=timeout, check=False)

    return run


def two_link_raw(urdf: Path) -> dict[str, Any]:
    """A complete experiment for the 2-DOF test arm, as parsed YAML would give it.

    The true arm is 20 % heavier than the model and has viscous friction, so PD plus
    inverse dynamics alone tracks poorly and learning has something to do.
    """
    return {
        "name": "two_link",
        "robot": {
            "urdf": str(urdf),
            "joints": ["shoulder", "elbow"],
            "effort_limit": [10.0, 10.0],
        },
        "trajectory": {
            "kind": "sine",
            "amplitude": [0.6, 0.8],
            "omega": [2.0, 3.0],
            "phase": [0.0, 0.5],
            "offset": [0.3, -0.2],
        },
        "trial": {"duration": 2.0, "rate": 1000.0, "iterations": 4},
        "controller": {"kp": [20.0, 10.0], "kd": [0.5, 0.2], "velocity": "filtered",
                       "velocity_cutoff": 50.0},
        "learning": {"law": "robust", "gamma": 1.0, "q_cutoff": 2.5, "q_order": 2,
                     "feedforward_limit": [10.0, 10.0], "monitor": "none"},
        "plant": {"mass_scale": 1.2, "inertia_scale": 1.2, "viscous": [0.3, 0.15],
                  "coulomb": [0.0, 0.0], "substeps": 4},
        "seed": 7,
    }


@pytest.fixture
def two_link_config(two_link_urdf: Path) -> dict[str, Any]:
    """:func:`two_link_raw` for the test arm (parsed, not yet validated)."""
    return two_link_raw(two_link_urdf)
