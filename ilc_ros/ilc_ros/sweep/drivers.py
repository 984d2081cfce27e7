"""Where a sweep's next row comes from: a fixed list of points, or an Optuna study.

A driver hands out :class:`~ilc_ros.sweep.task.PointTask` rows one at a time
(:meth:`next_task`, None when there is nothing to start now) and hears of each finished
row after it is on disk (:meth:`finished`). The list driver serves a grid or a random
search (its points are known up front and fixed by ``--sample-seed``); the Optuna
driver asks its study for a point whenever a worker is free and tells it the point's
objective once every seed of it is on disk.
"""

from __future__ import annotations

import json
import math
import os
import socket
from collections.abc import Callable
from typing import Any

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.sweep.plan import Plan
from ilc_ros.sweep.space import Param
from ilc_ros.sweep.task import PointTask

__all__ = ["ListDriver", "OptunaDriver"]

# The objective of a finished point from its rows: (point_id) -> value or NaN.
PointScore = Callable[[str], float]


class ListDriver:
    """Rows of a fixed list of points, skipping those already done."""

    def __init__(self, plan: Plan, points: list[dict[str, Any]],
                 done: set[tuple[str, int]]) -> None:
        self.plan = plan
        # (point, seed) of each row to run; each row's configuration is resolved only when
        # it is handed out, so a big grid starts at once.
        self._queue: list[tuple[dict[str, Any], int]] = []
        seen = set(done)
        for point in points:
            # Two points may resolve to one configuration (kp=8 and kp=[8,8,8,8]; a
            # random search drawing a point twice): its rows run once.
            for seed in plan.missing(point, seen):
                seen.add((plan.point_id(point), seed))
                self._queue.append((point, seed))
        self._queue.reverse()
        self.total = len(self._queue)

    def next_task(self) -> PointTask | None:
        """The next row to run, or None when all are handed out."""
        return self.plan.task(*self._queue.pop()) if self._queue else None

    def finished(self, task: PointTask, result: dict[str, Any]) -> None:
        """Nothing to do: the row is on disk."""


def _owner() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _dead(owner: str) -> bool:
    """True when ``owner`` (host:pid) is a process of this host that no longer runs."""
    host, _, pid = owner.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return False  # another machine's sweep: it may well be running
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


class OptunaDriver:
    """Points asked of an Optuna study kept in an RDB (SQLite by default).

    Parameters
    ----------
    plan : Plan
    done : set of (point_id, seed)
        Rows already on disk.
    storage : str
        An RDB URL Optuna accepts (``sqlite:///path/optuna.db``, ``postgresql://...``).
    study_name : str
    n : int
        Points the study should hold once finished (a resumed sweep counts those it has).
    score : callable
        The aggregated objective of a point from its rows on disk.
    seed : int
        Seed of the TPE sampler.

    Raises
    ------
    IlcConfigError
        If the storage URL is not one Optuna can open (``--storage``).
    """

    def __init__(self, plan: Plan, done: set[tuple[str, int]], storage: str, study_name: str,
                 n: int, score: PointScore, seed: int = 0) -> None:
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.optuna = optuna
        self.plan, self.done, self.n, self.score = plan, done, n, score
        try:
            self.study = optuna.create_study(storage=storage, study_name=study_name,
                                             direction="minimize", load_if_exists=True)
        except Exception as exc:  # SQLAlchemy's and Optuna's errors share no base class
            raise IlcConfigError("--storage", storage,
                                 f"cannot open: {' '.join(str(exc).split())}") from exc
        # Seeded for reproducible searches, and offset by the trials the study holds: a
        # resumed search would otherwise propose its first points all over again.
        self.study.sampler = optuna.samplers.TPESampler(
            seed=seed + len(self.study.get_trials(deepcopy=False)), constant_liar=True)
        self._open: dict[int, tuple[Any, str, set[int]]] = {}  # number -> (trial, pid, seeds)
        self._pending: list[PointTask] = []
        self._queued: set[tuple[str, int]] = set()  # rows handed out, not yet on disk
        self.recovered = self._recover()

    # -- bookkeeping ---------------------------------------------------------------------
    def _finished_count(self) -> int:
        states = (self.optuna.trial.TrialState.COMPLETE, self.optuna.trial.TrialState.FAIL)
        return len(self.study.get_trials(deepcopy=False, states=states))

    def _recover(self) -> int:
        """Take over the trials a killed run of this sweep left RUNNING: a trial whose rows
        are all on disk is told at once; the others run their missing seeds only."""
        running = self.study.get_trials(deepcopy=False,
                                        states=(self.optuna.trial.TrialState.RUNNING,))
        adopted = 0
        for ft in running:
            if not _dead(str(ft.user_attrs.get("owner", ""))):
                continue
            if any(p.key not in ft.params for p in self.plan.params):
                # Killed between ask and suggest: no point was ever run for it.
                self.study.tell(ft.number, state=self.optuna.trial.TrialState.FAIL)
                continue
            point = {p.key: _external(p, ft.params[p.key]) for p in self.plan.params}
            pid = self.plan.point_id(point)
            seeds = {s for s in self.plan.seed_values() if (pid, s) not in self.done}
            if seeds:
                self._open[ft.number] = (ft.number, pid, seeds)
                tasks = self.plan.tasks(point, self.done | self._queued)
                self._queued.update((t.point_id, t.seed) for t in tasks)
                self._pending.extend(reversed(tasks))
            else:
                self._tell(ft.number, pid)
            adopted += 1
        return adopted

    @property
    def total(self) -> int:
        """Rows still to run (every seed of the points still to start, and the open ones')."""
        return self.remaining() * len(self.plan.seed_values()) + len(self._pending)

    def remaining(self) -> int:
        """Points still to start."""
        return max(0, self.n - self._finished_count() - len(self._open))

    # -- the driver interface ------------------------------------------------------------
    def next_task(self) -> PointTask | None:
        """A row of an open point, or of a newly asked one while the study wants more."""
        while not self._pending:
            if self.remaining() <= 0:
                return None
            trial = self.study.ask()
            trial.set_user_attr("owner", _owner())  # first: a later resume can tell it died
            point = {p.key: _suggest(trial, p) for p in self.plan.params}
            pid = self.plan.point_id(point)
            trial.set_user_attr("point_id", pid)
            # Rows of this point on disk count; rows of it already queued or running (the
            # sampler may propose a point twice) are waited for, not run again.
            seeds = {s for s in self.plan.seed_values() if (pid, s) not in self.done}
            if not seeds:  # every seed is on disk already: tell it at once
                self._tell(trial, pid)
                continue
            self._open[trial.number] = (trial, pid, seeds)
            tasks = self.plan.tasks(point, self.done | self._queued)
            self._queued.update((t.point_id, t.seed) for t in tasks)
            self._pending.extend(reversed(tasks))
        return self._pending.pop()

    def finished(self, task: PointTask, result: dict[str, Any]) -> None:
        """Record the row; tell the study once its point has every seed."""
        self.done.add((task.point_id, task.seed))
        self._queued.discard((task.point_id, task.seed))
        for number, (trial, pid, seeds) in list(self._open.items()):
            if pid == task.point_id:
                seeds.discard(task.seed)
                if not seeds:
                    del self._open[number]
                    self._tell(trial, pid)

    def _tell(self, trial: Any, pid: str) -> None:
        value = self.score(pid)
        if math.isfinite(value):
            self.study.tell(trial, value)
        else:
            self.study.tell(trial, state=self.optuna.trial.TrialState.FAIL)


def _suggest(trial: Any, p: Param) -> Any:
    """The value of ``p`` Optuna proposes: categorical for listed values (as JSON text,
    which Optuna can store), a float or integer range for ``lo:hi``."""
    if p.values is not None:
        return json.loads(trial.suggest_categorical(p.key, [json.dumps(v) for v in p.values]))
    assert p.lo is not None and p.hi is not None
    if p.kind == "int":
        return trial.suggest_int(p.key, int(p.lo), int(p.hi), log=p.log)
    return p.sample_cast(trial.suggest_float(p.key, p.lo, p.hi, log=p.log))


def _external(p: Param, stored: Any) -> Any:
    """A stored trial's parameter as the point's value (inverse of :func:`_suggest`)."""
    if p.values is not None:
        return json.loads(stored)
    return stored if p.kind == "int" else p.sample_cast(stored)
