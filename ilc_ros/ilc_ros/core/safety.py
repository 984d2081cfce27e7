"""The trial's safety envelope: when a trial must be aborted (ISSUE #5, ARCHITECTURE §5).

A trial is aborted when the measured tracking error exceeds ``safety.max_tracking_error``
on a joint, or a joint comes closer to a position limit than ``safety.limit_margin``.
An aborted trial never updates the ILC memory; the arm is then held (PD plus gravity
at the position where the hold began), which the mixer does in real time and on
hardware. The offline runner and the PD node call the same :meth:`Envelope.check`, so
lockstep and offline abort at the same sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.checks import FloatArray, as_vector
from ilc_ros.core.errors import IlcConfigError

__all__ = ["Envelope"]


@dataclass(frozen=True)
class Envelope:
    """Bounds a running trial must stay inside.

    Parameters
    ----------
    lower, upper : (n,) ndarray [rad]
        Joint position limits.
    margin : float [rad]
        Required distance from a limit; 0 checks the limits themselves.
    max_error : (n,) ndarray [rad]
        Largest allowed ``|q_d - q|`` per joint.
    """

    lower: FloatArray
    upper: FloatArray
    margin: float
    max_error: FloatArray
    _lo: FloatArray = field(init=False, repr=False)
    _hi: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.lower)
        for name, v in (("upper", self.upper), ("max_error", self.max_error)):
            as_vector(v, n, f"safety envelope {name}")
        if not (self.margin >= 0.0 and np.isfinite(self.margin)):
            raise IlcConfigError("safety.limit_margin", self.margin, "must be finite and >= 0")
        if not np.all(np.asarray(self.max_error) > 0.0):
            raise IlcConfigError("safety.max_tracking_error", list(self.max_error),
                                 "must be > 0 on every joint")
        # Checked every sample: the bounds once, here.
        object.__setattr__(self, "_lo", np.asarray(self.lower) + self.margin)
        object.__setattr__(self, "_hi", np.asarray(self.upper) - self.margin)

    def check(self, q_des: FloatArray, q: FloatArray, limits: bool = True) -> str | None:
        """Why the sample breaks the envelope, or None when it does not.

        Parameters
        ----------
        q_des, q : (n,) ndarray [rad]
            Desired and measured positions of one sample.
        limits : bool
            Check the limit margin too. A homing move skips it: it starts wherever the
            arm is, possibly against a stop, and heads inside the limits.

        Returns
        -------
        str or None
            A one-line reason naming the joint index, the value and the bound.
        """
        err = np.abs(q_des - q)
        bad = err > self.max_error
        if bad.any():
            j = int(np.argmax(bad))
            return (f"tracking error {err[j]:.4f} rad on joint {j} exceeds "
                    f"{self.max_error[j]:.4f} rad")
        if not limits:
            return None
        lo, hi = q < self._lo, q > self._hi
        if lo.any() or hi.any():
            j = int(np.argmax(lo | hi))
            lim = self.lower[j] if lo[j] else self.upper[j]
            return (f"joint {j} at {q[j]:.4f} rad is within {self.margin:.4f} rad of its "
                    f"limit {lim:.4f} rad")
        return None
