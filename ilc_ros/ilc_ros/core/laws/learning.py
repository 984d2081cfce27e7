"""ILC update laws and the monitor that watches them (docs/design.md, "Learning laws").

All laws share one interface: ``update(tau_ilc, tau_fb) -> tau_ilc_next`` on a trial's
time grid, with (N, n) arrays in N·m. The memory before the first trial is zero
(``tau_ilc[-1] = 0``, paper eq. 8).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.checks import FloatArray, as_vector, check_finite
from ilc_ros.core.errors import IlcConfigError, IlcShapeError, IlcValueError
from ilc_ros.core.filters import QFilter

__all__ = [
    "MemoryBook",
    "LAWS",
    "MONITOR_ACTIONS",
    "LearningLaw",
    "PaperLaw",
    "RobustLaw",
    "LearningMonitor",
    "MonitorDecision",
]

LAWS = ("paper", "robust")
MONITOR_ACTIONS = ("none", "stop", "rollback")


class LearningLaw(ABC):
    """Trial-to-trial update of the learned feedforward.

    Parameters
    ----------
    gamma : float
        Learning gain, > 0.
    limit : (n,) array_like [N·m] or None
        Bound on ``|tau_ilc|`` per joint after the update; None for no bound.
    """

    def __init__(self, gamma: float, limit: FloatArray | None = None) -> None:
        if not (gamma > 0 and np.isfinite(gamma)):
            raise IlcConfigError("learning.gamma", gamma, "must be a finite number > 0")
        self.gamma = float(gamma)
        self.limit = None if limit is None else np.asarray(limit, dtype=np.float64)

    def update(self, tau_ilc: FloatArray, tau_fb: FloatArray) -> FloatArray:
        """Return the memory for the next trial.

        Parameters
        ----------
        tau_ilc : (N, n) ndarray [N·m]
            Learned feedforward used in the trial just run.
        tau_fb : (N, n) ndarray [N·m]
            Feedback effort measured in that trial.

        Returns
        -------
        (N, n) ndarray [N·m]

        Raises
        ------
        IlcShapeError, IlcValueError
        """
        a = np.asarray(tau_ilc, dtype=np.float64)
        b = np.asarray(tau_fb, dtype=np.float64)
        if a.ndim != 2 or a.shape != b.shape:
            raise IlcShapeError(f"tau_ilc {a.shape} and tau_fb {b.shape} must be equal (N, n)")
        check_finite(a, "tau_ilc")
        check_finite(b, "tau_fb")
        out = self._update(a, b)
        if self.limit is not None:
            lim = as_vector(self.limit, a.shape[1], "learning.feedforward_limit")
            out = np.clip(out, -lim, lim)
        return out

    @abstractmethod
    def _update(self, tau_ilc: FloatArray, tau_fb: FloatArray) -> FloatArray: ...


class PaperLaw(LearningLaw):
    """Eq. 8 as written: ``tau_ilc[k] = tau_ilc[k-1] + gamma * tau_fb[k-1]``."""

    def _update(self, tau_ilc: FloatArray, tau_fb: FloatArray) -> FloatArray:
        return tau_ilc + self.gamma * tau_fb


class RobustLaw(LearningLaw):
    """Q-filtered eq. 8: ``tau_ilc[k] = Q(tau_ilc[k-1] + gamma * tau_fb[k-1])``.

    ``Q`` is a zero-phase low-pass (:class:`~ilc_ros.core.filters.QFilter`) that stops
    the high-frequency part of the feedback, which the plain law keeps adding up
    trial after trial, from accumulating.
    """

    def __init__(
        self,
        gamma: float,
        qfilter: QFilter,
        limit: FloatArray | None = None,
    ) -> None:
        super().__init__(gamma, limit)
        self.qfilter = qfilter

    def _update(self, tau_ilc: FloatArray, tau_fb: FloatArray) -> FloatArray:
        return self.qfilter(tau_ilc + self.gamma * tau_fb)


@dataclass
class MonitorDecision:
    """What the monitor says after a trial.

    Attributes
    ----------
    status : str
        ``"learning"``, ``"diverging"`` (growth seen, action ``none``), ``"skipped"``
        (growth seen, action ``stop``, patience left: this trial's update is dropped),
        ``"stopped"`` (learning frozen) or ``"rolled_back"`` (memory reset to the best
        trial's; learning resumes from it while patience is left).
    learn : bool
        Whether the next trial's memory may be updated from this trial.
    use_best : bool
        Whether the next trial should use the best trial's memory instead.
    """

    status: str
    learn: bool
    use_best: bool = False


@dataclass
class LearningMonitor:
    """Watches per-trial RMSE and stops or rolls back learning when it grows.

    Parameters
    ----------
    action : {"none", "stop", "rollback"}
        What to do when a joint's RMSE exceeds its best so far by more than
        ``tolerance`` (relative).
    tolerance : float
        Allowed relative growth, e.g. 0.1 for 10 %.
    patience : int
        Consecutive tripped trials before learning freezes for good. 1 freezes at the
        first; more lets learning resume after a one-off disturbance (a scheduling stall
        on a wall-clock arm), having skipped (``stop``) or undone (``rollback``) the
        disturbed trial's update.
    """

    action: str = "none"
    tolerance: float = 0.1
    patience: int = 1
    strikes: int = 0
    best_rmse: FloatArray | None = None
    best_trial: int = -1
    frozen: bool = False
    history: list[FloatArray] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.action not in MONITOR_ACTIONS:
            raise IlcConfigError("learning.monitor", self.action, f"one of {MONITOR_ACTIONS}")
        if not self.tolerance >= 0:
            raise IlcConfigError("learning.monitor_tolerance", self.tolerance, "must be >= 0")
        if isinstance(self.patience, bool) or not isinstance(self.patience, int) \
                or self.patience < 1:
            raise IlcConfigError("learning.monitor_patience", self.patience,
                                 "must be an integer >= 1")

    def observe(self, trial: int, rmse: FloatArray) -> MonitorDecision:
        """Record trial ``trial``'s per-joint RMSE (n,) [rad] and decide what comes next."""
        r = np.asarray(rmse, dtype=np.float64)
        self.history.append(r)
        if self.frozen:
            return MonitorDecision("stopped", learn=False)
        if self.best_rmse is None:
            self.best_rmse, self.best_trial = r.copy(), trial
            return MonitorDecision("learning", learn=True)
        # Judged against the best trial's own figures (the memory a rollback restores),
        # not a per-joint minimum over several trials that no single memory reached.
        grew = bool(np.any(r > self.best_rmse * (1.0 + self.tolerance)))
        if float(np.sum(r)) < float(np.sum(self.best_rmse)) and not grew:
            self.best_trial, self.best_rmse = trial, r.copy()
        if not grew:
            self.strikes = 0
            return MonitorDecision("learning", learn=True)
        if self.action == "none":
            return MonitorDecision("diverging", learn=True)
        self.strikes += 1
        self.frozen = self.strikes >= self.patience
        if self.action == "stop":
            return MonitorDecision("stopped" if self.frozen else "skipped", learn=False)
        return MonitorDecision("rolled_back", learn=False, use_best=True)


class MemoryBook:
    """Which ILC memory each trial plays: the monitor's verdict applied to the law's update.

    The one rule the offline runner and the iteration manager node share, so that both
    play the same memories: a trial is judged (:meth:`judge`), then the next trial's
    memory is settled (:meth:`advance`). A trial cut short (an envelope abort, a dead
    contributor) is neither learned from nor judged: its memory plays again.

    Parameters
    ----------
    monitor : LearningMonitor
    memory : (N, n) ndarray [N·m]
        The first trial's memory (zeros for a fresh run).

    Attributes
    ----------
    memory : (N, n) ndarray [N·m]
        The memory the current trial plays.
    best : (N, n) ndarray [N·m]
        The memory of the monitor's best trial so far (what a rollback restores).
    """

    def __init__(self, monitor: LearningMonitor, memory: FloatArray) -> None:
        self.monitor = monitor
        self.memory = self.best = memory
        self.decision: MonitorDecision | None = None

    def judge(self, trial: int, rmse: FloatArray, aborted: bool = False) -> MonitorDecision:
        """Trial ``trial`` played :attr:`memory` and scored ``rmse`` (n,) [rad]."""
        self.decision = MonitorDecision("aborted", learn=False) if aborted \
            else self.monitor.observe(trial, rmse)
        if self.monitor.best_trial == trial:
            self.best = self.memory
        return self.decision

    def advance(self, update: FloatArray | None) -> FloatArray:
        """Settle and return the next trial's memory.

        Parameters
        ----------
        update : (N, n) ndarray [N·m] or None
            The law's update from the trial judged last; needed only when the decision
            lets it learn (``decision.learn``).

        Raises
        ------
        IlcValueError
            Before a :meth:`judge`, or without the ``update`` a learning decision needs.
        IlcShapeError
            If ``update`` is not shaped like the memory.
        """
        d = self.decision
        if d is None:
            raise IlcValueError("MemoryBook.advance before a trial was judged")
        if d.learn:
            if update is None:
                raise IlcValueError(f"trial judged '{d.status}' learns, but no update came")
            if np.shape(update) != self.memory.shape:
                raise IlcShapeError(f"update of shape {np.shape(update)}, "
                                    f"memory {self.memory.shape}")
            self.memory = update
        elif d.use_best:
            self.memory = self.best
        self.decision = None
        return self.memory
