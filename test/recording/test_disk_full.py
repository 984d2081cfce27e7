"""A disk that refuses a bag's writes (no ROS): the writer seals what reached the file, the
writer process tells the recorder one line, unasked, and gives its disk reserve back;
nothing ends in a traceback. ENOSPC is faked by ``os.write`` on the MCAP files, and is
real on a small tmpfs where mounting one is allowed (root)."""

from __future__ import annotations

import contextlib
import errno
import functools
import json
import os
import re
import subprocess
import threading
import time
from collections.abc import Iterator
from multiprocessing import Pipe
from pathlib import Path

import numpy as np
import pytest
import yaml
from ilc_ros.recording import (
    INCOMPLETE_MARKER,
    METADATA_FILE,
    BagError,
    TrialBagWriter,
    bag_status,
    read_trial_bag,
    recover_bag,
    seal_bag,
)
from ilc_ros.recording.layout import BagWriteError
from ilc_ros.recording.offload import BagWriterProcess, OffloadedBag, _Server
from ilc_ros.recording.reserve import RESERVE_FILE, DiskReserve
from ilc_ros.testing import synth
from ilc_ros.transport import topics as tp
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

_REAL_WRITE = os.write
#: Room on the faked disk [bytes]: past the header and one whole chunk, which may reach
#: 256 kB plus the message that crossed it (a 100 kB feedforward matrix, incompressible
#: here), wherever the wall-clock chunk bound cut the one before; the bag is 1.7 MB.
ROOM = 700_000


class FullDisk:
    """``os.write`` that fills up once ``room`` bytes went to files named ``*suffix``:
    a partial write, then ENOSPC, as the kernel does; other files are written as usual."""

    def __init__(self, room: int, suffix: str = ".mcap") -> None:
        self.room, self.suffix = room, suffix

    def __call__(self, fd: int, data: bytes | memoryview) -> int:
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            target = ""
        if not target.endswith(self.suffix):
            return _REAL_WRITE(fd, data)
        n = min(len(data), self.room)
        if n == 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= n
        return _REAL_WRITE(fd, memoryview(data)[:n])


def _exactly(text: str) -> str:
    """A ``match=`` pattern for exactly ``text``."""
    return f"^{re.escape(text)}$"


@functools.cache
def _messages(n_samples: int = 3000) -> list[tuple[str, bytes, int, int]]:
    """A synthetic trial's messages: 1.7 MB in a bag (not to be changed: cached)."""
    return synth.trial_messages(synth.make_trial(0, n_samples=n_samples))


def _batches(items: list, size: int) -> Iterator[list]:
    for i in range(0, len(items), size):
        yield items[i:i + size]


def _assert_sealed(bag: Path, sent: int) -> int:
    """The bag is marked, readable by both libraries, and its counts agree; returns them."""
    assert bag_status(bag) == "incomplete"
    marker = json.loads((bag / INCOMPLETE_MARKER).read_text())
    n = marker["messages"]
    assert marker["kind"] == "stopped" and 0 < n < sent
    info = yaml.safe_load((bag / METADATA_FILE).read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == n
    with AnyReader([bag]) as reader:
        assert sum(1 for _ in reader.messages()) == n
    with (bag / f"{bag.name}_0.mcap").open("rb") as fh:
        assert sum(1 for _ in make_reader(fh).iter_messages()) == n
    return n


def test_a_refused_write_ends_the_writer_and_abort_seals_the_bag(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "write", FullDisk(room=ROOM))
    bag = tmp_path / "trial_0000"
    msgs = _messages()
    w = TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=0)
    with pytest.raises(BagWriteError, match=_exactly(f"no space left on device writing {bag}")):
        for m in msgs:
            w.write(*m)
    with pytest.raises(BagError, match="closed"):
        w.write(*msgs[0])  # the MCAP writer's state no longer matches the file
    with pytest.raises(BagWriteError, match="no space"):
        w.close()  # not complete, and never said to be
    w.abort("recording stopped: no space left on device")
    n = _assert_sealed(bag, len(msgs))
    assert sum(read_trial_bag(bag).message_counts.values()) == n
    assert json.loads((bag / INCOMPLETE_MARKER).read_text())["reason"] == \
        "recording stopped: no space left on device"


def test_a_bag_the_disk_has_no_room_for_leaves_nothing_behind(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "write", FullDisk(room=100))  # not even the header and config
    bag = tmp_path / "trial_0000"
    with pytest.raises(BagWriteError, match=_exactly(f"no space left on device creating {bag}")):
        TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=0)
    assert not bag.exists()  # no half bag for the runner to find interrupted
    real_open = os.open

    def no_entry(path: str, flags: int, mode: int = 0o777) -> int:
        if str(path).endswith(".mcap"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_open(path, flags, mode)

    monkeypatch.setattr(os, "open", no_entry)  # not even the file's directory entry
    with pytest.raises(BagWriteError, match=_exactly(
            f"no space left on device creating {bag / 'trial_0000_0.mcap'}")):
        TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=0)
    assert not bag.exists()


def writer_process_on_a_full_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The writer process's side of the pipe (``_Server``), in a thread of this process,
    on a disk that fills (faked): one line, unasked, once; the reserve given back before
    the seal. (Also the graph test's fallback where no tmpfs can be mounted.)"""
    monkeypatch.setattr(os, "write", FullDisk(room=ROOM))
    requests_r, requests_w = Pipe(duplex=False)
    answers_r, answers_w = Pipe(duplex=False)
    server = threading.Thread(target=_Server(answers_w).serve, args=(requests_r,))
    server.start()
    bags = tmp_path / "bags"
    bags.mkdir(parents=True)
    bag, reserve = bags / "trial_0001", bags / RESERVE_FILE
    msgs = _messages()
    try:
        requests_w.send(("open", str(bag), dict(synth.TOPICS), synth.CONFIG_YAML,
                         list(synth.LATCHED), 1, 200_000))
        assert answers_r.recv() == ("ok", None)
        assert reserve.stat().st_blocks * 512 >= 200_000  # allocated, not sparse
        for batch in _batches(msgs, 200):
            requests_w.send(("write", batch))
        why = f"no space left on device writing {bag}"
        assert answers_r.poll(10) and answers_r.recv() == ("failed", why)  # unasked
        assert not reserve.exists()
        requests_w.send(("close",))
        assert answers_r.recv() == ("error", why)
        assert not answers_r.poll(0.2)  # told once
    finally:
        requests_w.close()
        server.join(10)
    assert not server.is_alive()
    _assert_sealed(bag, len(msgs))


def test_the_writer_process_tells_one_line_unasked_and_gives_its_reserve_back(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capfd: pytest.CaptureFixture[str]) -> None:
    writer_process_on_a_full_disk(tmp_path, monkeypatch)
    assert "Traceback" not in capfd.readouterr().err


def test_the_reserve_is_held_reused_and_given_back(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / RESERVE_FILE
    r = DiskReserve(path, 64 * 1024)
    assert r.hold() and path.stat().st_blocks * 512 >= 64 * 1024
    assert DiskReserve(path, 64 * 1024).hold()  # a killed run's file is reused
    r.release()
    r.release()
    assert not path.exists()

    def refuse(code: int) -> None:
        def fallocate(fd: int, offset: int, size: int) -> None:
            raise OSError(code, os.strerror(code))
        monkeypatch.setattr(os, "posix_fallocate", fallocate)

    refuse(errno.EOPNOTSUPP)  # cannot allocate: recording goes on without a reserve
    assert DiskReserve(path, 1024).hold() is False and not path.exists()
    refuse(errno.ENOSPC)  # no room for it: the disk is full already
    with pytest.raises(OSError, match="No space"):
        DiskReserve(path, 1024).hold()
    assert not path.exists()


def test_the_recorder_hears_a_failure_at_its_next_hand_over(tmp_path: Path) -> None:
    """A real writer process: its report comes unasked, before any close."""
    worker = BagWriterProcess()
    try:
        w = OffloadedBag(worker, tmp_path / "bag", synth.TOPICS, synth.CONFIG_YAML)
        w.write("/not/declared", b"\x00\x01\x00\x00", 1, 1)
        w.flush()  # the child fails the bag on this batch
        end = time.monotonic() + 10
        while worker.failure is None and time.monotonic() < end:
            time.sleep(0.01)
            with contextlib.suppress(BagError):
                worker.check()
        assert "not declared" in str(worker.failure)
        w.write(tp.EVENTS, b"\x00\x01\x00\x00", 2, 2)
        with pytest.raises(BagError, match="not declared"):
            w.flush()  # the next hand-over raises the child's line
        with pytest.raises(BagError, match="not declared"):
            w.close()
        assert bag_status(tmp_path / "bag") == "incomplete"  # finished, marked
    finally:
        worker.stop()
    assert worker.proc.returncode == 0


def test_recovery_seals_in_place_when_the_copy_does_not_fit(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bag = tmp_path / "trial_0002"
    msgs = _messages()
    w = TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=2)
    for m in msgs[: len(msgs) // 2]:
        w.write(*m)
    w._file.close_unfinished()  # a killed recorder, on a disk now full
    assert bag_status(bag) == "interrupted"
    monkeypatch.setattr(os, "write", FullDisk(room=0, suffix=".recovering"))
    assert recover_bag(bag) is True
    _assert_sealed(bag, len(msgs))
    assert not list(bag.glob(".*recovering"))


def test_a_file_cut_anywhere_is_sealed(tmp_path: Path) -> None:
    """Where a refused write leaves the file's end is chance: inside a record's body, its
    length, its opcode, or between records. Each is sealed, readable, counted."""
    src = tmp_path / "src"
    w = TrialBagWriter(src, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=0,
                       chunk_size=16 * 1024)
    for m in _messages()[:3000]:
        w.write(*m)
    w.flush()
    w._file.close_unfinished()
    data = w.mcap_path.read_bytes()
    rng = np.random.default_rng(7)
    cuts = sorted({len(data) - k for k in range(0, 24)}
                  | {int(x) for x in rng.integers(3000, len(data), 6)})
    for cut in cuts:
        bag = tmp_path / f"cut_{cut}"
        bag.mkdir()
        (bag / f"{bag.name}_0.mcap").write_bytes(data[:cut])
        assert seal_bag(bag, "cut") is True, cut
        assert bag_status(bag) == "incomplete", cut
        n = json.loads((bag / INCOMPLETE_MARKER).read_text())["messages"]
        with (bag / f"{bag.name}_0.mcap").open("rb") as fh:
            assert sum(1 for _ in make_reader(fh).iter_messages()) == n, cut


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 1 MB tmpfs (root only; skipped where it cannot be mounted)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_real_full_disk(small_disk: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """ENOSPC from the kernel, in the writer process: one line, the reserve given back."""
    bags = small_disk / "bags"
    bags.mkdir()
    worker = BagWriterProcess()
    msgs = _messages()
    try:
        w = OffloadedBag(worker, bags / "trial_0000", synth.TOPICS, synth.CONFIG_YAML,
                         synth.LATCHED, 0, reserve=200_000)
        assert (bags / RESERVE_FILE).exists()
        with pytest.raises(BagError, match=r"^no space left on device writing "):
            for batch in _batches(msgs, 100):
                for m in batch:
                    w.write(*m)
                w.flush()
                time.sleep(0.002)  # the child's pace: its report comes in between
            w.close()
    finally:
        worker.stop()
    assert worker.proc.returncode == 0
    assert not (bags / RESERVE_FILE).exists()
    _assert_sealed(bags / "trial_0000", len(msgs))
    assert "Traceback" not in capfd.readouterr().err
