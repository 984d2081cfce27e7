"""System tier: isolation of concurrent experiments, and a soak of many trials."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import PYTHON, ROOT, RUNNER, processes_mentioning

pytestmark = [pytest.mark.graph, pytest.mark.slow]  # each test > ~20 s

PAPER = str(ROOT / "config" / "paper.yaml")


def _start(out: Path, iterations: int, duration: float, env: dict[str, str],
           *extra: str) -> subprocess.Popen[str]:
    # No --domain-id: each runner picks and locks its own free ROS_DOMAIN_ID.
    return subprocess.Popen(
        [PYTHON, str(RUNNER), "--mode", "lockstep", "--config", PAPER, "--iterations",
         str(iterations), "--duration", str(duration), "--out", str(out), "--no-record",
         *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)


def _trials(out: Path) -> list[dict]:
    return json.loads((out / "summary.json").read_text())["trials"]


def test_two_concurrent_experiments_do_not_hear_each_other(tmp_path: Path,
                                                           ros_graph: dict[str, str]) -> None:
    env = {k: v for k, v in ros_graph.items() if k != "ROS_DOMAIN_ID"}
    alone = tmp_path / "alone"
    p = _start(alone, 2, 1.0, env, "--processes", "composed")
    assert p.wait(timeout=300) == 0, p.communicate()
    a, b = tmp_path / "a", tmp_path / "b"
    # b learns with another gain, so any cross-talk between the two would show in a.
    pa = _start(a, 2, 1.0, env, "--processes", "separate")
    pb = _start(b, 2, 1.0, env, "--processes", "composed", "--set", "learning.gamma=0.6")
    out_a, out_b = pa.communicate(timeout=600), pb.communicate(timeout=600)
    assert pa.returncode == 0, out_a
    assert pb.returncode == 0, out_b
    dom_a = [ln for ln in out_a[0].splitlines() if "ROS_DOMAIN_ID" in ln]
    dom_b = [ln for ln in out_b[0].splitlines() if "ROS_DOMAIN_ID" in ln]
    assert dom_a and dom_b and dom_a != dom_b
    assert [t["rmse"] for t in _trials(a)] == [t["rmse"] for t in _trials(alone)]
    assert [t["rmse"] for t in _trials(b)] != [t["rmse"] for t in _trials(a)]


def _rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def test_soak_100_trials_memory_flat_and_nothing_left(tmp_path: Path,
                                                      ros_graph: dict[str, str]) -> None:
    out = tmp_path / "soak"
    proc = _start(out, 99, 2.0, ros_graph, "--processes", "separate")
    rss: dict[int, dict[str, int]] = {}
    try:
        while proc.poll() is None:
            try:
                done = len(_trials(out))
            except (OSError, ValueError, KeyError):
                done = 0
            for mark in (10, 99):
                if done >= mark and mark not in rss:
                    rss[mark] = {cmd.split()[1].rsplit("/", 1)[-1]: _rss_kib(pid)
                                 for pid, cmd in processes_mentioning(str(out))
                                 if "run_experiment" not in cmd}
            time.sleep(0.2)
        _, stderr = proc.communicate()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr[-2000:]
    assert len(_trials(out)) == 100
    assert set(rss) == {10, 99}, rss
    for name, early in rss[10].items():
        late = rss[99].get(name, 0)
        assert late < 1.10 * early, f"{name}: RSS {early} KiB at trial 10, {late} at 99"
    rm = np.array([t["rmse"] for t in _trials(out)])
    assert np.all(np.isfinite(rm))
    assert not processes_mentioning(str(out))
    assert not [f for f in Path("/dev/shm").iterdir() if "fastrtps" in f.name
                and f.stat().st_mtime > proc_start_time(out)], "shared memory left behind"


def proc_start_time(out: Path) -> float:
    """When the run directory was made (files older than that are not ours)."""
    return (out / "params.yaml").stat().st_mtime - 5
