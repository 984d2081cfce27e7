"""The report: RMSE from the bags alone, tables, CSV, PNGs, the command line."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ilc_ros.core.metrics import rmse
from ilc_ros.recording import BagError, TrialBagWriter, rmse_from_bag
from ilc_ros.report.run_report import main, make_report
from ilc_ros.testing import synth
from matplotlib.image import imread

from .conftest import bag_of

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def report(run: tuple[Path, list[synth.Trial]], tmp_path_factory: pytest.TempPathFactory
           ) -> tuple[Path, list[synth.Trial], list[Path], list[str]]:
    run_dir, trials = run
    copy = tmp_path_factory.mktemp("report") / "run"
    shutil.copytree(run_dir, copy)
    lines: list[str] = []
    paths = make_report(copy, echo=lines.append)
    return copy, trials, paths, lines


def test_files(report: tuple[Path, list[synth.Trial], list[Path], list[str]]) -> None:
    run_dir, _, paths, _ = report
    assert [p.name for p in paths] == ["rmse.csv", "fig3_tracking.png", "fig4_rmse.png",
                                       "feedforward.png"]
    for p in paths:
        assert p.parent == run_dir / "report" and p.stat().st_size > 0
    for p in paths[1:]:
        img = imread(p)
        assert img.ndim == 3 and img.shape[0] > 400 and img.shape[1] > 800
        assert float(np.std(img[..., :3])) > 0.01  # not blank


def test_csv_holds_the_bag_rmse(report: tuple[Path, list[synth.Trial], list[Path],
                                               list[str]]) -> None:
    run_dir, trials, paths, _ = report
    with paths[0].open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["trial"]) for r in rows] == [0, 1, 2]
    for r, tr in zip(rows, trials, strict=True):
        got = np.array([float(r[f"rmse_{j}_rad"]) for j in synth.JOINTS])
        assert np.array_equal(got, rmse(tr.q_des, tr.q_true))  # repr() round-trips exactly
        assert np.array_equal(got, rmse_from_bag(bag_of(run_dir, tr.index)))
        assert r["bag_status"] == "complete"
    assert rows[0]["q_source"] == "/sim/true_trajectory"


def test_printed_tables(report: tuple[Path, list[synth.Trial], list[Path], list[str]]) -> None:
    _, trials, _, lines = report
    text = "\n".join(lines)
    # the synthetic run follows no eq. 33: no paper column, trial 0 against the last
    assert "paper" not in text and "nan" not in text
    assert "RMSE [rad], trial 0 and trial 2:" in text
    r0 = rmse(trials[0].q_des, trials[0].q_true)
    assert f"{r0[2]:.6f}" in text and f"{r0[2]:.4f}" in text
    assert "summary.json" not in text  # there is none: nothing was compared


def test_summary_json_is_only_compared(run: tuple[Path, list[synth.Trial]],
                                       tmp_path: Path) -> None:
    """The RMSE comes from the bags; a present summary.json is checked against them."""
    run_dir, trials = run
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    doc = {"trials": [{"index": tr.index, "rmse": [float(x) for x in
                                                   rmse(tr.q_des, tr.q_true) + 1.0]}
                      for tr in trials]}
    (copy / "summary.json").write_text(json.dumps(doc))
    lines: list[str] = []
    make_report(copy, tmp_path / "out", echo=lines.append)
    with (tmp_path / "out" / "rmse.csv").open() as fh:
        first = next(csv.DictReader(fh))
    assert float(first["rmse_joint1_rad"]) == rmse(trials[0].q_des, trials[0].q_true)[0]
    assert any("max |bag - summary| = 1 rad" in ln for ln in lines)


def test_unreadable_bags_are_listed(run: tuple[Path, list[synth.Trial]], tmp_path: Path) -> None:
    run_dir, _ = run
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    bag = copy / "bags" / "trial_0003"
    w = TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=3)
    w._file.close_unfinished()  # killed
    lines: list[str] = []
    paths = make_report(copy, echo=lines.append)
    assert any("skipped (interrupted" in ln for ln in lines)
    with paths[0].open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows[-1]["trial"] == "3" and rows[-1]["rmse_joint1_rad"] == ""


def test_no_bags(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="no trial bags"):
        make_report(tmp_path, echo=None)


def test_main(run: tuple[Path, list[synth.Trial]], tmp_path: Path,
              capsys: pytest.CaptureFixture[str]) -> None:
    run_dir, _ = run
    assert main([str(run_dir), "--out", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "fig4_rmse.png").is_file()
    assert "RMSE [rad], trial 0 and trial 2:" in capsys.readouterr().out
    assert main([str(tmp_path / "missing")]) == 2
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty")]) == 1
    assert "no trial bags" in capsys.readouterr().err


def test_script_wrapper() -> None:
    env = dict(os.environ)  # the installed package, as a user runs it
    out = subprocess.run([sys.executable, str(REPO / "scripts" / "report.py"), "--help"],
                         check=True, capture_output=True, text=True, env=env, timeout=60)
    assert "RUN_DIR" in out.stdout and "--out" in out.stdout
