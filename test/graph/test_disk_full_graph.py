"""System tier: a disk that fills during a trial stops the recording, not the graph.

A composed lockstep run of the paper configuration (the recorder in the controllers'
process, as the effort mixer is on hardware) with its run directory on a 6 MB tmpfs:
trial 0's bag fits, trial 1's fills the disk. The recorder logs one line, seals the
partial bag and tells the manager; the trial runs to its end and is stored; the run
exits 1 with no traceback anywhere, and trial 0's bag reads back whole.

Until ``core/protocol/sequencer.py`` ends the run on the recorder's ``fault`` (it waits for
``recorded`` until its record timeout, 30 s), the runner's last line is that timeout, not
the cause: the test then ends as an expected failure, after every other check.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_runner
from ilc_ros.recording import bag_status, read_trial_bag, rmse_from_bag
from ilc_ros.recording.reserve import RESERVE_FILE
from ilc_ros.transport import topics

pytestmark = [pytest.mark.graph, pytest.mark.slow]  # ~60 s: 20 s of trials, the timeout

PAPER = str(ROOT / "config" / "paper.yaml")
#: 8 s trials: a bag of 2.9 MB, so trial 0's fits in the 6 MB beside the reserve and the
#: memories, and trial 1's fills the disk about 6 s in
ARGS = ["--mode", "lockstep", "--processes", "composed", "--config", PAPER,
        "--iterations", "1", "--duration", "8"]


def _mount(mnt: Path) -> str | None:
    """Mount a 6 MB tmpfs on ``mnt``; None, or why it cannot be (not root)."""
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=6m", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    return None if done.returncode == 0 else (done.stderr.strip() or "mount failed")


def test_a_full_disk_stops_the_recording_not_the_graph(
        tmp_path: Path, ros_graph: dict[str, str], monkeypatch: pytest.MonkeyPatch) -> None:
    mnt = tmp_path / "small"
    if (why := _mount(mnt)) is not None:
        from recording.test_disk_full import writer_process_on_a_full_disk

        writer_process_on_a_full_disk(tmp_path / "fake", monkeypatch)  # ENOSPC faked
        pytest.skip(f"no tmpfs ({why}): only the faked ENOSPC of the writer process ran")
    try:
        out = mnt / "run"
        res = run_runner([*ARGS, "--out", str(out)], env=ros_graph, timeout=240)
        last = _check_run(out, res)
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)
    if "the recorder did not close its bag" in last:
        pytest.xfail("core/protocol/sequencer.py waits out RECORD_TIMEOUT instead of failing "
                     f"the run on the recorder's fault; the runner's last line: {last!r}")
    assert "no space" in last, res.stderr


def _check_run(out: Path, res: subprocess.CompletedProcess[str]) -> str:
    """Everything but the runner's last line, which it returns."""
    output = res.stdout + res.stderr
    assert res.returncode == 1, output
    assert "Traceback" not in output
    for log in (out / "logs").iterdir():
        assert "Traceback" not in log.read_text(errors="replace"), log
    cause = (f"recording stopped: no space left on device writing {out / 'bags' / 'trial_0001'}"
             " (trial 1); earlier trials' bags are intact")
    log = (out / "logs" / "composed.log").read_text()
    mine = [ln for ln in log.splitlines() if "[bag_recorder]" in ln]
    assert [ln for ln in mine if "ERROR" in ln or "FATAL" in ln] == \
        [ln for ln in mine if ln.endswith(cause)], log  # one line, the cause
    assert len([ln for ln in mine if ln.endswith(cause)]) == 1, log
    assert cause in res.stderr  # the log's tail the runner shows

    summary = json.loads((out / "summary.json").read_text())
    assert summary["bags"] == {"trial_0000": "complete", "trial_0001": "incomplete"}
    assert [t["index"] for t in summary["trials"]] == [0, 1]  # trial 1 ran on, unrecorded
    assert (out / "memory" / "trial_0001.npy").exists()  # what --resume continues from
    np.testing.assert_allclose(rmse_from_bag(out / "bags" / "trial_0000"),
                               summary["trials"][0]["rmse"], rtol=0, atol=1e-9)
    partial = out / "bags" / "trial_0001"
    assert bag_status(partial) == "incomplete"
    assert json.loads((partial / "INCOMPLETE").read_text())["reason"] == \
        f"no space left on device writing {partial}"
    n = read_trial_bag(partial).message_counts.get(topics.JOINT_STATES, 0)
    assert 0 < n < 8000
    assert not (out / "bags" / RESERVE_FILE).exists()  # given back
    return (res.stderr.strip().splitlines() or [""])[-1]
