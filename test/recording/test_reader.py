"""read_trial_bag / rmse_from_bag: arrays on the grid, exact RMSE, sources, gaps, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ilc_ros.core.metrics import rmse
from ilc_ros.recording import (
    BagError,
    TrialBagWriter,
    list_trial_bags,
    read_trial_bag,
    rmse_from_bag,
    trial_index_of,
)
from ilc_ros.recording.reader import TRUE_JOINT_STATES
from ilc_ros.testing import synth
from ilc_ros.transport import topics as tp

from .conftest import bag_of


def _write(bag: Path, msgs: list[tuple[str, bytes, int, int]], trial: int) -> Path:
    with TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=trial) as w:
        for topic, data, log_ns, pub_ns in msgs:
            w.write(topic, data, log_ns, pub_ns)
    return bag


def test_arrays_are_exact(run: tuple[Path, list[synth.Trial]]) -> None:
    run_dir, trials = run
    for tr in trials:
        rec = read_trial_bag(bag_of(run_dir, tr.index))
        n_s = tr.q_des.shape[0]
        assert rec.trial == tr.index and rec.status == "complete"
        assert rec.joints == synth.JOINTS
        assert rec.start_ns == tr.start_ns and rec.period_ns == synth.PERIOD_NS
        assert rec.n_samples == n_s and rec.n_joints == 4
        assert np.array_equal(rec.t, np.arange(n_s) * synth.PERIOD_NS * 1e-9)
        for got, want in ((rec.q_des, tr.q_des), (rec.qd_des, tr.qd_des),
                          (rec.qdd_des, tr.qdd_des), (rec.q, tr.q_true),
                          (rec.q_meas, tr.q_meas), (rec.qd_meas, tr.qd_meas),
                          (rec.tau_id, tr.tau_id), (rec.tau_fb, tr.tau_fb),
                          (rec.tau_ilc, tr.tau_ilc), (rec.tau_total, tr.tau_total),
                          (rec.commands, tr.tau_total), (rec.feedforward_used, tr.tau_ilc),
                          (rec.feedforward_next, tr.ff_next)):
            assert got is not None and got.dtype == np.float64 and got.shape == want.shape
            assert np.array_equal(got, want)
        assert rec.q_source == tp.TRUE_TRAJECTORY
        assert rec.commands_log_ns.shape == (n_s,)
        assert set(rec.missing.values()) == {0}
        assert set(rec.off_grid.values()) == {0} and set(rec.duplicates.values()) == {0}
        assert rec.message_counts == {t: tr.counts.get(t, 0) for t in synth.TOPICS}
        assert [e["event"] for e in rec.events] == [
            "ready"] * 4 + ["start", "plant_done", "end", "learned"]
        assert rec.events[4]["start_ns"] == tr.start_ns
        assert rec.config["trial"]["rate"] == 1000.0


def test_rmse_from_bag_is_exact(run: tuple[Path, list[synth.Trial]]) -> None:
    """Bit-identical to metrics.rmse on the arrays that were serialized."""
    run_dir, trials = run
    for tr in trials:
        r = rmse_from_bag(bag_of(run_dir, tr.index))
        assert r.shape == (4,) and r.dtype == np.float64
        assert np.array_equal(r, rmse(tr.q_des, tr.q_true))
        assert np.array_equal(read_trial_bag(bag_of(run_dir, tr.index)).rmse(), r)
    assert rmse_from_bag(bag_of(run_dir, 2))[0] < rmse_from_bag(bag_of(run_dir, 0))[0]


def test_stale_latched_true_trajectory_is_ignored(run: tuple[Path, list[synth.Trial]]) -> None:
    """Trial 1's bag starts with trial 0's latched /sim/true_trajectory; q is trial 1's."""
    run_dir, trials = run
    rec = read_trial_bag(bag_of(run_dir, 1))
    assert rec.message_counts[tp.TRUE_TRAJECTORY] == 2
    assert np.array_equal(rec.q, trials[1].q_true)
    assert not np.array_equal(rec.q, trials[0].q_true)


def test_q_source_fallbacks(tmp_path: Path) -> None:
    tr = synth.make_trial(1, n_samples=60)
    # no true trajectory: per-sample true states (joints listed in reverse order)
    bag = _write(tmp_path / "trial_0001",
                 synth.trial_messages(tr, true_trajectory=False), 1)
    rec = read_trial_bag(bag)
    assert rec.q_source == TRUE_JOINT_STATES
    assert np.array_equal(rec.q, tr.q_true)
    assert np.array_equal(rmse_from_bag(bag), rmse(tr.q_des, tr.q_true))
    # neither (hardware): the measured positions
    bag = _write(tmp_path / "trial_0002",
                 synth.trial_messages(tr, true_trajectory=False, true_states=False), 1)
    rec = read_trial_bag(bag)
    assert rec.q_source == tp.JOINT_STATES
    assert np.array_equal(rec.q, tr.q_meas)
    assert np.array_equal(rmse_from_bag(bag), rmse(tr.q_des, tr.q_meas))


def test_missing_off_grid_and_duplicate_samples(tmp_path: Path) -> None:
    tr = synth.make_trial(0, n_samples=80)
    drop = {5, 6, 40}
    msgs = []
    for m in synth.trial_messages(tr, true_trajectory=False):
        topic, pub_ns = m[0], m[3]
        i = (pub_ns - tr.start_ns) // synth.PERIOD_NS
        if topic in (TRUE_JOINT_STATES, tp.JOINT_STATES) and i in drop:
            continue
        msgs.append(m)
    st = tr.start_ns + 10 * synth.PERIOD_NS
    msgs.append((tp.EFFORT_ID, synth.joint_state(st + 1, synth.JOINTS, effort=np.ones(4)),
                 st + 5, st + 1))  # between two samples
    msgs.append((tp.EFFORT_ID, synth.joint_state(st + 10**9, synth.JOINTS, effort=np.ones(4)),
                 st + 6, st + 10**9))  # after the trial
    msgs.append((tp.EFFORT_ID, synth.joint_state(st, synth.JOINTS, effort=tr.tau_id[10]),
                 st + 7, st))  # sample 10 again
    rec = read_trial_bag(_write(tmp_path / "trial_0000", msgs, 0))
    assert rec.q_source == TRUE_JOINT_STATES
    assert rec.missing[TRUE_JOINT_STATES] == rec.missing[tp.JOINT_STATES] == len(drop)
    assert np.isnan(rec.q[sorted(drop)]).all() and np.isnan(rec.q_meas[5]).all()
    assert rec.off_grid[tp.EFFORT_ID] == 2 and rec.duplicates[tp.EFFORT_ID] == 1
    assert np.array_equal(rec.tau_id, tr.tau_id)
    keep = np.array([i not in drop for i in range(80)])
    want = rmse(tr.q_des[keep], tr.q_true[keep])
    assert np.array_equal(rec.rmse(), want)
    assert np.array_equal(rmse_from_bag(tmp_path / "trial_0000"), want)


def test_malformed_messages_are_skipped_and_counted(tmp_path: Path) -> None:
    tr = synth.make_trial(0, n_samples=40)
    msgs = list(synth.trial_messages(tr, true_trajectory=False))
    st = tr.start_ns + 7 * synth.PERIOD_NS
    bad = [synth.joint_state(st, ["a", "b", "c", "d"], position=np.zeros(4)),
           synth.joint_state(st, synth.JOINTS, position=np.array([0.0, np.nan, 0.0, 0.0])),
           synth.joint_state(st, synth.JOINTS, position=np.array([1.0, 2.0, 3.0, 4.0]))]
    # a foreign publisher's copies of sample 7's stamp, logged after the sample itself
    msgs += [(tp.JOINT_STATES, b, st + 10**6 + k, st) for k, b in enumerate(bad)]
    rec = read_trial_bag(_write(tmp_path / "trial_0000", msgs, 0))
    assert rec.malformed[tp.JOINT_STATES] == 2 and rec.duplicates[tp.JOINT_STATES] == 1
    assert np.array_equal(rec.q_meas[7], tr.q_meas[7])  # the first, the plant's, wins


def test_partial_topic_selection(run: tuple[Path, list[synth.Trial]]) -> None:
    run_dir, trials = run
    rec = read_trial_bag(bag_of(run_dir, 0), topics=[tp.TRUE_TRAJECTORY])
    assert np.array_equal(rec.q, trials[0].q_true)
    assert np.isnan(rec.tau_fb).all() and rec.tau_total is None
    assert rec.feedforward_used is None and rec.missing[tp.EFFORT_FB] == 500


def test_reference_errors(tmp_path: Path) -> None:
    tr = synth.make_trial(0, n_samples=30)
    msgs = [m for m in synth.trial_messages(tr) if m[0] != tp.REFERENCE]
    with pytest.raises(BagError, match="no /ilc/reference"):
        read_trial_bag(_write(tmp_path / "trial_0000", msgs, 0))
    # a reference stamped with another start than the start event
    bad = synth.reference(tr.start_ns + 1, tr.q_des, tr.qd_des, tr.qdd_des)
    with pytest.raises(BagError, match="start_ns"):
        read_trial_bag(_write(tmp_path / "trial_0001",
                              [(tp.REFERENCE, bad, tr.start_ns - 1, tr.start_ns), *msgs], 0))
    # a feedforward of the wrong shape
    ff = synth.matrix(np.zeros((29, 4)))
    msgs2 = [(t, ff if t == tp.FEEDFORWARD else d, lg, pb)
             for t, d, lg, pb in synth.trial_messages(tr)]
    with pytest.raises(BagError, match="layout"):
        read_trial_bag(_write(tmp_path / "trial_0002", msgs2, 0))


def test_reference_short_of_the_trial_is_rejected(tmp_path: Path) -> None:
    # /ilc/reference carries knots; the trial's grid (0.5 s at 1 kHz, from the bag's
    # config) must lie inside them.
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    m = JointTrajectory(joint_names=synth.JOINTS)
    for t_ns in (0, 1_000_000, 2_500_000):
        p = JointTrajectoryPoint(positions=[0.0] * 4, velocities=[0.0] * 4,
                                 accelerations=[0.0] * 4)
        p.time_from_start.nanosec = t_ns
        m.points.append(p)
    bag = _write(tmp_path / "trial_0000", [(tp.REFERENCE, serialize_message(m), 1, 0)], 0)
    with pytest.raises(BagError, match="outside the knots"):
        read_trial_bag(bag)


def test_interrupted_and_missing_bags_raise(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="missing"):
        read_trial_bag(tmp_path / "nothing")
    bag = tmp_path / "trial_0000"
    w = TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=0)
    with pytest.raises(BagError, match="writing"):
        read_trial_bag(bag)
    w._file.close_unfinished()  # the state a SIGKILL leaves
    with pytest.raises(BagError, match="recover_bag"):
        read_trial_bag(bag)


def test_list_trial_bags(tmp_path: Path) -> None:
    assert list_trial_bags(tmp_path) == []
    for name in ("trial_0010", "trial_0002", "trial_0000", "notes", "trial_x"):
        (tmp_path / "bags" / name).mkdir(parents=True)
    (tmp_path / "bags" / "trial_0003").write_text("a file, not a bag")
    got = list_trial_bags(tmp_path)
    assert [p.name for p in got] == ["trial_0000", "trial_0002", "trial_0010"]
    assert [trial_index_of(p) for p in got] == [0, 2, 10]
