"""Tracking metrics over one trial."""

from __future__ import annotations

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcShapeError

__all__ = ["rmse", "max_abs_error", "score", "PAPER_EQ33", "PAPER_TABLE2"]


def _err(q_des: FloatArray, q: FloatArray) -> FloatArray:
    a = np.asarray(q_des, dtype=np.float64)
    b = np.asarray(q, dtype=np.float64)
    if a.ndim != 2 or a.shape != b.shape or a.shape[0] == 0:
        raise IlcShapeError(f"q_des {a.shape} and q {b.shape} must be equal, non-empty (N, n)")
    return a - b


def rmse(q_des: FloatArray, q: FloatArray) -> FloatArray:
    """Per-joint root-mean-square tracking error.

    Parameters
    ----------
    q_des, q : (N, n) ndarray [rad]

    Returns
    -------
    (n,) ndarray [rad]
    """
    e = _err(q_des, q)
    return np.asarray(np.sqrt(np.mean(e * e, axis=0)))


def max_abs_error(q_des: FloatArray, q: FloatArray) -> FloatArray:
    """Per-joint maximum absolute tracking error, (n,) [rad]."""
    return np.asarray(np.max(np.abs(_err(q_des, q)), axis=0))


def score(q_des: FloatArray, q: FloatArray, first: int = 0
          ) -> tuple[FloatArray, FloatArray, int]:
    """A trial's figures from the samples it has: rows of ``q`` with a NaN are missing.

    Parameters
    ----------
    q_des, q : (N, n) ndarray [rad]
        Desired and actual positions, row by row; a sample never received is a row of
        ``q`` holding a NaN.
    first : int
        Rows before it are left out (a trial's run-up, ``trial.run_up``), unless no row
        after it is present: a trial aborted in its run-up is scored on what it ran.

    Returns
    -------
    rmse, max_error : (n,) ndarray [rad]
        Over the samples present; all NaN when none is.
    count : int
        Samples present.

    Raises
    ------
    IlcShapeError
        If the shapes differ or are not (N, n).
    """
    a = np.asarray(q_des, dtype=np.float64)
    b = np.asarray(q, dtype=np.float64)
    if a.ndim != 2 or a.shape != b.shape:
        raise IlcShapeError(f"q_des {a.shape} and q {b.shape} must be equal (N, n)")
    got = ~np.isnan(b).any(axis=1)
    if first > 0 and got[first:].any():
        got[:first] = False
    count = int(np.count_nonzero(got))
    if not count:
        nan = np.full(a.shape[1], np.nan)
        return nan, nan.copy(), 0
    return rmse(a[got], b[got]), max_abs_error(a[got], b[got]), count


#: Eq. 33, the trajectory of the paper's Table 2: amplitude [rad] and omega [rad/s] per joint
#: (no phase, no offset); the schema's ``trajectory`` defaults.
PAPER_EQ33: dict[str, tuple[float, ...]] = {
    "amplitude": (2 * np.pi / 3, np.pi / 4, np.pi / 4, np.pi / 3),
    "omega": (0.4, 0.6, 1.5, 1.0),
}

#: The paper's Table 2 (RMSE, rad) for joint1..joint4: before learning, after 10 iterations.
PAPER_TABLE2: dict[str, tuple[float, ...]] = {
    "before": (0.0145, 0.0217, 0.0262, 0.0191),
    "after_10": (0.0008, 0.0015, 0.0016, 0.0012),
}
