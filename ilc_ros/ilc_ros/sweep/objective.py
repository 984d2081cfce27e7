"""What a sweep minimises: one number per run of trials 0..N, from its per-trial RMSE.

``--objective`` is one of

* ``worst`` or ``worst@K``: the worst joint's RMSE at trial K [rad] (default the last);
* ``mean`` or ``mean@K``: the joints' mean RMSE at trial K [rad];
* ``trials@TARGET``: the first trial whose worst-joint RMSE is <= TARGET [rad]
  (N + 1 when no trial reaches it) [trials];
* ``regrowth``: the largest relative rise of the worst-joint RMSE above its lowest value
  in an earlier trial, ``max_k (w_k / min_{j<k} w_j) - 1`` (0 for a monotone run) [-].

A point run over several seeds scores the mean (``--aggregate mean``) or the worst
(``max``) of its seeds; a failed seed fails the point.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ilc_ros.core.errors import IlcConfigError

__all__ = ["Objective", "parse_objective", "AGGREGATES"]

AGGREGATES = ("mean", "max")
_SPEC = re.compile(r"^(worst|mean|trials|regrowth)(?:@(.+))?$")


@dataclass(frozen=True)
class Objective:
    """A parsed ``--objective``.

    Attributes
    ----------
    kind : {"worst", "mean", "trials", "regrowth"}
    trial : int or None
        K of ``worst@K``/``mean@K``; None: the last trial.
    target : float or None
        TARGET of ``trials@TARGET`` [rad].
    """

    kind: str
    trial: int | None = None
    target: float | None = None

    @property
    def label(self) -> str:
        """Axis label with the unit."""
        if self.kind == "trials":
            return f"trials to worst-joint RMSE <= {self.target:g} rad"
        if self.kind == "regrowth":
            return "regrowth of worst-joint RMSE [-]"
        at = "last trial" if self.trial is None else f"trial {self.trial}"
        return f"{self.kind}-joint RMSE at {at} [rad]"

    def __call__(self, rmse: Sequence[Sequence[float]], iterations: int) -> float:
        """The objective of one run.

        Parameters
        ----------
        rmse : (trials, n) array-like [rad]
            Per-trial, per-joint RMSE of the trials that ran.
        iterations : int
            N: trials 0..N were asked for.

        Returns
        -------
        float
            NaN when the trial it needs did not run.
        """
        r = np.asarray(rmse, dtype=np.float64)
        if r.ndim != 2 or r.shape[0] == 0:
            return math.nan
        worst = r.max(axis=1)
        if self.kind in ("worst", "mean"):
            k = iterations if self.trial is None else self.trial
            if k >= r.shape[0]:
                return math.nan
            return float(worst[k] if self.kind == "worst" else r[k].mean())
        if self.kind == "trials":
            assert self.target is not None
            hit = np.flatnonzero(worst <= self.target)
            return float(hit[0]) if hit.size else float(iterations + 1)
        lowest = np.minimum.accumulate(worst)
        if worst.size < 2:
            return 0.0
        return float(max(0.0, np.max(worst[1:] / lowest[:-1]) - 1.0))


def parse_objective(spec: str, iterations: int) -> Objective:
    """Parse ``--objective``; raises :class:`IlcConfigError` naming ``--objective``."""
    m = _SPEC.match(spec.strip())
    if not m:
        raise IlcConfigError("--objective", spec, "expected worst[@K], mean[@K], "
                             "trials@TARGET or regrowth")
    kind, arg = m.group(1), m.group(2)
    if kind in ("worst", "mean"):
        if arg is None:
            return Objective(kind)
        if not arg.isdigit() or int(arg) > iterations:
            raise IlcConfigError("--objective", spec,
                                 f"K must be a trial in 0..{iterations} (--iterations)")
        return Objective(kind, trial=int(arg))
    if kind == "trials":
        try:
            target = float(arg) if arg is not None else math.nan
        except ValueError:
            target = math.nan
        if not (math.isfinite(target) and target > 0):
            raise IlcConfigError("--objective", spec, "trials@TARGET needs a TARGET > 0 rad")
        return Objective(kind, target=target)
    if arg is not None:
        raise IlcConfigError("--objective", spec, "regrowth takes no argument")
    return Objective(kind)


def aggregate(values: Sequence[float], how: str) -> float:
    """Seeds' objectives folded into the point's: mean or max; NaN if any is NaN."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0 or not np.all(np.isfinite(v)):
        return math.nan
    return float(v.mean() if how == "mean" else v.max())
