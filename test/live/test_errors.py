"""Bad input to the live view and to view_run.py: one line naming the flag, exit 2."""

from __future__ import annotations

import socket
import subprocess
from pathlib import Path

from conftest import PYTHON, ROOT, RUNNER, processes_mentioning

PAPER = str(ROOT / "config" / "paper.yaml")
VIEW_RUN = ROOT / "scripts" / "view_run.py"


def test_port_in_use_is_refused_before_any_node(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        out = tmp_path / "run"
        res = subprocess.run([PYTHON, str(RUNNER), "--config", PAPER, "--out", str(out),
                              "--live", f"127.0.0.1:{port}"], capture_output=True, text=True,
                             cwd=ROOT, timeout=120)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "--live" in lines[0] and str(port) in lines[0], res.stderr
    assert "in use" in lines[0]
    assert not out.exists()  # nothing started, nothing written
    assert not processes_mentioning(str(out))


def test_view_run_refuses_a_directory_without_a_run(tmp_path: Path) -> None:
    res = subprocess.run([PYTHON, str(VIEW_RUN), str(tmp_path)], capture_output=True,
                         text=True, cwd=ROOT, timeout=60)
    assert res.returncode == 2 and "RUN_DIR" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_bad_live_address_and_offline_mode(tmp_path: Path) -> None:
    for extra, needle in ((["--live", "127.0.0.1:http"], "HOST:PORT"),
                          (["--live", "127.0.0.1:70000"], "0..65535"),
                          (["--mode", "offline", "--live"], "offline")):
        res = subprocess.run([PYTHON, str(RUNNER), "--config", PAPER, "--out",
                              str(tmp_path / "run"), *extra], capture_output=True, text=True,
                             cwd=ROOT, timeout=120)
        assert res.returncode == 2, res.stderr
        assert res.stderr.count("\n") == 1 and "--live" in res.stderr and needle in res.stderr
