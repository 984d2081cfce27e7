"""The run's RMSE tables: the paper's Table 2 only for its scenario, any joint names."""

from __future__ import annotations

import pytest
from conftest import ROOT
from ilc_ros.core.config.schema import load_config
from ilc_ros.recording.summary import is_paper_scenario, rmse_table_lines

UR5 = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
       "wrist_2_joint", "wrist_3_joint"]


@pytest.mark.parametrize("name", ["paper", "model", "hardware"])
def test_eq33_on_the_four_joint_arm_is_the_papers_scenario(name: str) -> None:
    assert is_paper_scenario(load_config(ROOT / "config" / f"{name}.yaml"))


@pytest.mark.parametrize(("key", "value"), [
    ("amplitude", [1.0, 0.7853981633974483, 0.7853981633974483, 1.0471975511965976]),
    ("omega", [0.4, 0.6, 1.5, 2.0]),
    ("phase", [0.0, 0.1, 0.0, 0.0]),
    ("offset", [0.0, 0.0, 0.2, 0.0]),
    ("kind", "csv"),
])
def test_another_trajectory_is_not(key: str, value: object) -> None:
    doc = load_config(ROOT / "config" / "paper.yaml").to_dict()  # as a bag records it
    doc["trajectory"][key] = value
    assert not is_paper_scenario(doc)


def test_another_arm_is_not() -> None:
    cfg = load_config(ROOT / "config" / "paper.yaml")
    assert is_paper_scenario(cfg) and is_paper_scenario(cfg.to_dict())
    doc = cfg.to_dict()
    doc["robot"]["joints"] = UR5
    assert not is_paper_scenario(doc)
    assert not is_paper_scenario({})  # a bag with no configuration claims nothing


def test_a_six_joint_table_has_no_paper_column_and_keeps_its_names_apart() -> None:
    trials = [{"index": k, "rmse": [0.01 / (k + 1) ** 2] * 6} for k in range(4)]
    lines = rmse_table_lines(UR5, trials, paper=False)
    text = "\n".join(lines)
    assert lines[0] == "RMSE [rad], trial 0 and trial 3:"
    assert "paper" not in text and "nan" not in text
    rows = [ln.split() for ln in lines[2:]]
    assert [r[0] for r in rows] == UR5
    assert all(r[1:] == ["0.01000", "0.00063", "16.0x"] for r in rows), rows


def test_the_papers_scenario_is_compared_with_table_2() -> None:
    trials = [{"index": k, "rmse": [0.01] * 4} for k in range(11)]
    lines = rmse_table_lines([f"joint{j}" for j in range(1, 5)], trials, paper=True)
    assert lines[0] == "RMSE [rad] against the paper's Table 2:"
    assert "paper before" in lines[1] and lines[2].split()[:2] == ["joint1", "0.0145"]
