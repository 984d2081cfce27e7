"""The live view and the playback of a recorded run, seen by an independent client.

One 2-trial lockstep run with ``--live`` while a hand-written Foxglove client
(``foxglove_client.py``: the ``websockets`` package, the protocol by hand, CDR decoded
with rosbags) subscribes to every channel. Its joint states must equal the bag's, the
per-trial channel summary.json's figures; then ``scripts/view_run.py`` plays the same
run's bags back, with seek. A port in use is refused before any node starts.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import PYTHON, ROOT, processes_mentioning, run_runner
from foxglove_client import Client, decode
from mcap.reader import make_reader

pytestmark = [pytest.mark.graph, pytest.mark.slow]  # one 2-trial run: ~30 s here

PAPER = str(ROOT / "config" / "paper.yaml")
VIEW_RUN = ROOT / "scripts" / "view_run.py"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def bag_messages(run: Path, topic: str) -> dict[int, Any]:
    """Every message of ``topic`` in the run's bags, by header stamp [ns]."""
    out = {}
    for f in sorted(run.glob("bags/trial_*/*.mcap")):
        with f.open("rb") as fh:
            for _, _ch, m in make_reader(fh).iter_messages(topics=[topic]):
                msg = decode(m.data, "sensor_msgs/msg/JointState")
                out[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = msg
    return out


def stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Client, Any]:
    """The run (2 trials of 4 s, composed, recorded) and what the client received."""
    from ilc_ros.runner.domain import cleanup_shm, private_domain

    out = tmp_path_factory.mktemp("live") / "run"
    port = free_port()
    client = Client(port)
    client.start()
    started = time.time()
    with private_domain(None) as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        res = run_runner(["--mode", "lockstep", "--processes", "composed", "--config", PAPER,
                          "--iterations", "1", "--duration", "4", "--out", str(out),
                          "--no-report", "--live", f"127.0.0.1:{port}"], env=env)
    client.stop()
    client.join(10)
    cleanup_shm(started)
    assert not processes_mentioning(str(out))
    return out, client, res


def test_run_exits_0_and_client_saw_every_channel(live_run: tuple[Path, Client, Any]) -> None:
    _out, client, res = live_run
    assert res.returncode == 0, res.stdout + res.stderr
    assert client.error is None, client.error
    assert client.server_info["capabilities"] == ["time"]
    for topic in ("/joint_states", "/ilc/desired", "/ilc/tracking_error", "/tf",
                  "/ilc/effort/inverse_dynamics", "/ilc/effort/feedback",
                  "/ilc/effort/learning", "/effort_controller/commands",
                  "/ilc/trial_events", "/ilc/trial_rmse", "/robot_description", "/tf_static"):
        assert client.messages.get(topic), f"nothing on {topic}"
    js = client.channels["/joint_states"]
    assert (js["encoding"], js["schemaEncoding"], js["schemaName"]) == \
        ("cdr", "ros2msg", "sensor_msgs/msg/JointState")


def test_joint_states_equal_the_bags(live_run: tuple[Path, Client, Any]) -> None:
    out, client, _ = live_run
    bag = bag_messages(out, "/joint_states")
    got = [decode(p, "sensor_msgs/msg/JointState") for _, p in client.messages["/joint_states"]]
    assert len(got) >= 1000
    for msg in got:
        ref = bag[stamp(msg)]  # a KeyError: a sample the bag does not have
        assert list(msg.name) == list(ref.name)
        for field in ("position", "velocity", "effort"):
            assert np.array_equal(getattr(msg, field), getattr(ref, field)), field


def test_error_is_desired_minus_measured(live_run: tuple[Path, Client, Any]) -> None:
    _, client, _ = live_run
    q = {stamp(m): m for m in (decode(p, "sensor_msgs/msg/JointState")
                               for _, p in client.messages["/joint_states"])}
    qd = {stamp(m): m for m in (decode(p, "sensor_msgs/msg/JointState")
                                for _, p in client.messages["/ilc/desired"])}
    err = [decode(p, "sensor_msgs/msg/JointState") for _, p in
           client.messages["/ilc/tracking_error"]]
    assert len(err) >= 1000
    for e in err:
        t = stamp(e)
        np.testing.assert_array_equal(e.position, qd[t].position - q[t].position)
        np.testing.assert_array_equal(e.velocity, qd[t].velocity - q[t].velocity)
    # q_d(0) of the paper's trajectory is the rest pose the plant starts from
    first = min(qd)
    np.testing.assert_allclose(qd[first].position, q[first].position, atol=1e-6)


def test_trial_rmse_channel_equals_summary(live_run: tuple[Path, Client, Any]) -> None:
    out, client, _ = live_run
    summary = json.loads((out / "summary.json").read_text())["trials"]
    seen = {}
    for _, payload in client.messages["/ilc/trial_rmse"]:
        doc = json.loads(payload)
        seen[doc["trial"]] = doc
    assert sorted(seen) == [t["index"] for t in summary] == [0, 1]
    for t in summary:
        assert seen[t["index"]]["rmse"] == t["rmse"]
        assert seen[t["index"]]["status"] == t["status"]
        assert seen[t["index"]]["samples"] == t["samples"]


def test_arm_for_the_3d_panel(live_run: tuple[Path, Client, Any]) -> None:
    import xml.etree.ElementTree as ET

    _, client, _ = live_run
    urdf = decode(client.messages["/robot_description"][0][1], "std_msgs/msg/String").data
    root = ET.fromstring(urdf)
    assert len(list(root.iter("visual"))) >= 5
    tf = [decode(p, "tf2_msgs/msg/TFMessage") for _, p in client.messages["/tf"]]
    assert len(tf) > 50
    children = {t.child_frame_id for t in tf[-1].transforms}
    assert children == {"link2", "link3", "link4", "link5"}
    static = decode(client.messages["/tf_static"][0][1], "tf2_msgs/msg/TFMessage")
    assert {t.child_frame_id for t in static.transforms} >= {"link1", "end_effector_link"}
    for t in tf[-1].transforms:  # unit quaternions
        r = t.transform.rotation
        assert abs(r.x**2 + r.y**2 + r.z**2 + r.w**2 - 1.0) < 1e-12


def test_view_run_plays_and_seeks(live_run: tuple[Path, Client, Any]) -> None:
    out, _, res = live_run
    assert res.returncode == 0
    port = free_port()
    proc = subprocess.Popen([PYTHON, str(VIEW_RUN), str(out), "--address",
                             f"127.0.0.1:{port}"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)
    client = Client(port, connect_timeout=60,
                    only={"/joint_states", "/ilc/trial_rmse", "/ilc/desired"})
    try:
        client.start()
        assert client.subscribed.wait(60), proc.stderr
        assert "playbackControl" in client.server_info["capabilities"]
        bag = bag_messages(out, "/joint_states")
        stamps = sorted(bag)
        time.sleep(0.5)
        assert not client.messages.get("/joint_states")  # paused until told to play
        client.playback(True, speed=2.0, request_id="play")
        _wait(lambda: len(client.messages.get("/joint_states", [])) >= 300)
        client.playback(False, request_id="pause")
        _wait(lambda: any(s["request_id"] == "pause" for s in client.states))
        time.sleep(0.3)
        got = [decode(p, "sensor_msgs/msg/JointState") for _, p in
               client.messages["/joint_states"]]
        assert [stamp(m) for m in got] == stamps[:len(got)]  # every sample, in order
        for m in got[::50]:
            assert np.array_equal(m.position, bag[stamp(m)].position)
        # seek into trial 1, play: the stream resumes there, with trial 0's figures
        target = stamps[-1] - 1_000_000_000
        n_before = len(client.messages["/joint_states"])
        client.playback(True, speed=1.0, seek=target, request_id="seek")
        _wait(lambda: len(client.messages["/joint_states"]) >= n_before + 50)
        seek_state = next(s for s in client.states if s["request_id"] == "seek")
        assert seek_state["did_seek"] and seek_state["time"] >= target
        after = [decode(p, "sensor_msgs/msg/JointState") for _, p in
                 client.messages["/joint_states"][n_before:]]
        assert all(stamp(m) >= target for m in after)
        assert stamp(after[0]) - target < 5_000_000
        trials = {json.loads(p)["trial"] for _, p in client.messages["/ilc/trial_rmse"]}
        assert 0 in trials
    finally:
        client.stop()
        proc.terminate()
        proc.wait(10)
    assert client.error is None, client.error


def _wait(cond: Any, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.02)


def test_stalled_and_vanished_clients_do_not_hold_the_graph(tmp_path: Path,
                                                            ros_graph: dict[str, str]) -> None:
    """One client subscribes to everything and stops reading (its socket fills); another
    disconnects mid-run. The run finishes, and its bags hold every sample."""
    import asyncio
    import threading

    import websockets

    port, out = free_port(), tmp_path / "run"
    done = threading.Event()

    async def client(vanish_after: float | None) -> None:
        while True:
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{port}", max_queue=1,
                                              subprotocols=["foxglove.sdk.v1"])  # type: ignore[list-item]
                break
            except OSError:
                await asyncio.sleep(0.05)
        while True:
            msg = json.loads(await ws.recv())
            if msg["op"] == "advertise":
                subs = [{"id": i + 1, "channelId": c["id"]} for i, c in
                        enumerate(msg["channels"])]
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                break
        if vanish_after is not None:
            await asyncio.sleep(vanish_after)
            ws.transport.abort()  # gone without a close handshake
            return
        while not done.is_set():  # never reads again: the server's queue for it fills
            await asyncio.sleep(0.1)
        ws.transport.abort()

    async def both() -> None:
        await asyncio.gather(client(None), client(1.0))

    thread = threading.Thread(target=lambda: asyncio.run(both()), daemon=True)
    thread.start()
    res = run_runner(["--mode", "lockstep", "--processes", "composed", "--config", PAPER,
                      "--iterations", "1", "--duration", "3", "--out", str(out),
                      "--no-report", "--live", f"127.0.0.1:{port}", "--set", "live.rate=0"],
                     env=ros_graph)
    done.set()
    thread.join(10)
    assert res.returncode == 0, res.stdout + res.stderr
    counts = {}
    for f in sorted(out.glob("bags/trial_*/*.mcap")):
        with f.open("rb") as fh:
            counts[f.parent.name] = sum(1 for _ in make_reader(fh).iter_messages(
                topics=["/joint_states"]))
    assert counts == {"trial_0000": 3000, "trial_0001": 3000}
