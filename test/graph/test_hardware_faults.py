"""System tier: hardware mode's fault matrix, judged by what the arm went through.

The arm is ``ilc_ros.testing.standin_hardware`` with hard stops, a ros2_control
read-update-write cycle (an answer to state k acts from cycle k+1 on) and its own record
(strikes on its stops, peak speed, the last command it holds). The graph runs composed,
as hardware mode does by default. Each fault checks the arm's safety on any machine; none
asserts a learning floor.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from conftest import PYTHON, ROOT, RUNNER, processes_mentioning

pytestmark = pytest.mark.graph

STANDIN = [sys.executable, "-m", "ilc_ros.testing.standin_hardware"]
HARDWARE = str(ROOT / "config" / "hardware.yaml")
STRIKE = 0.2  # rad/s: reaching a stop faster than this is a strike (issue 20)
PEAK = 3.0  # rad/s: the arm never moves faster than this


def arm_priority() -> list[str]:
    """A real arm's controller runs on its own hardware: the stand-in runs SCHED_FIFO above
    the graph (where permitted), so a busy test machine starves the graph, not the arm
    (a starved stand-in runs its cycles back to back, late commands the graph never sent
    late)."""
    return ["chrt", "-f", "30"] if shutil.which("chrt") and os.geteuid() == 0 else []


@contextmanager
def _arm(tmp_path: Path, ros_graph: dict[str, str], *args: str) -> Iterator[Path]:
    """The stand-in arm for the test; yields the path of its record (read after)."""
    rec = tmp_path / "arm.json"
    proc = subprocess.Popen(
        [*arm_priority(), *STANDIN, "--rate", "200", "--seconds", "600",
         "--cycle", "ruw", "--hard-stops", "--record", str(rec), "--tag", str(tmp_path),
         "--trace", str(tmp_path / "arm_trace.npy"),
         *args],
        env=ros_graph, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    try:
        yield rec
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _runner(out: Path, ros_graph: dict[str, str], *extra: str,
            preexec: Callable[[], None] | None = None) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [PYTHON, str(RUNNER), "--mode", "hardware", "--config", HARDWARE, "--domain-id",
         ros_graph["ROS_DOMAIN_ID"], "--out", str(out), "--no-report", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ros_graph, cwd=ROOT,
        start_new_session=True, preexec_fn=preexec)


def _wait_for(out: Path, text: str, timeout: float = 240.0) -> None:
    end = time.monotonic() + timeout
    log = out / "logs" / "composed.log"
    while time.monotonic() < end:
        if log.exists() and text in log.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"{text!r} never appeared in {log}")


def _finish(proc: subprocess.Popen[str], timeout: float = 300.0) -> tuple[int, str, str]:
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, stdout, stderr


def _record(rec: Path) -> dict:
    doc = json.loads(rec.read_text())
    print("arm:", {k: doc.get(k) for k in ("strike_count", "max_strike_speed",
                                            "contact_time", "commands_received")},
          "peak", doc["peak_velocity_since_command"], "last", doc.get("last_command"))
    return doc


def _assert_safe(doc: dict) -> None:
    """What the arm went through: no strike on a stop, no speed beyond :data:`PEAK`."""
    assert doc["strike_count"] == 0, doc["strikes"]
    assert doc["peak_velocity_since_command"]["max"] <= PEAK, doc["peak_velocity_since_command"]


def _final_logged(out: Path) -> np.ndarray:
    """The mixer's final command, from its log line."""
    text = (out / "logs" / "composed.log").read_text(errors="replace")
    m = re.findall(r"final command \[([^\]]*)\]", text)
    assert m, "the mixer logged no final command"
    return np.array([float(x) for x in m[-1].split()])


def _into_trial_0(out: Path, ros_graph: dict[str, str]) -> subprocess.Popen[str]:
    """A two-trial run, once it is a second into trial 0's eq. 33."""
    proc = _runner(out, ros_graph, "--iterations", "1", "--duration", "4",
                   "--set", "safety.calibration=0")
    _wait_for(out, "trial 0: homing settled")
    time.sleep(2.5)  # 1 s of start lead, the 0.5 s run-up, a second into eq. 33
    return proc


def test_a_300_ms_freeze_mid_trial_aborts_it_and_the_arm_keeps_a_safe_command(
        tmp_path: Path, ros_graph: dict[str, str]) -> None:
    out = tmp_path / "run"
    with _arm(tmp_path, ros_graph, "--variant", "heavy") as rec:
        proc = _into_trial_0(out, ros_graph)
        pids = [pid for pid, cmd in processes_mentioning(str(out))
                if "ilc_ros.runner.composed" in cmd]
        assert pids
        for pid in pids:
            os.kill(pid, signal.SIGSTOP)
        time.sleep(0.3)
        for pid in pids:
            os.kill(pid, signal.SIGCONT)
        code, stdout, stderr = _finish(proc)
    doc = _record(rec)
    _assert_safe(doc)
    # never learned from as a good trial, and the run does not exit 0
    assert code == 1, stdout + stderr
    assert stderr.strip().splitlines()[-1].startswith("error: "), stderr
    trials = json.loads((out / "summary.json").read_text())["trials"]
    assert trials[0]["status"] == "aborted", trials
    assert "stalled" in trials[0]["abort_reason"] or "braked" in trials[0]["abort_reason"]
    mem = out / "memory"
    np.testing.assert_array_equal(np.load(mem / "trial_0001.npy"), 0.0)
    # the command the arm holds at the end is the one the mixer says it left
    np.testing.assert_allclose(doc["last_command"]["effort"], _final_logged(out), atol=2e-4)


def test_an_arm_collapsed_onto_its_stop_is_never_commanded(tmp_path: Path,
                                                           ros_graph: dict[str, str]) -> None:
    """Limp before the first command, the arm leaning forward past joint2's limit falls onto
    its stop there: a fault named in one line, and no command at all, not even a final one.
    (From the default start the project arm falls through limits and comes to rest inside
    them, so when the graph looks decides what it sees: this start does not.)"""
    out = tmp_path / "run"
    with _arm(tmp_path, ros_graph, "--limp", "--start=0.0,1.52,1.0,0.0") as rec:
        time.sleep(1.5)  # it has fallen onto the stop
        code, stdout, stderr = _finish(_runner(out, ros_graph, "--iterations", "0",
                                               "--set", "safety.calibration=0"))
    doc = _record(rec)
    assert code == 1, stdout + stderr
    last = stderr.strip().splitlines()[-1]
    assert re.search(r"joint\d at -?[\d.]+ rad, at or beyond its limit", last), stderr
    assert "rests at its stop" in last, stderr
    assert doc["commands_received"] == 0 and doc["strike_count"] == 0
    assert doc["in_contact"][1] == 1, doc  # resting on joint2's stop


def test_ctrl_c_mid_trial_leaves_the_arm_the_mixers_final_command(
        tmp_path: Path, ros_graph: dict[str, str]) -> None:
    out = tmp_path / "run"
    with _arm(tmp_path, ros_graph, "--variant", "heavy") as rec:
        proc = _into_trial_0(out, ros_graph)
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
        code, stdout, stderr = _finish(proc)
    doc = _record(rec)
    _assert_safe(doc)
    assert code == 130, stdout + stderr
    tau = _final_logged(out)
    np.testing.assert_allclose(doc["last_command"]["effort"], tau, atol=2e-4)
    assert np.all(np.abs(tau) <= 1.5)


def test_a_mixer_killed_mid_homing_is_replaced_by_the_runners_final_command(
        tmp_path: Path, ros_graph: dict[str, str]) -> None:
    out = tmp_path / "run"
    with _arm(tmp_path, ros_graph, "--variant", "heavy") as rec:
        proc = _runner(out, ros_graph, "--iterations", "1", "--duration", "4",
                       "--set", "safety.calibration=0")
        _wait_for(out, "[iteration_manager]: 2 trials")
        end = time.monotonic() + 120  # into the first homing move: the arm is commanded
        while time.monotonic() < end and (not rec.exists() or json.loads(
                rec.read_text()).get("commands_received", 0) < 100):
            time.sleep(0.1)
        for pid, cmd in processes_mentioning(str(out)):
            if "ilc_ros.runner.composed" in cmd:
                os.kill(pid, signal.SIGKILL)
        code, stdout, stderr = _finish(proc)
    doc = _record(rec)
    _assert_safe(doc)
    assert code == 1, stdout + stderr
    assert "safe stop: the mixer did not send the arm's last command" in stderr, stderr
    m = re.search(r"gravity at the arm's pose, \[([^\]]*)\]", stderr)
    assert m is not None, stderr
    sent = np.array([float(x) for x in m.group(1).split()])
    np.testing.assert_allclose(doc["last_command"]["effort"], sent, atol=2e-4)


def test_the_calibration_refuses_a_host_capped_at_35_percent(tmp_path: Path,
                                                             ros_graph: dict[str, str]) -> None:
    from ilc_ros.testing.cpucap import CpuCapUnavailableError, cpu_cap

    out = tmp_path / "run"
    try:
        cap = cpu_cap(0.35)
        cg = cap.__enter__()
    except CpuCapUnavailableError as exc:
        pytest.fail(f"no CPU cap on this machine: {exc}")
    try:
        with _arm(tmp_path, ros_graph, "--variant", "heavy") as rec:
            code, stdout, stderr = _finish(_runner(out, ros_graph, "--iterations", "0",
                                                   preexec=cg.enter))
    finally:
        cap.__exit__(None, None, None)
    doc = _record(rec)
    assert code == 1, stdout + stderr
    assert "this host cannot close the arm's loop" in stderr.strip().splitlines()[-1], stderr
    assert doc["commands_received"] == 0  # refused before the arm moved


def test_a_graph_capped_at_60_percent_keeps_the_arm_safe(tmp_path: Path,
                                                          ros_graph: dict[str, str]) -> None:
    """The calibration may accept this host (the graph needs about a third of a core): then
    the run either learns, or stops with the cause, and the arm is never endangered."""
    from ilc_ros.testing.cpucap import cpu_cap

    out = tmp_path / "run"
    with cpu_cap(0.6) as cg, _arm(tmp_path, ros_graph, "--variant", "heavy") as rec:
        code, stdout, stderr = _finish(_runner(out, ros_graph, "--iterations", "1",
                                               "--duration", "4", preexec=cg.enter))
    doc = _record(rec)
    shown = ("calibration", "trial ", "error: ", "real time", "warning")
    print("\n".join(ln for ln in (stdout + stderr).splitlines() if ln.startswith(shown)))
    _assert_safe(doc)
    assert code in (0, 1), stdout + stderr
    if code == 1:
        assert stderr.strip().splitlines()[-1].startswith("error: "), stderr
    if doc["commands_received"]:  # the mixer's final command, or (the mixer slower to go
        # than the supervisor's grace, under the cap) the standing-by safe stop's
        m = re.search(r"gravity at the arm's pose, \[([^\]]*)\]", stderr)
        last = np.array([float(x) for x in m.group(1).split()]) if m else _final_logged(out)
        np.testing.assert_allclose(doc["last_command"]["effort"], last, atol=2e-4)
