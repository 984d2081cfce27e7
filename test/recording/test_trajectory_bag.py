"""A trajectory-interface trial bag (synthetic, no ROS node): the reader scores the arm's
off-grid samples as the trials do, and the export replays the trajectory sent."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import yaml
from ilc_ros.core.config.schema import load_config
from ilc_ros.core.laws.reference_ilc import resample
from ilc_ros.core.metrics import score
from ilc_ros.core.protocol.jtc_plan import make_learner
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.recording import TrialBagWriter, rmse_from_bag
from ilc_ros.recording.export import best_trial, export_trial, sent_trajectory
from ilc_ros.testing.synth import event, joint_state
from ilc_ros.transport.joint_trajectory import from_yaml, points_from_msg, points_msg
from ilc_ros.transport.messages import reference_msg
from ilc_ros.transport.topics import trajectory_recorded
from rclpy.serialization import serialize_message

ROOT = Path(__file__).resolve().parents[2]
TOPIC = "/arm_controller/joint_trajectory"
START = 1_765_000_000_000_000_000


def write_bag(run: Path) -> tuple[Experiment, np.ndarray, object]:
    cfg = load_config(ROOT / "config" / "hardware_trajectory.yaml", ["trial.duration=2.0"])
    exp = Experiment(cfg)
    dq = np.full((exp.n_samples, 4), 0.002)
    sent = make_learner(exp).points(dq, START)
    msgs = [(TOPIC, serialize_message(points_msg(sent, exp.joints)), START - 10**9),
            ("/ilc/reference", serialize_message(reference_msg(exp.knots, exp.joints, START)),
             START - 10**9),
            ("/ilc/trial_events", event(event="start", trial=0, start_ns=START), START - 10**9)]
    rng = np.random.default_rng(1)
    stamps = START - 7_000_000 + np.arange(215) * 10_000_000  # 3 ms off the grid
    q = np.sin(np.arange(215)[:, None] * 0.01 + np.arange(4)) * 0.1 + \
        1e-3 * rng.standard_normal((215, 4))
    order = ["joint3", "joint1", "joint4", "joint2"]
    cols = [exp.joints.index(j) for j in order]
    for s, row in zip(stamps.tolist(), q, strict=True):
        msgs.append(("/joint_states", joint_state(s, order, row[cols]), s))
    cfg_yaml = yaml.safe_dump(cfg.to_dict(), sort_keys=False)
    bag = run / "bags" / "trial_0000"
    with TrialBagWriter(bag, trajectory_recorded(TOPIC), cfg_yaml,
                        ("/ilc/reference",), trial=0) as w:
        for topic, data, t in sorted(msgs, key=lambda m: m[2]):
            w.write(topic, data, t, t)
    (run / "summary.json").write_text(json.dumps({"trials": [
        {"index": 0, "status": "learning", "rmse": [0.01] * 4}]}))
    grid_q = resample(stamps, q, START, exp.period_ns, exp.n_samples,
                      round(cfg.safety.watchdog_timeout * 1e9))
    return exp, grid_q, sent


def test_reader_scores_off_grid_samples_as_the_trials_do(tmp_path: Path) -> None:
    exp, grid_q, _ = write_bag(tmp_path)
    expected = score(exp.ref.q, grid_q)[0]
    np.testing.assert_allclose(rmse_from_bag(tmp_path / "bags" / "trial_0000"), expected,
                               rtol=1e-12)


def test_export_round_trips_through_rclpy_and_matches_the_bag(tmp_path: Path) -> None:
    exp, _, sent = write_bag(tmp_path)
    assert best_trial(tmp_path) == 0
    y, c, topic = export_trial(tmp_path, lead_in=2.0)
    assert topic == TOPIC and y.parent == tmp_path / "export"
    from_bag, joints, _ = sent_trajectory(tmp_path / "bags" / "trial_0000")
    assert joints == exp.joints and np.array_equal(from_bag.q, sent.q)
    msg = from_yaml(y.read_text())  # a trajectory_msgs/JointTrajectory, field by field
    assert msg.header.stamp.sec == 0 and msg.header.stamp.nanosec == 0
    replay = points_from_msg(msg, joints)
    assert np.array_equal(replay.t_ns, sent.t_ns + 2_000_000_000)
    assert np.array_equal(replay.q, sent.q) and np.array_equal(replay.qd, sent.qd)
    rows = list(csv.reader(c.open()))
    table = np.array(rows[1:], dtype=np.float64)
    assert len(rows[0]) == 1 + 12 and table.shape == (len(sent.t_ns), 13)
    np.testing.assert_allclose(table[:, 0], sent.t_ns * 1e-9, rtol=0, atol=1e-12)
    assert np.array_equal(table[:, 1:5], sent.q) and np.array_equal(table[:, 9:13], sent.qdd)
