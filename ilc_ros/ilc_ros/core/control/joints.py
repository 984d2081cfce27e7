"""Per-joint values in the configured joint order, whatever order a message names them in."""

from __future__ import annotations

import array
import math
from collections.abc import Sequence

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcShapeError, IlcValueError

__all__ = ["JointMap"]


class JointMap:
    """Reorders a message's per-joint values into the configured joint order.

    Parameters
    ----------
    joints : sequence of str
        Configured order.

    Notes
    -----
    The permutation is cached per name list, so a publisher that always sends the same
    names (every ros2_control broadcaster) costs one list comparison per message.
    """

    def __init__(self, joints: Sequence[str]) -> None:
        self.joints = list(joints)
        self._names: list[str] | None = None
        self._idx: np.ndarray | None = None
        self._identity = False

    def _update(self, names: Sequence[str]) -> None:
        names = list(names)
        missing = [j for j in self.joints if j not in names]
        if missing:
            raise IlcShapeError(f"joints {missing} missing from message names {names}")
        self._names = names
        self._idx = np.asarray([names.index(j) for j in self.joints], dtype=np.intp)
        self._identity = names == self.joints

    def take(self, names: Sequence[str], values: Sequence[float], field: str) -> FloatArray:
        """``values`` (len(names),) as an (n,) array in configured order.

        Raises
        ------
        IlcShapeError
            A configured joint is missing, or ``values`` and ``names`` differ in length.
        IlcValueError
            A value is NaN or inf.
        """
        if self._names is None or list(names) != self._names:
            self._update(names)
        if len(values) != len(names):
            raise IlcShapeError(f"{field}: {len(values)} values for {len(names)} names")
        # One float sum catches NaN and inf (and absurd magnitudes that overflow it).
        if not math.isfinite(sum(values)):
            raise IlcValueError(f"{field}: non-finite value {list(values)}")
        arr = np.frombuffer(values, dtype=np.float64) if isinstance(values, array.array) \
            else np.asarray(values, dtype=np.float64)
        return arr.copy() if self._identity else arr[self._idx]
