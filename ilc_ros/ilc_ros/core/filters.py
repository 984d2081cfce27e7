"""Zero-phase low-pass filtering of whole trials (the ILC Q-filter)."""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, sosfiltfilt

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcConfigError, IlcShapeError

__all__ = ["QFilter", "fill_gaps"]


class QFilter:
    """Zero-phase Butterworth low-pass with a DC gain of exactly 1.

    Parameters
    ----------
    cutoff_hz : float [Hz]
        -3 dB frequency of one pass (the forward-backward pair is -6 dB there).
    rate_hz : float [Hz]
        Sample rate of the signals it filters.
    order : int
        Butterworth order of one pass.

    Notes
    -----
    ``butter`` leaves the DC gain a few ULP away from 1; over many ILC iterations
    even that compounds, so the first section's numerator is rescaled to make the
    product of the sections' DC gains 1 to machine precision. The steady-state initial
    conditions ``sosfiltfilt`` solves for are less exact (about 1e-12 relative at a
    cut-off of 2.5 Hz in 1 kHz), so each column's first sample is taken out before
    filtering and added back after: the filter is linear with unit DC gain, so this is
    the same filter, and a constant passes bit for bit.
    """

    def __init__(self, cutoff_hz: float, rate_hz: float, order: int = 2) -> None:
        if not 0 < cutoff_hz < rate_hz / 2:
            raise IlcConfigError(
                "learning.q_cutoff", cutoff_hz, f"must be in (0, {rate_hz / 2}) Hz (Nyquist)"
            )
        if not 1 <= order <= 8:
            raise IlcConfigError("learning.q_order", order, "must be in 1..8")
        sos = butter(order, cutoff_hz, btype="low", fs=rate_hz, output="sos")
        dc = np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1))
        sos[0, :3] /= dc
        self.sos = sos
        self.cutoff_hz = cutoff_hz
        self.rate_hz = rate_hz
        self.order = order

    def __call__(self, x: FloatArray) -> FloatArray:
        """Filter ``x`` (N, n) along time (axis 0); returns an (N, n) array.

        Raises
        ------
        IlcShapeError
            If ``x`` is not 2-D.
        """
        arr = np.asarray(x, dtype=np.float64)
        if arr.ndim != 2:
            raise IlcShapeError(f"x: expected (N, n), got {arr.shape}")
        padlen = min(3 * (2 * len(self.sos) + 1), arr.shape[0] - 1)
        x0 = arr[:1]
        return np.asarray(sosfiltfilt(self.sos, arr - x0, axis=0, padlen=padlen) + x0)


def fill_gaps(x: FloatArray) -> tuple[FloatArray, int]:
    """Fill NaN rows of ``x`` (N, n) by linear interpolation in the row index.

    Used for samples a real-time trial lost (a feedback message that never came):
    learning from a gap-free estimate beats learning zeros there.

    Returns
    -------
    filled : (N, n) ndarray
    missing : int
        How many rows were filled.

    Raises
    ------
    IlcShapeError
        If ``x`` is not 2-D or every row is missing.
    """
    arr = np.array(x, dtype=np.float64)
    if arr.ndim != 2:
        raise IlcShapeError(f"x: expected (N, n), got {arr.shape}")
    bad = ~np.all(np.isfinite(arr), axis=1)
    missing = int(bad.sum())
    if missing == 0:
        return arr, 0
    if missing == arr.shape[0]:
        raise IlcShapeError("every row is missing; nothing to interpolate from")
    idx = np.arange(arr.shape[0])
    for j in range(arr.shape[1]):
        arr[bad, j] = np.interp(idx[bad], idx[~bad], arr[~bad, j])
    return arr, missing
