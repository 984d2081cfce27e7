"""System tier: recorded lockstep runs; the bags alone give summary.json's figures.

ARCHITECTURE §6 and the recording issue: every topic readable with rosbags and with
mcap + mcap-ros2-support, metadata counts equal the file's, RMSE from the bags equals
summary.json within 1e-9 rad, and a SIGKILLed recorder leaves earlier bags intact.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ROOT, processes_mentioning, run_and_kill, run_runner
from ilc_ros.recording import bag_status, list_trial_bags, read_trial_bag, rmse_from_bag
from ilc_ros.transport import topics
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

pytestmark = [pytest.mark.graph, pytest.mark.slow]  # each test > ~20 s

PAPER = str(ROOT / "config" / "paper.yaml")
PER_SAMPLE = (topics.JOINT_STATES, topics.COMMANDS, topics.EFFORT_ID, topics.EFFORT_FB,
              topics.EFFORT_ILC, topics.CLOCK)


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ilc_ros.runner.domain import cleanup_shm, private_domain

    out = tmp_path_factory.mktemp("rec") / "run"
    started = time.time()
    with private_domain(None) as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        res = run_runner(["--mode", "lockstep", "--processes", "composed", "--config", PAPER,
                          "--iterations", "4", "--duration", "2", "--out", str(out)], env=env)
    cleanup_shm(started)
    assert res.returncode == 0, res.stdout + res.stderr
    assert not processes_mentioning(str(out))
    return out


def test_rmse_from_bags_equals_summary(recorded_run: Path) -> None:
    summary = json.loads((recorded_run / "summary.json").read_text())
    bags = list_trial_bags(recorded_run)
    assert [b.name for b in bags] == [f"trial_{k:04d}" for k in range(5)]
    assert summary["bags"] == {b.name: "complete" for b in bags}
    for bag, trial in zip(bags, summary["trials"], strict=True):
        np.testing.assert_allclose(rmse_from_bag(bag), trial["rmse"], rtol=0, atol=1e-9)


def test_metadata_counts_equal_the_files(recorded_run: Path) -> None:
    for bag in list_trial_bags(recorded_run):
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
        declared = {t["topic_metadata"]["name"]: t["message_count"]
                    for t in meta["topics_with_message_count"]}
        with AnyReader([bag]) as reader:
            counted: dict[str, int] = {}
            for conn, _, _ in reader.messages():
                counted[conn.topic] = counted.get(conn.topic, 0) + 1
        assert counted == {k: v for k, v in declared.items() if v}, bag.name
        assert meta["message_count"] == sum(declared.values())
        for t in PER_SAMPLE:
            assert declared[t] == 2000, (bag.name, t, declared[t])


def test_both_libraries_read_every_topic(recorded_run: Path) -> None:
    bag = list_trial_bags(recorded_run)[1]
    seen_rosbags: set[str] = set()
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            seen_rosbags.add(conn.topic)
    seen_mcap: set[str] = set()
    mcap_path = next(bag.glob("*.mcap"))
    with open(mcap_path, "rb") as fh:
        for _, channel, _, _ in make_reader(fh, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            seen_mcap.add(channel.topic)
    expected = set(topics.RECORDED_TOPICS)
    assert seen_rosbags == expected
    assert seen_mcap == expected


def test_bag_holds_what_the_trial_used(recorded_run: Path) -> None:
    rec = read_trial_bag(list_trial_bags(recorded_run)[2])
    used = np.load(recorded_run / "memory" / "trial_0002.npy")
    np.testing.assert_array_equal(rec.feedforward_used, used)
    nxt = np.load(recorded_run / "memory" / "trial_0003.npy")
    np.testing.assert_array_equal(rec.feedforward_next, nxt)  # paper law: always taken
    assert rec.config["learning"]["law"] == "paper"
    np.testing.assert_array_equal(rec.tau_ilc, used)


def test_report_pictures(recorded_run: Path) -> None:
    report = recorded_run / "report"
    for name in ("fig3_tracking.png", "fig4_rmse.png", "feedforward.png"):
        data = (report / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name
    rows = (report / "rmse.csv").read_text().splitlines()
    assert len(rows) == 1 + 5


def test_killed_recorder_leaves_earlier_bags_intact(tmp_path: Path,
                                                   ros_graph: dict[str, str]) -> None:
    out = tmp_path / "run"
    # Separate layout: in the composed one the recorder shares the graph's process.
    res = run_and_kill(["--mode", "lockstep", "--processes", "separate", "--config", PAPER,
                        "--iterations", "5", "--duration", "3", "--out", str(out)], ros_graph,
                       out, "bag_recorder_node", (out / "bags" / "trial_0002").exists,
                       delay=1.0)  # well inside trial 2
    assert res.returncode == 1
    assert "bag_recorder_node was killed by signal 9" in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["bags"]["trial_0000"] == "complete"
    assert summary["bags"]["trial_0001"] == "complete"
    assert summary["bags"]["trial_0002"] == "incomplete"
    for k in (0, 1):
        np.testing.assert_allclose(rmse_from_bag(out / "bags" / f"trial_{k:04d}"),
                                   summary["trials"][k]["rmse"], rtol=0, atol=1e-9)
    partial = read_trial_bag(out / "bags" / "trial_0002")
    assert bag_status(out / "bags" / "trial_0002") == "incomplete"
    assert 0 < partial.message_counts.get(topics.JOINT_STATES, 0) < 3000
