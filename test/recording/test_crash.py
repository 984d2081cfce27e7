"""Fault injection: a writer killed mid-trial; recovery; a kill during close; a live writer."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from ilc_ros.core.metrics import rmse
from ilc_ros.recording import (
    INCOMPLETE_MARKER,
    METADATA_FILE,
    BagError,
    TrialBagWriter,
    bag_status,
    mcap_file,
    read_config_yaml,
    read_trial_bag,
    recover_bag,
    rmse_from_bag,
)
from ilc_ros.recording.reader import TRUE_JOINT_STATES, deserialize_cdr
from ilc_ros.testing import synth
from ilc_ros.transport import topics as tp
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

SYNTH = [sys.executable, "-m", "ilc_ros.testing.synth"]


def _read_both(bag: Path) -> tuple[Counter[str], Counter[str]]:
    """Messages per topic as rosbags (decoding each) and mcap_ros2 read them."""
    a: Counter[str] = Counter()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for conn, _, raw in r.messages():
            deserialize_cdr(r.typestore, raw, conn.msgtype)
            a[conn.topic] += 1
        assert {c.topic: c.msgcount for c in r.connections if c.msgcount} == dict(a)
    b: Counter[str] = Counter()
    with mcap_file(bag).open("rb") as fh:
        for _, ch, _, _ in make_reader(fh, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            b[ch.topic] += 1
    return a, b


def _metadata_counts(bag: Path) -> dict[str, int]:
    md = yaml.safe_load((bag / METADATA_FILE).read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["message_count"]
            for t in md["topics_with_message_count"] if t["message_count"]}


@pytest.fixture(scope="module")
def crashed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    """A subprocess wrote trial 0, then was SIGKILLed while writing trial 1.

    Returns the run directory and the messages trial 1 had on disk for sure.
    """
    run_dir = tmp_path_factory.mktemp("crash")
    proc = subprocess.Popen([*SYNTH, "crash", str(run_dir)], stdout=subprocess.PIPE,
                            text=True)
    on_disk = 0
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("CHUNKS"):
                _, k, n = line.split()
                on_disk = int(n)
                if int(k) >= 6:
                    break
            assert not line.startswith("DONE"), "the writer finished before the kill"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert on_disk > 0
    return run_dir, on_disk


def test_earlier_bag_is_intact(crashed: tuple[Path, int]) -> None:
    run_dir, _ = crashed
    bag = run_dir / "bags" / "trial_0000"
    assert bag_status(bag) == "complete"
    a, b = _read_both(bag)
    assert dict(a) == dict(b) == _metadata_counts(bag)
    tr = synth.make_trial(0)
    assert np.array_equal(rmse_from_bag(bag), rmse(tr.q_des, tr.q_true))


def test_interrupted_bag_is_detected_then_recovered(crashed: tuple[Path, int],
                                                    tmp_path: Path) -> None:
    run_dir, on_disk = crashed
    bag = tmp_path / "trial_0001"
    shutil.copytree(run_dir / "bags" / "trial_0001", bag)
    assert not (bag / METADATA_FILE).exists()
    assert bag_status(bag) == "interrupted"
    with pytest.raises(BagError, match="recover_bag"):
        read_trial_bag(bag)
    assert read_config_yaml(bag) == synth.CONFIG_YAML  # written first: survives the crash

    assert recover_bag(bag) is True
    assert bag_status(bag) == "incomplete"
    assert sorted(p.name for p in bag.iterdir()) == [
        INCOMPLETE_MARKER, METADATA_FILE, "trial_0001_0.mcap"]
    marker = json.loads((bag / INCOMPLETE_MARKER).read_text())
    assert marker["kind"] == "recovered" and marker["messages"] >= on_disk
    a, b = _read_both(bag)
    assert dict(a) == dict(b) == _metadata_counts(bag)
    assert sum(a.values()) == marker["messages"]
    assert recover_bag(bag) is True  # nothing left to do

    # what was recovered is the trial's beginning, exactly
    tr = synth.make_trial(1, n_samples=20_000)
    rec = read_trial_bag(bag)
    assert rec.trial == 1 and rec.config == yaml.safe_load(synth.CONFIG_YAML)
    assert rec.q_source == TRUE_JOINT_STATES  # the true trajectory comes at the end
    got = ~np.isnan(rec.q[:, 0])
    n_got = int(got.sum())
    assert n_got > 0 and got[:n_got].all() and not got[n_got:].any()
    assert rec.missing[TRUE_JOINT_STATES] == 20_000 - n_got
    assert np.array_equal(rec.q[:n_got], tr.q_true[:n_got])
    assert np.array_equal(rec.q_des, tr.q_des)
    assert np.array_equal(rmse_from_bag(bag), rmse(tr.q_des[:n_got], tr.q_true[:n_got]))


def test_recovery_keeps_the_original_on_request(crashed: tuple[Path, int],
                                                tmp_path: Path) -> None:
    run_dir, _ = crashed
    bag = tmp_path / "trial_0001"
    shutil.copytree(run_dir / "bags" / "trial_0001", bag)
    size = (bag / "trial_0001_0.mcap").stat().st_size
    assert recover_bag(bag, keep_original=True)
    assert (bag / "trial_0001_0.mcap.interrupted").stat().st_size == size
    assert bag_status(bag) == "incomplete"


def _chunk_messages(f: Path) -> list[int]:
    """Messages per chunk of an MCAP file, in file order."""
    with f.open("rb") as fh:
        return [sum(isinstance(r, Message) for r in breakup_chunk(c))
                for c in StreamReader(fh, emit_chunks=True).records if isinstance(c, Chunk)]


def test_file_cut_inside_a_chunk(run: tuple[Path, list[synth.Trial]], tmp_path: Path) -> None:
    """A torn last write: recovery keeps every complete chunk before it."""
    src = run[0] / "bags" / "trial_0001"
    bag = tmp_path / "trial_0001"
    shutil.copytree(src, bag)
    (bag / METADATA_FILE).unlink()
    f = mcap_file(bag)
    with f.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    cut = chunks[2].chunk_start_offset + chunks[2].chunk_length // 2
    with f.open("r+b") as fh:
        fh.truncate(cut)
    assert bag_status(bag) == "interrupted"
    assert recover_bag(bag)
    per_chunk = _chunk_messages(mcap_file(src))
    a, b = _read_both(bag)
    assert sum(a.values()) == sum(b.values()) == sum(per_chunk[:2])
    marker = json.loads((bag / INCOMPLETE_MARKER).read_text())
    assert marker["messages"] == sum(per_chunk[:2])


def test_killed_during_close(run: tuple[Path, list[synth.Trial]], tmp_path: Path) -> None:
    """The file was finished but metadata.yaml not written: recovery rebuilds it, unmarked."""
    src = run[0] / "bags" / "trial_0002"
    bag = tmp_path / "trial_0002"
    shutil.copytree(src, bag)
    (bag / METADATA_FILE).unlink()
    assert bag_status(bag) == "interrupted"
    assert recover_bag(bag)
    assert bag_status(bag) == "complete"
    assert yaml.safe_load((bag / METADATA_FILE).read_text()) == \
        yaml.safe_load((src / METADATA_FILE).read_text())


def test_killed_before_the_first_chunk(tmp_path: Path) -> None:
    """Only the header, config and topic table reached the file: an empty, marked bag."""
    bag = tmp_path / "trial_0000"
    w = TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=0)
    for topic, data, log_ns, pub_ns in synth.trial_messages(synth.make_trial(0, 5))[:10]:
        w.write(topic, data, log_ns, pub_ns)
    w._file.close_unfinished()  # a SIGKILL: the open chunk is lost
    assert bag_status(bag) == "interrupted"
    assert recover_bag(bag)
    assert bag_status(bag) == "incomplete"
    a, b = _read_both(bag)
    assert not a and not b
    md = yaml.safe_load((bag / METADATA_FILE).read_text())["rosbag2_bagfile_information"]
    assert {t["topic_metadata"]["name"] for t in md["topics_with_message_count"]} == \
        set(synth.TOPICS)
    with pytest.raises(BagError, match="no /ilc/reference"):
        read_trial_bag(bag)


def test_live_writer_is_not_touched(tmp_path: Path) -> None:
    bag = tmp_path / "trial_0000"
    w = TrialBagWriter(bag, {tp.EVENTS: "std_msgs/msg/String"}, "", trial=0)
    assert bag_status(bag) == "writing"
    with pytest.raises(BagError, match="live"):
        recover_bag(bag)
    w.close()
    assert bag_status(bag) == "complete"


def test_nothing_to_recover(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="no bag"):
        recover_bag(tmp_path / "none")
    bag = tmp_path / "trial_0000"
    bag.mkdir()
    (bag / "trial_0000_0.mcap").write_bytes(b"not an mcap file at all")
    assert bag_status(bag) == "interrupted"
    assert recover_bag(bag) is False
