"""Acceptance tests of ``scripts/sweep.py`` against real Dask clusters.

* A scheduler and two workers started separately, as processes, with the ``dask
  scheduler`` and ``dask worker`` command lines (on 127.0.0.1 only, torn down after):
  a 2 x 2 grid gives 4 rows of finite figures from both workers and a ``best.yaml`` the
  runner runs to the same figures; a sweep SIGKILLed halfway and started again runs
  exactly the rows that were not on disk, and the workers, which outlive it, do not
  parse the URDF again.
* The embedded LocalCluster: a failing point is recorded with its reason and the sweep
  goes on; a killed sweep leaves no worker process behind.
* Bad input exits 2 with one line before any cluster exists.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PYTHON = sys.executable
SWEEP = REPO / "scripts" / "sweep.py"
RUNNER = REPO / "scripts" / "run_experiment.py"
PAPER = REPO / "config" / "paper.yaml"
SHORT = ["--config", str(PAPER), "--iterations", "2", "--duration", "2", "--no-plots"]
ROW = re.compile(r"^\[\s*\d+/\d+\] (\w+) seed (\d+) ", re.M)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _sweep(args: list[str], timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PYTHON, str(SWEEP), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    """End a process group this test started: SIGTERM, then SIGKILL after 10 s."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


def _children(pid: int) -> list[int]:
    """Live processes whose parent is ``pid``."""
    out = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                stat = (proc / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(proc.name))
    return out


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """``dask scheduler`` and two ``dask worker`` processes (one thread each) on
    127.0.0.1; yields the scheduler's address."""
    from distributed import Client

    root = tmp_path_factory.mktemp("dask")
    sched_file = root / "scheduler.json"
    procs = []
    log = open(root / "cluster.log", "wb")
    try:
        procs.append(subprocess.Popen(
            [PYTHON, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
             "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
            stdout=log, stderr=log, start_new_session=True))
        end = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < end:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for i in range(2):
            procs.append(subprocess.Popen(
                [PYTHON, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                 "--nworkers", "1", "--host", "127.0.0.1", "--no-dashboard",
                 "--name", f"w{i}", "--local-directory", str(root / f"w{i}")],
                stdout=log, stderr=log, start_new_session=True))
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
        assert address.startswith("tcp://127.0.0.1:")
        yield address
    finally:
        for proc in reversed(procs):
            _stop(proc)
        log.close()
        assert all(p.poll() is not None for p in procs)


@pytest.mark.slow
def test_grid_on_a_separate_cluster_and_its_best_yaml(cluster: str, tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    res = _sweep([*SHORT, "--scheduler", cluster, "--out", str(out),
                  "--param", "controller.kp=4,8", "--param", "learning.gamma=0.3,0.6"])
    assert res.returncode == 0, res.stderr
    rows = _rows(out / "results.csv")
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"}
    rmse_cols = [c for c in rows[0] if c.startswith("rmse_t")]
    assert len(rmse_cols) == 3 * 4  # trials 0..2, 4 joints
    assert all(math.isfinite(float(r[c])) and float(r[c]) > 0 for r in rows for c in rmse_cols)
    assert {(r["controller.kp"], r["learning.gamma"]) for r in rows} == \
        {("4", "0.3"), ("4", "0.6"), ("8", "0.3"), ("8", "0.6")}
    assert len({r["worker"] for r in rows}) == 2, "both workers should have run rows"
    assert "4 points: 4 ok, 0 failed" in res.stdout
    best = min(rows, key=lambda r: float(r["objective"]))
    # best.yaml, as it is: the runner runs it, and to the best row's figures.
    run = subprocess.run([PYTHON, str(RUNNER), "--config", str(out / "best.yaml"),
                          "--mode", "offline", "--out", str(tmp_path / "run")],
                         capture_output=True, text=True, timeout=120, cwd=REPO)
    assert run.returncode == 0, run.stderr
    trials = json.loads((tmp_path / "run" / "summary.json").read_text())["trials"]
    assert len(trials) == 3
    for k, t in enumerate(trials):
        want = [float(best[f"rmse_t{k}_joint{j}"]) for j in range(1, 5)]
        assert t["rmse"] == pytest.approx(want, rel=1e-9)
    short = subprocess.run([PYTHON, str(RUNNER), "--config", str(out / "best.yaml"),
                            "--mode", "offline", "--iterations", "1", "--duration", "1",
                            "--out", str(tmp_path / "run1")],
                           capture_output=True, text=True, timeout=120, cwd=REPO)
    assert short.returncode == 0, short.stderr


@pytest.mark.slow
def test_killed_sweep_resumes_without_rerunning_rows(cluster: str, tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    args = [*SHORT, "--scheduler", cluster, "--out", str(out),
            "--param", "controller.kp=4,6,8,10", "--param", "learning.gamma=0.3,0.6"]
    log = open(tmp_path / "first.log", "w")
    first = subprocess.Popen([PYTHON, str(SWEEP), *args], stdout=log, stderr=log, cwd=REPO)
    csv_path = out / "results.csv"
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end and first.poll() is None:
            if csv_path.exists() and len(csv_path.read_bytes().splitlines()) >= 3:
                break  # header + 2 rows
            time.sleep(0.02)
        assert first.poll() is None, "the sweep ended before it could be killed"
        first.send_signal(signal.SIGKILL)
        first.wait(10)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
        log.close()
    before = {(r["point_id"], int(r["seed"])) for r in _rows(csv_path)}
    assert 2 <= len(before) < 8, f"{len(before)} rows on disk when killed"
    again = _sweep(args)
    assert again.returncode == 0, again.stderr
    ran = {(pid, int(seed)) for pid, seed in ROW.findall(again.stdout)}
    assert f"{len(before)} rows already in results.csv, {8 - len(before)} rows to run" \
        in again.stdout
    assert not ran & before, "a row on disk ran again"
    rows = _rows(csv_path)
    keys = [(r["point_id"], int(r["seed"])) for r in rows]
    assert len(keys) == 8 == len(set(keys)) and set(keys) == before | ran
    assert all(r["status"] == "ok" for r in rows)
    # The workers outlived the first sweep: their model cache did too.
    assert "0 model builds" in again.stdout


@pytest.mark.slow
def test_embedded_failing_point_recorded_and_kill_leaves_no_worker(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    res = _sweep([*SHORT, "--workers", "2", "--out", str(out),
                  "--param", "safety.max_tracking_error=0.5,1e-5"])
    assert res.returncode == 0, res.stderr
    rows = {r["safety.max_tracking_error"]: r for r in _rows(out / "results.csv")}
    assert rows["0.5"]["status"] == "ok"
    bad = rows["1.0e-05"]
    assert bad["status"] == "failed" and "trial 0 aborted at sample" in bad["reason"]
    assert "tracking error" in bad["reason"] and bad["objective"] == ""
    assert "2 points: 1 ok, 1 failed" in res.stdout
    assert (out / "best.yaml").exists()
    # A killed embedded sweep takes its LocalCluster's workers with it.
    proc = subprocess.Popen([PYTHON, str(SWEEP), *SHORT, "--workers", "2",
                             "--out", str(tmp_path / "killed"), "--param",
                             "controller.kp=2:10:9"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, cwd=REPO, start_new_session=True)
    try:
        end = time.monotonic() + 120
        kids: list[int] = []
        while time.monotonic() < end and len(kids) < 2:
            kids = _children(proc.pid)
            time.sleep(0.1)
        assert len(kids) >= 2, "the LocalCluster's workers never started"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        end = time.monotonic() + 30
        while time.monotonic() < end and any(Path(f"/proc/{k}").exists() for k in kids):
            time.sleep(0.2)
        left = [k for k in kids if Path(f"/proc/{k}").exists()]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    for k in left:  # clean up before failing
        os.kill(k, signal.SIGKILL)
    assert not left, f"workers outlived their killed sweep: {left}"


@pytest.mark.parametrize(("extra", "needle"), [
    (["--param", "learning.gamma=0.3,bogus"], "learning.gamma='bogus': expected a number"),
    (["--param", "learning.gamma=-1,1"], "learning.gamma=-1: must be > 0.0"),
    (["--param", "controller.kq=1"], "controller.kq='1': unknown key"),
    (["--param", "learning.gamma="], "learning.gamma='': empty grid"),
    (["--scheduler", "localhost:8786"], "--scheduler='localhost:8786'"),
    (["--objective", "worst@7"], "--objective='worst@7'"),
])
def test_bad_input_exits_2_before_any_task(tmp_path: Path, extra: list[str],
                                          needle: str) -> None:
    res = _sweep([*SHORT, "--out", str(tmp_path / "s"), *extra], timeout=60)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and needle in res.stderr, res.stderr
    assert not (tmp_path / "s").exists()  # nothing written, no cluster started


@pytest.mark.slow
def test_optuna_search_keeps_its_study_and_resumes(tmp_path: Path) -> None:
    import optuna

    out = tmp_path / "search"
    args = [*SHORT, "--workers", "1", "--out", str(out), "--search", "optuna",
            "--param", "learning.gamma=0.1:1.2", "--param", "controller.kp=4,8",
            "--objective", "trials@0.01"]
    first = _sweep([*args, "--n", "3"])
    assert first.returncode == 0, first.stderr
    assert len(_rows(out / "results.csv")) == 3
    again = _sweep([*args, "--n", "5"])
    assert again.returncode == 0, again.stderr
    assert "3 rows already in results.csv, 2 rows to run" in again.stdout
    assert len(ROW.findall(again.stdout)) == 2
    rows = _rows(out / "results.csv")
    assert len({r["point_id"] for r in rows}) == 5
    storage = f"sqlite:///{out / 'optuna.db'}"
    (name,) = optuna.get_all_study_names(storage)
    study = optuna.load_study(study_name=name, storage=storage)
    assert [t.state.name for t in study.trials] == ["COMPLETE"] * 5
    # The study's values are the rows' objectives: trials to reach 0.01 rad, 0..3.
    assert {t.value for t in study.trials} <= {0.0, 1.0, 2.0, 3.0}
    assert (out / "best.yaml").exists()
