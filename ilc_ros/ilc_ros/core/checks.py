"""Input-checking helpers used at the core's boundary (in the spirit of python-control)."""

from __future__ import annotations

import importlib
import zlib
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ilc_ros.core.errors import IlcShapeError, IlcValueError

FloatArray = NDArray[np.float64]

__all__ = ["FloatArray", "as_vector", "as_matrix", "check_finite", "clip", "array_crc"]


def _clip_ufunc() -> Any:
    """The ufunc np.clip ends in, without np.clip's Python-level dispatch.

    That dispatch costs about 1.3 us a call, which the per-sample loop pays several
    times; the ufunc is the same loop, so the results are bit-identical.
    """
    for name in ("numpy._core.umath", "numpy.core.umath"):  # numpy >= 2, numpy 1.26
        try:
            found = getattr(importlib.import_module(name), "clip", None)
        except ImportError:  # pragma: no cover
            continue
        if isinstance(found, np.ufunc):
            return found
    return np.clip  # pragma: no cover


#: ``clip(x, lo, hi)``: elementwise ``min(max(x, lo), hi)``, exactly :func:`numpy.clip`.
clip = _clip_ufunc()


def as_vector(x: Any, n: int, name: str, *, finite: bool = True) -> FloatArray:
    """Return ``x`` as a float64 vector of length ``n``.

    Parameters
    ----------
    x : array_like
        Scalar (broadcast to ``n``) or sequence of length ``n``.
    n : int
        Expected length.
    name : str
        Name used in error messages.
    finite : bool
        Reject NaN and inf when True.

    Returns
    -------
    (n,) ndarray

    Raises
    ------
    IlcShapeError
        If ``x`` is neither a scalar nor of length ``n``.
    IlcValueError
        If ``finite`` and ``x`` holds NaN or inf.
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise IlcShapeError(f"{name}: expected shape ({n},), got {arr.shape}")
    if finite:
        check_finite(arr, name)
    return arr


def as_matrix(x: Any, rows: int, cols: int, name: str) -> FloatArray:
    """Return ``x`` as a finite float64 array of shape ``(rows, cols)``.

    Raises
    ------
    IlcShapeError, IlcValueError
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape != (rows, cols):
        raise IlcShapeError(f"{name}: expected shape ({rows}, {cols}), got {arr.shape}")
    check_finite(arr, name)
    return arr


def check_finite(arr: FloatArray, name: str) -> None:
    """Raise :class:`IlcValueError` naming ``name`` if ``arr`` holds NaN or inf."""
    if not np.isfinite(arr).all():  # the method: half the cost of np.all(...) per call
        bad = np.flatnonzero(~np.isfinite(np.ravel(arr)))
        raise IlcValueError(f"{name}: non-finite value at flat index {bad[:5].tolist()}")


def array_crc(x: FloatArray) -> int:
    """CRC-32 of an array's float64 bytes: names a memory in trial events."""
    return zlib.crc32(np.ascontiguousarray(x, dtype=np.float64).tobytes())
