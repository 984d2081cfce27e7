"""Tracking metrics over one trial."""

from __future__ import annotations

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcShapeError

__all__ = ["rmse", "max_abs_error", "PAPER_TABLE2"]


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


#: The paper's Table 2 (RMSE, rad) for joint1..joint4: before learning, after 10 iterations.
PAPER_TABLE2: dict[str, tuple[float, ...]] = {
    "before": (0.0145, 0.0217, 0.0262, 0.0191),
    "after_10": (0.0008, 0.0015, 0.0016, 0.0012),
}
