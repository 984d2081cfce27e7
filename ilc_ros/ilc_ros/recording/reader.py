"""Read a trial bag back into numpy arrays on the trial's time grid (no ROS needed).

Conventions (:mod:`ilc_ros.transport.topics`; docs/design.md, section 2):

- ``/ilc/reference`` (JointTrajectory) defines the grid: ``header.stamp`` = trial start
  ``start_ns``; point ``i`` has ``time_from_start = i * period_ns`` and holds q_d, q̇_d, q̈_d
  at sample ``i``; ``N`` = number of points; its ``joint_names`` fix the joint order.
- A stamped message (JointState) belongs to sample ``i = (stamp - start_ns) // period_ns``
  when the stamp lies exactly on the grid and ``0 <= i < N``; joints are matched by name.
- ``/ilc/feedforward`` and ``/ilc/feedforward_next`` (Float64MultiArray) hold an (N, n)
  row-major array with layout ``[samples N, joints n]`` in the reference's joint order.
- ``/ilc/trial_events`` (String) holds one JSON object per message.

Messages are decoded with rosbags' CDR deserializer and the bag's own message definitions
(whose RIHS01 hashes rosbags checks against ``metadata.yaml``), through
:func:`deserialize_cdr`, which accepts slack bytes after the message:
``rclpy.serialization.serialize_message`` (rmw_fastrtps' ``rmw_serialize``) returns the
*estimated* size, 8 bytes more than the data for a JointState with empty arrays and 12 per
trajectory point, and rosbags' ``Typestore.deserialize_cdr`` rejects more than 3.
"""


from __future__ import annotations

from collections.abc import Collection
from pathlib import Path

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.recording.bag import RMSE_TOPICS, TRUE_JOINT_STATES, OpenBag, deserialize_cdr
from ilc_ros.recording.catalog import (
    list_trial_bags,
    read_config_yaml,
    summary_rmse,
    trial_index_of,
)
from ilc_ros.recording.record import TrialRecord, rmse_present
from ilc_ros.transport import topics as tp

__all__ = [
    "TrialRecord",
    "read_trial_bag",
    "rmse_from_bag",
    "list_trial_bags",
    "read_config_yaml",
    "trial_index_of",
    "RMSE_TOPICS",
    "TRUE_JOINT_STATES",
    "summary_rmse",
    "deserialize_cdr",
]



def read_trial_bag(path: Path, topics: Collection[str] | None = None) -> TrialRecord:
    """Read one trial bag into a :class:`TrialRecord`.

    Parameters
    ----------
    path : Path
        A bag directory whose status is ``complete`` or ``incomplete`` (recovered).
    topics : Collection[str] or None
        Decode only these topics (the reference and the events always); the arrays of the
        others are NaN (``None`` for the optional ones). ``None`` decodes all.

    Returns
    -------
    TrialRecord

    Raises
    ------
    BagError
        The bag is interrupted (run :func:`~ilc_ros.recording.recovery.recover_bag`), being
        written, missing, has no reference, or breaks the topic conventions.
    """
    bag = OpenBag(Path(path), topics)
    n_s, n = bag.n_samples, bag.n
    missing: dict[str, int] = {}
    off_grid: dict[str, int] = {}
    dups: dict[str, int] = {}
    malformed: dict[str, int] = {}

    def field_of(topic: str, attr: str) -> FloatArray:
        st = bag.states(topic)
        if st is None:
            missing[topic] = n_s
            return np.full((n_s, n), np.nan)
        missing[topic] = int(n_s - st.seen.sum())
        off_grid[topic] = st.off_grid
        dups[topic] = st.duplicates
        malformed[topic] = st.malformed
        return np.asarray(getattr(st, attr))

    q, q_source = bag.q()
    if q_source != tp.TRUE_TRAJECTORY:
        field_of(q_source, "position")  # its counts
    else:
        missing[q_source] = int(np.isnan(q[:, 0]).sum())
    cmd_msgs = [(ts, m) for ts, m in bag.msgs(tp.COMMANDS)
                if len(m.data) == n and np.all(np.isfinite(np.asarray(m.data)))]
    malformed[tp.COMMANDS] = len(bag.msgs(tp.COMMANDS)) - len(cmd_msgs)
    commands = np.full((len(cmd_msgs), n), np.nan)
    for k, (_, m) in enumerate(cmd_msgs):
        commands[k] = m.data
    has_total = bag.counts.get(tp.EFFORT_TOTAL, 0) > 0 and bag.states(tp.EFFORT_TOTAL) is not None
    return TrialRecord(
        path=bag.path, status=bag.status, trial=bag.trial, joints=bag.joints,
        start_ns=bag.start_ns, period_ns=bag.period_ns,
        t=np.asarray(np.arange(n_s, dtype=np.int64) * bag.period_ns * 1e-9, dtype=np.float64),
        q_des=bag.q_des, qd_des=bag.qd_des, qdd_des=bag.qdd_des, q=q, q_source=q_source,
        q_meas=field_of(tp.JOINT_STATES, "position"),
        qd_meas=field_of(tp.JOINT_STATES, "velocity"),
        tau_id=field_of(tp.EFFORT_ID, "effort"), tau_fb=field_of(tp.EFFORT_FB, "effort"),
        tau_ilc=field_of(tp.EFFORT_ILC, "effort"),
        tau_total=field_of(tp.EFFORT_TOTAL, "effort") if has_total else None,
        commands=commands,
        commands_log_ns=np.array([ts for ts, _ in cmd_msgs], dtype=np.int64),
        feedforward_used=bag.matrix(tp.FEEDFORWARD, after_start=False, last=True),
        feedforward_next=bag.matrix(tp.FEEDFORWARD_NEXT, after_start=True, last=True),
        events=bag.events, config=bag.config, config_yaml=bag.config_yaml,
        message_counts=dict(bag.counts), missing=missing, off_grid=off_grid, duplicates=dups,
        malformed=malformed, scored_from=bag.scored_from,
    )


def rmse_from_bag(path: Path) -> FloatArray:
    """Per-joint RMSE of a trial recomputed from its bag alone, as the runner computes it.

    ``ilc_ros.core.metrics.rmse(q_des, q)`` over samples 0..N-1 (N = reference points)
    from the end of the run-up (``trial.run_up``),
    with q_des from ``/ilc/reference`` and q the plant's true positions
    (``/sim/true_trajectory``, else ``/sim/true_joint_states``), else the measured
    ``/joint_states`` (hardware); the float64 values of the messages, unchanged. Samples
    without a position are left out, as the iteration manager does.

    Parameters
    ----------
    path : Path
        A trial bag directory.

    Returns
    -------
    (n,) ndarray [rad]
        In the reference's joint order; NaN if no sample has a position.
    """
    bag = OpenBag(Path(path), (tp.TRUE_TRAJECTORY,))  # sim runs: one message holds all of q
    q, source = bag.q()
    if source != tp.TRUE_TRAJECTORY:
        bag = OpenBag(Path(path), RMSE_TOPICS)
        q, _ = bag.q()
    return rmse_present(bag.q_des, q, bag.scored_from)
