"""The ``offline`` mode: the same trials as the node graph, in a plain loop with no ROS.

Used for tuning, for reference numbers, and as the oracle the lockstep graph is tested
against (docs/design.md, "Layers").
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ilc_ros.core.config import Config
from ilc_ros.core.laws.learning import MemoryBook
from ilc_ros.core.model.robot import RobotModel
from ilc_ros.core.sim.experiment import Experiment, TrialData
from ilc_ros.recording.summary import RunSummary, save_memory

__all__ = ["OfflineResult", "run_offline"]


@dataclass
class OfflineResult:
    """Per-trial results of an offline run.

    Attributes
    ----------
    rmse : list of (n,) ndarray [rad]
    status : list of str
    last : TrialData or None
        The last trial's full data (kept for plots and tests).
    aborted : list of (str or None)
        Per trial, why the safety envelope ended it (None: it ran to the end).
    """

    rmse: list[np.ndarray] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    aborted: list[str | None] = field(default_factory=list)
    last: TrialData | None = None
    first: TrialData | None = None


def run_offline(
    cfg: Config,
    iterations: int | None = None,
    duration: float | None = None,
    out_dir: Path | None = None,
    progress: Callable[[int, int, np.ndarray, float, str], None] | None = None,
    model: RobotModel | None = None,
    stop_on_abort: bool = False,
) -> OfflineResult:
    """Run trials ``0..iterations`` of ``cfg`` offline.

    Parameters
    ----------
    cfg : dict
        Resolved configuration.
    iterations : int or None
        Overrides ``trial.iterations``; ``iterations + 1`` trials are run.
    duration : float or None [s]
        Overrides ``trial.duration``.
    out_dir : Path or None
        Where ``summary.json`` and ``memory/`` go; nothing is written when None.
    progress : callable or None
        Called as ``progress(k, N, rmse, seconds, status)`` after each trial.
    model : RobotModel or None
        The nominal model, when already built (see :class:`Experiment`).
    stop_on_abort : bool
        End the run at the first trial the safety envelope aborts (a sweep's point has
        failed there; the trials after it would only replay its memory).
    """
    exp = Experiment(cfg, duration, model)
    n_iter = cfg.trial.iterations if iterations is None else iterations
    plant, pd, law, monitor = exp.make_plant(), exp.make_pd(), exp.make_law(), exp.make_monitor()
    envelope = exp.make_envelope()
    summary = RunSummary(out_dir, "offline", cfg, duration=exp.duration,
                         iterations=n_iter) if out_dir else None
    book = MemoryBook(monitor, exp.zero_memory())
    result = OfflineResult()
    for k in range(n_iter + 1):
        t0 = time.perf_counter()
        if out_dir is not None:
            save_memory(out_dir, k, book.memory)
        data = exp.run_trial(book.memory, k, plant, pd, envelope)
        decision = book.judge(k, data.rmse, aborted=data.aborted is not None)
        book.advance(law.update(book.memory, data.tau_fb) if decision.learn else None)
        dt = time.perf_counter() - t0
        result.rmse.append(data.rmse)
        result.status.append(decision.status)
        result.aborted.append(data.aborted)
        result.last = data
        if k == 0:
            result.first = data
        if summary is not None:
            m, s = data.samples, exp.scored_from if data.samples > exp.scored_from else 0
            rms_meas = np.sqrt(np.mean((exp.ref.q[s:m] - data.q_meas[s:m]) ** 2, axis=0))
            extra = {} if data.aborted is None else {"abort_reason": data.aborted}
            summary.add_trial(k, data.rmse, decision.status, rmse_measured=rms_meas,
                              max_error=data.max_error, wall_s=round(dt, 3), samples=m - s,
                              **extra)
        if progress is not None:
            progress(k, n_iter, data.rmse, dt, decision.status)
        if stop_on_abort and data.aborted is not None:
            break
    if summary is not None:
        summary.write(finished=True)
    return result
