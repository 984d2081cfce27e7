"""System tier: the safety envelope, dead controllers in real time, and a fuzzed graph.

ISSUE #5: an aborted trial is held and never updates the memory; a controller killed
mid-trial is noticed within 20 ms, the arm held, the trial aborted and the node named;
10,000+ malformed messages on the command and state topics change nothing finite.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, fast_machine, run_and_kill, run_runner

pytestmark = pytest.mark.graph

PAPER = str(ROOT / "config" / "paper.yaml")
FUZZER = [sys.executable, "-m", "ilc_ros.testing.fuzzer"]
SOURCE = {"id_controller_node": "/ilc/effort/inverse_dynamics",
          "pd_controller_node": "/ilc/effort/feedback",
          "ilc_controller_node": "/ilc/effort/learning"}
# gamma 20 over-corrects: trial 1 leaves a 0.1 rad envelope part-way
UNSTABLE = ["--set", "learning.gamma=20.0", "--set", "safety.max_tracking_error=[0.1,0.1,0.1,0.1]"]


def _trials(out: Path) -> list[dict]:
    return json.loads((out / "summary.json").read_text())["trials"]


def test_envelope_abort_in_lockstep_equals_offline(tmp_path: Path,
                                                   ros_graph: dict[str, str]) -> None:
    common = ["--config", PAPER, "--iterations", "2", "--duration", "0.5", "--no-report",
              *UNSTABLE]
    off = run_runner(["--mode", "offline", *common, "--out", str(tmp_path / "off")])
    # a run with an aborted trial never exits 0, and its last line is the first cause
    assert off.returncode == 1, off.stderr
    assert off.stderr.strip().splitlines()[-1].startswith("error: trial 1 aborted")
    res = run_runner(["--mode", "lockstep", "--processes", "composed", *common,
                      "--out", str(tmp_path / "ls"), "--no-record"], env=ros_graph)
    assert res.returncode == 1, res.stdout + res.stderr
    assert "tracking error" in res.stderr.strip().splitlines()[-1]
    a, b = _trials(tmp_path / "off"), _trials(tmp_path / "ls")
    assert [t["status"] for t in b] == ["learning", "aborted", "aborted"]
    assert [t["status"] for t in a] == [t["status"] for t in b]
    assert [t["samples"] for t in a] == [t["samples"] for t in b]
    assert b[1]["samples"] < 500 and "tracking error" in b[1]["abort_reason"]
    np.testing.assert_array_equal([t["rmse"] for t in a], [t["rmse"] for t in b])
    # never learned from: trial 2 plays trial 1's memory
    mem = tmp_path / "ls" / "memory"
    np.testing.assert_array_equal(np.load(mem / "trial_0002.npy"),
                                  np.load(mem / "trial_0001.npy"))


@pytest.mark.wallclock
def test_envelope_abort_in_realtime_holds_the_arm(tmp_path: Path,
                                                  ros_graph: dict[str, str]) -> None:
    out = tmp_path / "rt"
    res = run_runner(["--mode", "realtime", "--processes", "composed", "--config", PAPER,
                      "--iterations", "1", "--duration", "2", "--out", str(out),
                      "--no-record", "--set", "safety.max_tracking_error=[4e-3,4e-3,4e-3,4e-3]"],
                     env=ros_graph)
    assert res.returncode == 1, res.stdout + res.stderr  # an aborted trial: never exit 0
    assert "aborted" in res.stderr.strip().splitlines()[-1]
    trials = _trials(out)
    assert [t["status"] for t in trials] == ["aborted", "aborted"]
    assert all(t["samples"] < 2000 for t in trials)
    for k in range(2):  # never updated
        assert not np.load(out / "memory" / f"trial_{k:04d}.npy").any()
    log = (out / "logs" / "composed.log").read_text()
    assert "holding the arm (PD plus gravity): trial 0 aborted" in log


@pytest.mark.wallclock
@pytest.mark.slow
@pytest.mark.parametrize("victim", sorted(SOURCE))
def test_controller_killed_in_realtime_is_held_aborted_and_named(
        victim: str, tmp_path: Path, ros_graph: dict[str, str]) -> None:
    out = tmp_path / "run"
    # trial 1 starts 0.5 s after its memory is stored: kill it early in that trial
    res = run_and_kill(["--mode", "realtime", "--processes", "separate", "--config", PAPER,
                        "--iterations", "3", "--duration", "6", "--out", str(out),
                        "--no-record", "--no-report"], ros_graph, out, victim,
                       (out / "memory" / "trial_0001.npy").exists, delay=1.0)
    assert res.returncode == 1, res.stdout + res.stderr
    assert f"node {victim} was killed by signal 9" in res.stderr
    # The trial the kill fell in is the last one scored. (On this loaded 2-core machine
    # the separate layout can stall one process for 15 ms now and then; the watchdog
    # rightly aborts such a trial too, so earlier trials are not asserted on.)
    last = _trials(out)[-1]
    k, reason = last["index"], last.get("abort_reason", "")
    assert k >= 1 and last["status"] == "aborted", last
    assert SOURCE[victim] in reason, reason
    silent = float(re.search(r"silent ([0-9.]+) ms", reason).group(1))  # type: ignore[union-attr]
    if fast_machine():  # a timing floor: the hold began this long after its last answer
        assert silent <= 20.0, reason
    mixer = (out / "logs" / "effort_mixer_node.log").read_text()
    assert f"holding the arm (PD plus gravity): {SOURCE[victim]} silent" in mixer
    mem = out / "memory"  # the memory after the aborted trial is the one it played
    np.testing.assert_array_equal(np.load(mem / f"trial_{k + 1:04d}.npy"),
                                  np.load(mem / f"trial_{k:04d}.npy"))


@pytest.mark.slow
def test_fuzzed_topics_change_nothing(tmp_path: Path, ros_graph: dict[str, str]) -> None:
    """Malformed states and commands, each from its own process, during a 30 s lockstep
    trial of the separate layout (where every node reads the topics from DDS): the trial is
    the offline one, bit for bit, and the guards count what they rejected.

    Lockstep, not real time: the separate layout in real time beside two busy fuzzers
    stalled for hundreds of ms on a 2-core AMD EPYC VM (2026-12-19; issue 10 is blocked on
    that layout) and aborted the trial on its tracking error, which says nothing about bad
    input. The composed real-time graph under fuzz is measured by ``bench_graph.py
    --fuzz`` (docs/benchmarks.md).
    """
    rates = {"states": ("6000", "600"), "commands": ("9000", "900")}
    fuzzers = {topic: subprocess.Popen(
        [*FUZZER, "--topics", topic, "--count", count, "--rate", rate,
         "--seconds", "120", "--report", str(tmp_path / f"fuzz_{topic}.json"),
         "--tag", str(tmp_path)],
        env=ros_graph, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for topic, (count, rate) in rates.items()}
    out = tmp_path / "run"
    args = ["--config", PAPER, "--iterations", "0", "--duration", "30", "--no-record"]
    try:
        res = run_runner(["--mode", "lockstep", "--processes", "separate", *args,
                          "--out", str(out), "--domain-id", ros_graph["ROS_DOMAIN_ID"]],
                         env=ros_graph)
        for p in fuzzers.values():
            p.wait(timeout=150)
    finally:
        for p in fuzzers.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    assert res.returncode == 0, res.stdout + res.stderr
    off = run_runner(["--mode", "offline", *args, "--out", str(tmp_path / "off")])
    assert off.returncode == 0, off.stderr
    reps = {t: json.loads((tmp_path / f"fuzz_{t}.json").read_text()) for t in fuzzers}
    sent = {t: r["during_trial"] for t, r in reps.items()}
    assert sum(sent.values()) >= 10_000, reps
    for rep in reps.values():  # (/ilc/effort/total, the stamped copy, is real time's only)
        assert rep["bad_totals"] == 0, rep
    truths = [rep["truth_finite"] for rep in reps.values()]
    assert False not in truths, reps
    trial = _trials(out)[0]
    assert trial["samples"] == 30000 and trial["status"] == "learning", trial
    # nothing changed: the plant got exactly the offline loop's commands
    assert trial["rmse"] == _trials(tmp_path / "off")[0]["rmse"], trial
    logs = {p.stem: p.read_text() for p in (out / "logs").glob("*.log")}
    counts = re.search(r"rejected inputs in all: \{'/joint_states': (\d+)",
                       logs["pd_controller_node"])
    assert counts and int(counts.group(1)) >= 0.8 * sent["states"], logs
    plant = re.search(r"rejected inputs in all: \{'/effort_controller/commands': (\d+)",
                      logs["sim_plant_node"])
    # absurd commands (1 in 5) are rejected like the malformed ones
    assert plant and int(plant.group(1)) >= 0.95 * sent["commands"], logs
    assert not any("Traceback" in text for text in logs.values())
