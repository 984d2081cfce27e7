"""TrialBagWriter: layout, metadata.yaml, MCAP structure, both readers, config, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
import yaml
from ilc_ros.recording import (
    CONFIG_ATTACHMENT,
    CONFIG_METADATA,
    INCOMPLETE_MARKER,
    BagError,
    TrialBagWriter,
    bag_is_complete,
    bag_status,
    mcap_file,
    message_definition,
    read_config_yaml,
    read_trial_bag,
    type_description_hash,
)
from ilc_ros.recording.reader import deserialize_cdr
from ilc_ros.testing import synth
from ilc_ros.transport import topics as tp
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .conftest import bag_of

REPO = Path(__file__).resolve().parents[2]


def _meta(bag: Path) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def _file_counts(bag: Path) -> Counter[str]:
    """Messages per topic found in the MCAP file itself."""
    with mcap_file(bag).open("rb") as fh:
        return Counter(ch.topic for _, ch, _ in make_reader(fh).iter_messages())


def test_serialization_needs_no_rclpy_init() -> None:
    """Tests serialize real messages without starting ROS (no rclpy.init, no node)."""
    code = ("import rclpy\nfrom rclpy.serialization import serialize_message\n"
            "from sensor_msgs.msg import JointState\n"
            "b = serialize_message(JointState(name=['a'], position=[1.0]))\n"
            "assert len(b) > 20 and not rclpy.ok()\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_layout(run: tuple[Path, list[synth.Trial]]) -> None:
    run_dir, trials = run
    for tr in trials:
        bag = bag_of(run_dir, tr.index)
        names = sorted(p.name for p in bag.iterdir())
        assert names == ["metadata.yaml", f"trial_{tr.index:04d}_0.mcap"]
        assert bag_status(bag) == "complete" and bag_is_complete(bag)


def test_metadata_yaml(run: tuple[Path, list[synth.Trial]]) -> None:
    run_dir, trials = run
    for tr in trials:
        bag = bag_of(run_dir, tr.index)
        md = _meta(bag)
        assert md["version"] == 9
        assert md["storage_identifier"] == "mcap"
        assert md["ros_distro"] == "jazzy"
        assert md["relative_file_paths"] == [mcap_file(bag).name]
        assert md["compression_format"] == "" and md["compression_mode"] == ""
        assert md["custom_data"]["ilc_ros.trial"] == str(tr.index)
        in_file = _file_counts(bag)
        topics = {t["topic_metadata"]["name"]: t for t in md["topics_with_message_count"]}
        assert set(topics) == set(synth.TOPICS)
        for name, entry in topics.items():
            tm = entry["topic_metadata"]
            assert tm["type"] == synth.TOPICS[name]
            assert tm["serialization_format"] == "cdr"
            assert tm["type_description_hash"] == type_description_hash(tm["type"])
            assert tm["type_description_hash"].startswith("RIHS01_")
            assert entry["message_count"] == in_file[name] == tr.counts.get(name, 0)
            (qos,) = tm["offered_qos_profiles"]
            assert qos["reliability"] == "reliable"
            assert qos["durability"] == ("transient_local" if name in synth.LATCHED
                                         else "volatile")
            assert {"history", "depth", "deadline", "lifespan", "liveliness",
                    "liveliness_lease_duration", "avoid_ros_namespace_conventions"} <= set(qos)
        assert md["message_count"] == sum(in_file.values()) == sum(tr.counts.values())
        log = [m[2] for m in synth.run_messages(trials, tr.index)]
        assert md["starting_time"]["nanoseconds_since_epoch"] == min(log)
        assert md["duration"]["nanoseconds"] == max(log) - min(log)
        (f,) = md["files"]
        assert f["path"] == mcap_file(bag).name and f["message_count"] == md["message_count"]


def test_type_hashes_match_installed_interfaces() -> None:
    """The RIHS01 hashes equal those rosidl generated for the installed packages."""
    share = Path(sys.prefix) / "share"
    for msgtype in set(synth.TOPICS.values()):
        pkg, _, name = msgtype.split("/")
        f = share / pkg / "msg" / f"{name}.json"
        if not f.is_file():
            pytest.skip(f"{f} not installed")
        doc = json.loads(f.read_text())
        assert type_description_hash(msgtype) == doc["type_hashes"][0]["hash_string"]


def test_message_definition_format() -> None:
    """rosbag2's concatenation: the .msg text, then each dependency after a delimiter."""
    d = message_definition("sensor_msgs/msg/JointState")
    sep = "=" * 80 + "\n"
    parts = d.split("\n" + sep)
    assert "string[] name" in parts[0] and "float64[] effort" in parts[0]
    assert [p.split("\n", 1)[0] for p in parts[1:]] == [
        "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    for msgtype in set(synth.TOPICS.values()):
        text = message_definition(msgtype)
        types = get_types_from_msg(text, msgtype)
        ts = get_typestore(Stores.EMPTY)
        ts.register(types)
        assert ts.hash_rihs01(msgtype) == type_description_hash(msgtype), msgtype


def test_message_definition_without_msg_files(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without installed .msg files the definition comes from rosbags' Jazzy type store."""
    import ilc_ros.recording.definitions as w

    monkeypatch.setattr(w, "_msg_file", lambda pkg, name: None)
    w.message_definition.cache_clear()
    try:
        text = w.message_definition("trajectory_msgs/msg/JointTrajectory")
        assert "MSG: trajectory_msgs/JointTrajectoryPoint" in text and "#" not in text
        ts = get_typestore(Stores.EMPTY)
        ts.register(get_types_from_msg(text, "trajectory_msgs/msg/JointTrajectory"))
        assert ts.hash_rihs01("trajectory_msgs/msg/JointTrajectory") == \
            type_description_hash("trajectory_msgs/msg/JointTrajectory")
    finally:
        w.message_definition.cache_clear()


def test_mcap_structure(run: tuple[Path, list[synth.Trial]]) -> None:
    run_dir, _ = run
    bag = bag_of(run_dir, 1)
    with mcap_file(bag).open("rb") as fh:
        r = make_reader(fh)
        assert r.get_header().profile == "ros2"
        summary = r.get_summary()
        assert summary is not None and summary.statistics is not None
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == message_definition(schema.name)
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert ch.metadata["topic_type_hash"] == type_description_hash(
                summary.schemas[ch.schema_id].name)
            (qos,) = yaml.safe_load(ch.metadata["offered_qos_profiles"])
            assert qos["durability"] == ("transient_local" if ch.topic in synth.LATCHED
                                         else "volatile")
        assert summary.chunk_indexes and all(c.compression == "zstd"
                                             for c in summary.chunk_indexes)
        biggest = max(len(m[1]) for m in synth.trial_messages(synth.make_trial(1)))
        assert all(c.uncompressed_size <= 256 * 1024 + biggest + 64
                   for c in summary.chunk_indexes)
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert meta[CONFIG_METADATA][CONFIG_ATTACHMENT] == synth.CONFIG_YAML
        stored = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
        assert stored == _meta(bag)
        (att,) = list(r.iter_attachments())
        assert att.name == CONFIG_ATTACHMENT and att.media_type == "application/yaml"
        assert att.data.decode() == synth.CONFIG_YAML


def test_config_is_retrievable(run: tuple[Path, list[synth.Trial]]) -> None:
    run_dir, trials = run
    for tr in trials:
        bag = bag_of(run_dir, tr.index)
        assert read_config_yaml(bag) == synth.CONFIG_YAML
        assert read_trial_bag(bag, topics=()).config == yaml.safe_load(synth.CONFIG_YAML)


def test_rosbags_anyreader_reads_everything(run: tuple[Path, list[synth.Trial]]) -> None:
    """Every message comes back byte for byte with its log time, and decodes."""
    run_dir, trials = run
    for tr in trials:
        written = synth.run_messages(trials, tr.index)
        bag = bag_of(run_dir, tr.index)
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
            assert {c.topic: c.msgcount for c in r.connections} == {
                t: tr.counts.get(t, 0) for t in synth.TOPICS}
            got: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
            for conn, ts, raw in r.messages():
                got[conn.topic].append((ts, raw))
                msg = deserialize_cdr(r.typestore, raw, conn.msgtype)
                if conn.topic == tp.JOINT_STATES:
                    assert list(msg.name) == synth.JOINTS
            # messages without rmw_serialize slack decode with rosbags' strict API too
            conn = next(c for c in r.connections if c.topic == tp.JOINT_STATES)
            _, raw0 = got[tp.JOINT_STATES][0]
            assert np.array_equal(r.deserialize(raw0, conn.msgtype).position, tr.q_meas[0])
        want: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
        for topic, data, log_ns, _ in written:
            want[topic].append((log_ns, data))
        # regenerated messages: same times and sizes (their slack bytes are uninitialised
        # memory, so test_bytes_unchanged compares bytes)
        for topic, items in want.items():
            assert [ts for ts, _ in got[topic]] == [ts for ts, _ in items], topic
            assert [len(d) for _, d in got[topic]] == [len(d) for _, d in items], topic


def test_bytes_unchanged(tmp_path: Path) -> None:
    """write() stores the given bytes exactly (slack included)."""
    tr = synth.make_trial(0, n_samples=20)
    msgs = synth.trial_messages(tr)
    bag = tmp_path / "trial_0000"
    with TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=0) as w:
        for topic, data, log_ns, pub_ns in msgs:
            w.write(topic, data, log_ns, pub_ns)
    with mcap_file(bag).open("rb") as fh:
        got = [(ch.topic, m.data, m.log_time, m.publish_time)
               for _, ch, m in make_reader(fh).iter_messages(log_time_order=False)]
    assert got == [(t, d, lg, pb) for t, d, lg, pb in msgs]


def test_mcap_ros2_reads_everything(run: tuple[Path, list[synth.Trial]]) -> None:
    run_dir, trials = run
    for tr in trials:
        bag = bag_of(run_dir, tr.index)
        stamps = {(t, lg): pb for t, _, lg, pb in synth.run_messages(trials, tr.index)}
        counts: Counter[str] = Counter()
        with mcap_file(bag).open("rb") as fh:
            r = make_reader(fh, decoder_factories=[DecoderFactory()])
            for schema, ch, m, dec in r.iter_decoded_messages():
                counts[ch.topic] += 1
                assert stamps[(ch.topic, m.log_time)] == m.publish_time
                assert type(dec).__name__ == schema.name.split("/")[-1]
                if ch.topic == tp.REFERENCE:
                    assert len(dec.points) == tr.q_des.shape[0]
                    assert list(dec.points[7].positions) == list(tr.q_des[7])
                elif ch.topic == tp.EFFORT_FB:
                    i = (m.publish_time - tr.start_ns) // synth.PERIOD_NS
                    assert list(dec.effort) == list(tr.tau_fb[i])
        assert dict(counts) == tr.counts


def test_context_manager_abort_marks_bag(tmp_path: Path) -> None:
    bag = tmp_path / "trial_0000"
    tr = synth.make_trial(0, n_samples=50)
    with pytest.raises(RuntimeError, match="boom"), \
            TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=0) as w:
        for k, (topic, data, log_ns, pub_ns) in enumerate(synth.trial_messages(tr)):
            w.write(topic, data, log_ns, pub_ns)
            if k == 100:
                raise RuntimeError("boom")
    assert bag_status(bag) == "incomplete"
    marker = json.loads((bag / INCOMPLETE_MARKER).read_text())
    assert marker["kind"] == "aborted" and "boom" in marker["reason"]
    assert _meta(bag)["message_count"] == 101 == sum(_file_counts(bag).values())
    assert "boom" in _meta(bag)["custom_data"]["ilc_ros.incomplete"]


def test_writer_errors(tmp_path: Path) -> None:
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(BagError, match="exists"):
        TrialBagWriter(tmp_path / "full", synth.TOPICS, "")
    with pytest.raises(BagError, match="latched"):
        TrialBagWriter(tmp_path / "a", {"/x": "std_msgs/msg/String"}, "", latched=["/y"])
    with pytest.raises(BagError, match="pkg/msg/Type"):
        TrialBagWriter(tmp_path / "b", {"/x": "std_msgs/String"}, "")
    with pytest.raises(BagError, match="definition"):
        TrialBagWriter(tmp_path / "c", {"/x": "nope_msgs/msg/Nothing"}, "")
    w = TrialBagWriter(tmp_path / "d", {"/x": "std_msgs/msg/String"}, "", trial=None)
    with pytest.raises(BagError, match="not declared"):
        w.write("/y", b"\x00\x01\x00\x00", 1, 1)
    w.close()
    w.close()  # idempotent
    with pytest.raises(BagError, match="closed"):
        w.write("/x", b"\x00\x01\x00\x00", 1, 1)
    assert bag_status(tmp_path / "d") == "complete"
    assert _meta(tmp_path / "d")["message_count"] == 0


def test_attachment_is_kept(tmp_path: Path) -> None:
    bag = tmp_path / "trial_0000"
    with TrialBagWriter(bag, {"/x": "std_msgs/msg/String"}, "a: 1\n") as w:
        w.attach("memory.npy", b"\x93NUMPY-ish", "application/x-npy")
    with mcap_file(bag).open("rb") as fh:
        names = {a.name: a.data for a in make_reader(fh).iter_attachments()}
    assert names["memory.npy"] == b"\x93NUMPY-ish" and CONFIG_ATTACHMENT in names


def test_chunks_have_a_time_bound(tmp_path: Path) -> None:
    """A slow trickle of messages still reaches the file within chunk_seconds."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    data = serialize_message(String(data="x"))
    w = TrialBagWriter(tmp_path / "b", {"/x": "std_msgs/msg/String"}, "", chunk_seconds=0.05)
    size0 = w.mcap_path.stat().st_size
    w.write("/x", data, 1, 1)
    assert w.mcap_path.stat().st_size == size0  # buffered in the open chunk
    time.sleep(0.1)
    w.write("/x", data, 2, 2)
    assert w.mcap_path.stat().st_size > size0  # the bound wrote the chunk
    w.close()
    assert sum(_file_counts(tmp_path / "b").values()) == 2


def test_a_long_trial_is_written_whole(tmp_path: Path) -> None:
    """A 2 s trial at 1 kHz (many chunks): every message in the file, counted in the
    metadata. Its speed is measured by scripts/bench_writer.py, not asserted."""
    tr = synth.make_trial(1, n_samples=2000)
    msgs = synth.trial_messages(tr)
    w = TrialBagWriter(tmp_path / "b", synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED)
    for topic, data, log_ns, pub_ns in msgs:
        w.write(topic, data, log_ns, pub_ns)
    w.close()
    assert _file_counts(tmp_path / "b") == Counter(m[0] for m in msgs)
    assert _meta(tmp_path / "b")["message_count"] == len(msgs)


def test_no_ros_import() -> None:
    """The recording library and the report work without ROS."""
    code = ("import sys\nimport ilc_ros.recording, ilc_ros.report.run_report\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py')]\n"
            "assert not bad, bad\n")
    env = dict(os.environ)  # the installed package, as a user runs it
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60, env=env)
