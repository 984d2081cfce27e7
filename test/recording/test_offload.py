"""OffloadedBag: a bag written by the child process equals one written in-process."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from ilc_ros.recording import BagError, bag_status, read_trial_bag, recover_bag, rmse_from_bag
from ilc_ros.recording.offload import BagWriterProcess, OffloadedBag
from ilc_ros.testing import synth


def _write(worker: BagWriterProcess, bag: Path, tr: synth.Trial, batch: int) -> OffloadedBag:
    w = OffloadedBag(worker, bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, tr.index)
    for i, (topic, data, log_ns, pub_ns) in enumerate(synth.trial_messages(tr)):
        w.write(topic, data, log_ns, pub_ns)
        if i % batch == 0:
            w.flush()
    return w


def test_offloaded_bag_equals_an_in_process_one(tmp_path: Path) -> None:
    worker = BagWriterProcess()
    try:
        trials = [synth.make_trial(k) for k in range(2)]
        for tr in trials:  # one child serves bag after bag
            w = _write(worker, tmp_path / f"off_{tr.index}", tr, batch=97)
            queued = dict(w.counts)
            w.close()
            assert w.counts == queued  # what the child wrote is what was queued
            synth.write_trial_bag(tmp_path / f"ref_{tr.index}", tr)
            off = read_trial_bag(tmp_path / f"off_{tr.index}")
            ref = read_trial_bag(tmp_path / f"ref_{tr.index}")
            assert bag_status(tmp_path / f"off_{tr.index}") == "complete"
            assert off.message_counts == ref.message_counts == tr.counts
            assert (rmse_from_bag(tmp_path / f"off_{tr.index}")
                    == rmse_from_bag(tmp_path / f"ref_{tr.index}")).all()
    finally:
        worker.stop()
    assert worker.proc.returncode == 0


def test_errors_come_back_as_bag_errors(tmp_path: Path) -> None:
    worker = BagWriterProcess()
    try:
        (tmp_path / "full").mkdir()
        (tmp_path / "full" / "x").write_text("")
        with pytest.raises(BagError, match="exists already"):
            OffloadedBag(worker, tmp_path / "full", synth.TOPICS, synth.CONFIG_YAML)
        w = OffloadedBag(worker, tmp_path / "bag", synth.TOPICS, synth.CONFIG_YAML)
        w.write("/not/declared", b"\x00\x01\x00\x00", 1, 1)
        with pytest.raises(BagError, match="not declared"):
            w.close()  # a failed write is reported when the bag is closed
    finally:
        worker.stop()


def test_recorder_death_leaves_a_recoverable_bag(tmp_path: Path) -> None:
    """The child sees end-of-file, keeps what arrived, and exits; nothing is finished."""
    worker = BagWriterProcess()
    tr = synth.make_trial(0, n_samples=2000)
    _write(worker, tmp_path / "bag", tr, batch=50).flush()
    worker.sent()
    worker.out.close()  # the pipe's end, as when the recorder is SIGKILLed
    assert worker.proc.wait(timeout=30) == 0
    worker.inp.close()
    assert bag_status(tmp_path / "bag") == "interrupted"
    assert recover_bag(tmp_path / "bag") is True
    # everything sent before the end was written, the open chunk included
    got = read_trial_bag(tmp_path / "bag").message_counts
    assert sum(got.values()) == len(synth.trial_messages(tr))


def test_a_dead_writer_is_an_error_not_a_hang(tmp_path: Path) -> None:
    worker = BagWriterProcess()
    os.kill(worker.proc.pid, signal.SIGKILL)
    worker.proc.wait(timeout=30)
    t0 = time.monotonic()
    with pytest.raises(BagError, match="gone"):
        OffloadedBag(worker, tmp_path / "bag", synth.TOPICS, synth.CONFIG_YAML)
    assert time.monotonic() - t0 < 10
    worker.inp.close()
