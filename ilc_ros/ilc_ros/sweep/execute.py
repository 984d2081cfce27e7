"""Running a sweep's rows on Dask distributed: an embedded LocalCluster, or a cluster joined.

With no ``--scheduler`` a :class:`distributed.LocalCluster` of ``--workers`` processes
(one thread each: the offline loop holds the GIL) is started on 127.0.0.1 and torn down
at the end; with ``--scheduler tcp://HOST:PORT`` the sweep is a client of a running
cluster (``dask scheduler``, ``dask worker`` on each machine, in an environment with
ilc_ros installed). Rows are submitted a few per worker thread ahead, and each is
handed back as soon as it finishes, in whatever order.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, Protocol

from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.sweep.task import PointTask, run_point, worker_name

__all__ = ["open_client", "run_rows", "Driver"]

_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx)://[^\s/]+(:\d+)?/?$")


class Driver(Protocol):
    """Where rows come from (see :mod:`ilc_ros.sweep.drivers`)."""

    def next_task(self) -> PointTask | None: ...

    def finished(self, task: PointTask, result: dict[str, Any]) -> None: ...


class IlcClusterError(IlcError):
    """The Dask cluster cannot be reached or cannot run ilc_ros."""


def check_address(address: str) -> None:
    """Reject a malformed ``--scheduler`` before anything starts."""
    if not _ADDRESS.match(address):
        raise IlcConfigError("--scheduler", address, "expected tcp://HOST:PORT")


def _warm() -> dict[str, Any]:
    """Run on every worker first: import the offline core (and Pinocchio) once, and say
    who is there."""
    import pinocchio

    import ilc_ros.runner.offline  # noqa: F401  (imported for its cost, before the first row)

    return {"worker": worker_name(), "pinocchio": pinocchio.__version__}


@contextmanager
def open_client(scheduler: str | None, workers: int) -> Iterator[tuple[Any, int, str]]:
    """A connected client: ``(client, worker threads, description)``.

    Raises
    ------
    IlcClusterError
        If the scheduler cannot be reached, has no worker within 60 s, or its workers
        cannot import ilc_ros.
    """
    from distributed import Client, LocalCluster

    cluster = None
    try:
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None,
                                   silence_logs=logging.ERROR)
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout="20s")
    except (OSError, TimeoutError) as exc:
        if cluster is not None:
            cluster.close()
        raise IlcClusterError(f"cannot reach the Dask scheduler {scheduler}: "
                              f"{' '.join(str(exc).split())}") from exc
    try:
        try:
            client.wait_for_workers(1, timeout=60)
        except TimeoutError as exc:
            raise IlcClusterError(f"the Dask scheduler {scheduler} has no worker") from exc
        try:
            seen = client.run(_warm)
        except ImportError as exc:
            raise IlcClusterError(f"a Dask worker cannot import ilc_ros ({exc}); install "
                                  f"it in the workers' environment") from exc
        info = client.scheduler_info(n_workers=-1)["workers"]
        threads = sum(int(w.get("nthreads", 1)) for w in info.values()) or 1
        where = "embedded LocalCluster" if scheduler is None else f"scheduler {scheduler}"
        where = f"{where}, {len(seen)} workers, {threads} threads"
        if threads > len(info):
            # Rows hold the GIL: threads of one worker take turns, they do not add speed.
            where += (" (note: workers with several threads run rows one at a time each; "
                      "start them with 'dask worker --nworkers N --nthreads 1')")
        yield client, threads, where
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_rows(client: Any, driver: Driver, window: int,
             on_result: Callable[[PointTask, dict[str, Any]], None]) -> int:
    """Run every row the driver hands out; returns the number of rows run.

    ``window`` rows are kept submitted; as each finishes (in any order), ``on_result``
    gets it (it writes the row), then the driver, then the next row is submitted. A row
    whose task itself died (its worker was lost more than Dask's allowed failures) comes
    back ``failed`` with the reason, as any failed row.
    """
    from distributed import as_completed

    ac = as_completed()
    live: dict[str, PointTask] = {}

    def fill() -> None:
        while len(live) < window:
            task = driver.next_task()
            if task is None:
                return
            fut = client.submit(run_point, task, key=task.key, pure=False, retries=0)
            live[fut.key] = task
            ac.add(fut)

    fill()
    count = 0
    for fut in ac:
        task = live.pop(fut.key)
        try:
            result = fut.result()
        except Exception as exc:  # KilledWorker, a lost connection: the row failed
            result = {"point_id": task.point_id, "seed": task.seed, "status": "failed",
                      "reason": f"task lost: {type(exc).__name__}: "
                                f"{' '.join(str(exc).split())}",
                      "rmse": [], "trial_status": [], "worker": "", "wall_s": 0.0}
        fut.release()
        on_result(task, result)
        driver.finished(task, result)
        count += 1
        fill()
    return count
