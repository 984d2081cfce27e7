"""The package builds with colcon (ament_python) and its installed executables run."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

pytestmark = [pytest.mark.graph, pytest.mark.slow]  # each test > ~20 s


def test_colcon_build_and_run_installed_executable(tmp_path: Path,
                                                   ros_graph: dict[str, str]) -> None:
    colcon = Path(sys.executable).parent / "colcon"
    if not colcon.exists():
        colcon = Path(shutil.which("colcon") or "colcon")
    env = dict(ros_graph)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    res = subprocess.run(
        [str(colcon), "build", "--base-paths", str(ROOT / "ilc_ros"), "--build-base",
         str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
        cwd=tmp_path, capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    lib = tmp_path / "install" / "ilc_ros" / "lib"
    exe = lib / "ilc_ros" / "pd_controller_node"
    assert exe.is_file(), sorted(p.name for p in (lib / "ilc_ros").iterdir())
    site = next(lib.glob("python3*/site-packages"))
    assert (site / "ilc_ros" / "core" / "control" / "controllers.py").is_file()
    share = tmp_path / "install" / "ilc_ros" / "share" / "ilc_ros"
    assert (share / "package.xml").is_file() and (share / "urdf").is_dir()
    env["PYTHONPATH"] = str(site)
    who = subprocess.run([sys.executable, "-c", "import ilc_ros; print(ilc_ros.__file__)"],
                         capture_output=True, text=True, env=env, timeout=60)
    assert who.stdout.strip().startswith(str(site)), who.stdout + who.stderr
    # A bad parameter proves the installed node starts, parses and validates.
    run = subprocess.run([str(exe), "--ros-args", "-p", "mode:=bogus"], capture_output=True,
                         text=True, env=env, timeout=60)
    assert run.returncode == 2, run.stdout + run.stderr
    assert "mode='bogus'" in run.stdout + run.stderr
