"""One trial read back from its bag: :class:`TrialRecord`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.metrics import score

__all__ = ["TrialRecord", "rmse_present"]


@dataclass
class TrialRecord:
    """One trial read back from its bag, on the trial's time grid.

    Arrays are float64; a sample with no message is NaN (see :attr:`missing`).

    Attributes
    ----------
    path : Path
        The bag directory.
    status : str
        :func:`~ilc_ros.recording.recovery.bag_status` of the bag (``complete`` or
        ``incomplete``).
    trial : int or None
        Trial index (from the bag, else the start event, else the directory name).
    joints : list of str
        Joint names, in the reference's order (the column order of every (N, n) array).
    start_ns : int
        Trial start [ns] (the reference's ``header.stamp``).
    period_ns : int
        Control period [ns].
    t : (N,) ndarray [s]
        ``i * period_ns * 1e-9``.
    q_des, qd_des, qdd_des : (N, n) ndarray [rad, rad/s, rad/s²]
        The desired trajectory from ``/ilc/reference``.
    q : (N, n) ndarray [rad]
        The joint positions the RMSE is taken of, as the runner takes them: the plant's true
        positions, ``/sim/true_trajectory`` (the (N, n) matrix the plant publishes after the
        trial: the last one received after the start event) or else
        ``/sim/true_joint_states``; else the measured ``/joint_states`` (hardware).
        :attr:`q_source` says which.
    q_source : str
    q_meas, qd_meas : (N, n) ndarray [rad, rad/s]
        ``/joint_states`` position and velocity (the measurement the controllers saw).
    tau_id, tau_fb, tau_ilc : (N, n) ndarray [N·m]
        The ``/ilc/effort/*`` contributions per sample.
    tau_total : (N, n) ndarray [N·m] or None
        ``/ilc/effort/total`` (the mixer's saturated command); None if not in the bag.
    commands : (M, n) ndarray [N·m]
        ``/effort_controller/commands`` in receive order (unstamped, so not on the grid).
    commands_log_ns : (M,) ndarray of int64 [ns]
        Their receive times.
    feedforward_used : (N, n) ndarray [N·m] or None
        ``/ilc/feedforward``: the memory played in this trial (the last one received
        before the trial's start event, else the first one).
    feedforward_next : (N, n) ndarray [N·m] or None
        ``/ilc/feedforward_next``: the memory the law computed after this trial (the last
        one received after the start event).
    events : list of dict
        ``/ilc/trial_events`` in receive order.
    config : dict
        The experiment configuration stored in the bag ({} if none).
    config_yaml : str
    message_counts : dict of str to int
        Messages per topic in the bag.
    missing : dict of str to int
        Per grid topic (and the :attr:`q` source), samples ``0..N-1`` without a message.
    off_grid : dict of str to int
        Per grid topic, messages whose stamp is not on the grid or outside ``0..N-1``.
    duplicates : dict of str to int
        Per grid topic, messages for a sample that already had one (the first one
        wins: a foreign publisher copying a sample's stamp comes after it).
    malformed : dict of str to int
        Per topic, messages skipped as a node would reject them: a configured joint
        missing, a field's length unlike the names', a non-finite value (what a fuzzer
        or a foreign publisher on the topic leaves in a bag).
    """

    path: Path
    status: str
    trial: int | None
    joints: list[str]
    start_ns: int
    period_ns: int
    t: FloatArray
    q_des: FloatArray
    qd_des: FloatArray
    qdd_des: FloatArray
    q: FloatArray
    q_source: str
    q_meas: FloatArray
    qd_meas: FloatArray
    tau_id: FloatArray
    tau_fb: FloatArray
    tau_ilc: FloatArray
    tau_total: FloatArray | None
    commands: FloatArray
    commands_log_ns: np.ndarray
    feedforward_used: FloatArray | None
    feedforward_next: FloatArray | None
    events: list[dict[str, Any]]
    config: dict[str, Any]
    config_yaml: str
    message_counts: dict[str, int]
    missing: dict[str, int] = field(default_factory=dict)
    off_grid: dict[str, int] = field(default_factory=dict)
    duplicates: dict[str, int] = field(default_factory=dict)
    malformed: dict[str, int] = field(default_factory=dict)
    scored_from: int = 0  #: first sample of the trial's figures (after ``trial.run_up``)

    @property
    def n_samples(self) -> int:
        """N, the number of reference points."""
        return int(self.q_des.shape[0])

    @property
    def n_joints(self) -> int:
        """n, the number of joints."""
        return len(self.joints)

    def rmse(self) -> FloatArray:
        """Per-joint RMSE of :attr:`q` against :attr:`q_des`, (n,) [rad].

        :func:`ilc_ros.core.metrics.rmse` over samples 0..N-1 after the run-up
        (``trial.run_up``), leaving out samples without a position (none in a complete
        trial), as the iteration manager does.
        """
        return rmse_present(self.q_des, self.q, self.scored_from)




def rmse_present(q_des: FloatArray, q: FloatArray, first: int = 0) -> FloatArray:
    """RMSE over the samples that have a position from sample ``first`` (after the run-up),
    as the iteration manager scores them."""
    return score(q_des, q, first)[0]
