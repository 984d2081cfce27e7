"""The work of one sweep row, as a Dask task: trials 0..N of one point and seed, offline.

The task calls the project's offline runner (:func:`ilc_ros.runner.offline.run_offline`) as it
is. The one thing it adds is a per-worker cache of nominal Pinocchio models keyed on the
model's configuration (URDF file, joints, gravity): a worker parses each URDF once,
however many points it runs. The cache is per thread, because a model carries its
Pinocchio ``Data`` (scratch space), which two tasks running at once must not share.

Every failure is an answer, not an exception: a point whose trial the safety envelope
aborts (a diverging plant), or whose run raises, comes back with ``status`` ``failed``
and the reason, and the sweep goes on.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ilc_ros.core.config import Config
from ilc_ros.core.model.robot import RobotModel

__all__ = ["PointTask", "run_point", "model_key", "cached_model", "cache_stats"]


@dataclass
class PointTask:
    """One row to compute.

    Attributes
    ----------
    point_id : str
        Identity of the point (its resolved configuration at the base seed).
    seed : int
    cfg : dict
        The resolved configuration of this point and seed.
    point : dict
        The swept keys' values, for the log.
    """

    point_id: str
    seed: int
    cfg: Config
    point: dict[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> str:
        """Dask key of the task: one per row, so a row is never computed twice at once."""
        return f"ilc-point-{self.point_id}-s{self.seed}"


_local = threading.local()
_stats = {"builds": 0, "hits": 0}
_stats_lock = threading.Lock()


def model_key(cfg: Config) -> tuple[str, tuple[str, ...], tuple[float, ...]]:
    """What the nominal model depends on: the URDF (as given, and where it is looked up
    from), the joint list and gravity."""
    r = cfg.robot
    urdf = r.urdf
    if not urdf.startswith("package://") and not Path(urdf).is_absolute():
        urdf = str(Path(cfg.config_dir) / urdf)
    return urdf, tuple(r.joints), tuple(float(g) for g in r.gravity)


def cached_model(cfg: Config) -> tuple[RobotModel, bool]:
    """The nominal model of ``cfg``, built on this thread's first use; (model, built now)."""
    from ilc_ros.core.sim.experiment import build_model

    cache: dict[Any, RobotModel] | None = getattr(_local, "models", None)
    if cache is None:
        cache = _local.models = {}
    key = model_key(cfg)
    model = cache.get(key)
    built = model is None
    if model is None:
        model = cache[key] = build_model(cfg)
    with _stats_lock:
        _stats["builds" if built else "hits"] += 1
    return model, built


def cache_stats() -> dict[str, int]:
    """Models built and reused by this process so far."""
    with _stats_lock:
        return dict(_stats)


def worker_name() -> str:
    """``host:pid`` of the process running the task."""
    return f"{socket.gethostname()}:{os.getpid()}"


def run_point(task: PointTask) -> dict[str, Any]:
    """Run trials 0..N of ``task.cfg`` offline and return the row's figures.

    Returns
    -------
    dict
        ``point_id``, ``seed``, ``status`` (``ok`` or ``failed``), ``reason`` (why it
        failed, else ""), ``rmse`` (per trial run, per joint [rad]), ``trial_status``
        (the monitor's verdict per trial), ``wall_s``, ``worker`` and ``model_built``
        (True when this task parsed the URDF: once per worker thread and model).
    """
    from ilc_ros.core.errors import IlcError
    from ilc_ros.runner.offline import run_offline

    t0 = time.perf_counter()
    out: dict[str, Any] = {"point_id": task.point_id, "seed": task.seed, "status": "ok",
                           "reason": "", "rmse": [], "trial_status": [],
                           "worker": worker_name(), "model_built": False}
    try:
        model, out["model_built"] = cached_model(task.cfg)
        res = run_offline(task.cfg, model=model, stop_on_abort=True)
        out["rmse"] = [[float(x) for x in r] for r in res.rmse]
        out["trial_status"] = list(res.status)
        for k, why in enumerate(res.aborted):
            if why is not None:
                out["status"], out["reason"] = "failed", f"trial {k} aborted at {why}"
                break
    except Exception as exc:
        # An IlcError is a diverging plant or a value met only at run time; anything else
        # is a defect, but one point must not end a sweep either way.
        kind = "" if isinstance(exc, IlcError) else "unexpected "
        out["status"] = "failed"
        out["reason"] = f"{kind}{type(exc).__name__}: {' '.join(str(exc).split())}"
    out["wall_s"] = time.perf_counter() - t0
    return out
