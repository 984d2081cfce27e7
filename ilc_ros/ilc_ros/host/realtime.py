"""The operating system's side of real time: sleeping to a deadline, and the machine's limits.

No ROS here: the spin loop (:func:`ilc_ros.nodes._common.spin_nodes`), the runner and
the bench's bare loop call these.

Why it matters. Linux keeps normal tasks from starving under real-time ones: since 6.12
the fair deadline server gives waiting normal tasks 50 ms of every 1 s on each CPU,
taken from a SCHED_FIFO thread that does not sleep (before 6.12, RT throttling did the
same through ``kernel.sched_rt_runtime_us``). A real-time loop that polls, or that never
gets through its work, therefore stalls for about 50 ms once a second, at a fixed phase;
and ``RLIMIT_RTTIME`` kills (SIGXCPU) a SCHED_FIFO thread that runs that long without
blocking. A loop that sleeps in the kernel until each deadline, and is idle for part of
every period, meets neither.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import platform
import resource
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["MAX_BUSY", "MIN_IDLE", "NODE_RTTIME_US", "IdleGuard", "MachineLimits",
           "apply_priority", "cpu_share", "cpu_throttling", "drop_priority", "lock_memory",
           "sleep_until"]

#: A SCHED_FIFO thread that did not block for :data:`MAX_BUSY` sleeps this long [s], so
#: that it never runs a whole second without blocking (RLIMIT_RTTIME) and normal tasks
#: always get some of the CPU (the starvation guard never fires).
MIN_IDLE = 1e-4
#: The longest a real-time loop may run without blocking [s] (ten periods at 1 kHz).
MAX_BUSY = 0.01

#: RLIMIT_RTTIME soft limit [µs] of real-time-scheduled nodes (SIGXCPU; hard limit twice).
NODE_RTTIME_US = 5_000_000

_CLOCK_MONOTONIC = 1  # <linux/time.h>
_TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_nanosleep() -> ctypes._CFuncPtr | None:  # type: ignore[name-defined]
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec),
                   ctypes.POINTER(_Timespec)]
    fn.restype = ctypes.c_int
    return fn


_NANOSLEEP = _load_nanosleep()


def sleep_until(deadline: float) -> None:
    """Sleep in the kernel until ``deadline`` (a :func:`time.perf_counter` time [s]).

    ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)``: an absolute deadline, so the time
    spent computing how long to sleep is not added to the sleep (``perf_counter`` is
    ``CLOCK_MONOTONIC`` on Linux). Returns at once when the deadline has passed. Measured
    here under SCHED_FIFO: woken 40-50 µs after the deadline (p50), against 80 µs for the
    executor's own timed wait.
    """
    if _NANOSLEEP is None:  # not Linux: a relative sleep
        rem = deadline - time.perf_counter()
        if rem > 0:
            time.sleep(rem)
        return
    sec = int(deadline)
    ts = _Timespec(sec, int((deadline - sec) * 1e9))
    while _NANOSLEEP(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None) == 4:
        pass  # EINTR (a signal): the deadline is absolute, so simply sleep on


class IdleGuard:
    """Makes sure a real-time thread never runs :attr:`max_busy` without blocking.

    :meth:`check` after each deadline's work: if the thread made no voluntary context
    switch for ``max_busy`` [s] (it was late period after period, or the executor always
    had work), it sleeps ``min_idle``. A loop on time blocks every period, in its sleep
    to the deadline, and never pays it. (Sleeping after every period that did not block
    added 0.1-0.25 ms to a period already late, and the next one came late too.) One
    ``getrusage`` per period (about 1 µs).
    """

    def __init__(self, min_idle: float = MIN_IDLE, max_busy: float = MAX_BUSY) -> None:
        self.min_idle, self.max_busy = min_idle, max_busy
        self.forced = 0  # how often it had to sleep
        self._switches = self._count()
        self._since = time.perf_counter()  # when the thread was last seen to have blocked

    @staticmethod
    def _count() -> int:
        return resource.getrusage(resource.RUSAGE_THREAD).ru_nvcsw

    def check(self) -> None:
        """Sleep :attr:`min_idle` if the thread has not blocked for :attr:`max_busy`."""
        now = self._count()
        if now != self._switches:
            self._switches, self._since = now, time.perf_counter()
        elif time.perf_counter() - self._since >= self.max_busy:
            self.forced += 1
            time.sleep(self.min_idle)
            self._switches, self._since = self._count(), time.perf_counter()


def apply_priority(priority: int, cpu_limit_us: int) -> str:
    """Put this process under SCHED_FIFO ``priority`` (> 0); returns what happened.

    ``RLIMIT_RTTIME`` is set to ``cpu_limit_us`` (hard limit twice that), the guard
    against a hung real-time process; a healthy one blocks every period. A refusal (no
    CAP_SYS_NICE, no RLIMIT_RTPRIO) leaves normal scheduling and says so.
    """
    if priority <= 0:
        return "normal scheduling"
    try:
        resource.setrlimit(resource.RLIMIT_RTTIME, (cpu_limit_us, 2 * cpu_limit_us))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError, ValueError) as exc:
        return f"SCHED_FIFO {priority} refused ({exc}); normal scheduling"
    return (f"SCHED_FIFO priority {priority}, sleeping to each deadline, killed after "
            f"{cpu_limit_us / 1e6:g} s without blocking, {lock_memory()}")


_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4  # <sys/mman.h>


def lock_memory() -> str:
    """Keep this process's pages in RAM (``mlockall``, as they are touched); what happened.

    A page of a real-time process that the kernel reclaims costs a major fault, of
    milliseconds, when the loop next touches it. This machine's kernel runs DAMON with a
    ``pageout`` scheme (cold pages sampled every 0.5 s and paged out): the plant woke
    1.5-4.4 ms late at a fixed 0.5 s phase, a percent of a trial's samples, until its
    memory was locked. ``MCL_ONFAULT`` locks pages when first touched, so address space
    that is only reserved (thread stacks, shared-memory segments) is not filled in.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT) == 0:
            return "memory locked"
        err = ctypes.get_errno()
    except (OSError, AttributeError) as exc:
        return f"memory not locked ({exc})"
    soft = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
    limit = "unlimited" if soft == resource.RLIM_INFINITY else f"{soft >> 10} KiB"
    return f"memory not locked ({os.strerror(err)}; RLIMIT_MEMLOCK {limit})"


def drop_priority() -> None:
    """Normal scheduling for this process (a helper process of a real-time node)."""
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


def _read_int(path: str) -> int | None:
    try:
        return int(Path(path).read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _damon_pageout(root: str = "/sys/kernel/mm/damon/admin/kdamonds") -> bool:
    """Whether a running DAMON context has a ``pageout`` scheme (see :func:`lock_memory`)."""
    try:
        for kd in Path(root).iterdir():
            if (kd / "state").is_file() and (kd / "state").read_text().strip() == "on" and \
                    any(a.read_text().strip() == "pageout"
                        for a in kd.glob("contexts/*/schemes/*/action")):
                return True
    except OSError:
        return False
    return False


def _kernel_version(release: str) -> tuple[int, int]:
    parts = release.split(".")
    try:
        return int(parts[0]), int("".join(c for c in parts[1] if c.isdigit()) or 0)
    except (IndexError, ValueError):
        return 0, 0


@dataclass
class MachineLimits:
    """What this machine allows a real-time run, read at start-up.

    Attributes
    ----------
    kernel : str
        ``uname -r``.
    fair_server : bool
        Linux >= 6.12: the fair deadline server guards normal tasks (50 ms of every 1 s
        per CPU); before, RT throttling through ``sched_rt_runtime_us``.
    rt_runtime_us, rt_period_us : int or None
        ``kernel.sched_rt_runtime_us`` / ``sched_rt_period_us`` (-1 runtime: unlimited).
    rttime_us : int or None
        This process's soft ``RLIMIT_RTTIME`` [µs] (None: unlimited).
    fifo_permitted : bool
        Whether this process may switch to SCHED_FIFO (tried, then undone).
    fifo_error : str
        Why not, if it may not.
    cpus : int
        CPUs this process may run on.
    pageout : bool
        A DAMON scheme pages out memory it finds cold (real-time nodes lock theirs).
    """

    kernel: str
    fair_server: bool
    rt_runtime_us: int | None
    rt_period_us: int | None
    rttime_us: int | None
    fifo_permitted: bool
    fifo_error: str = ""
    cpus: int = 1
    pageout: bool = False

    @classmethod
    def read(cls, priority: int = 1) -> MachineLimits:
        """Read the limits; tries SCHED_FIFO ``priority`` on this process and undoes it."""
        release = platform.release()
        soft = resource.getrlimit(resource.RLIMIT_RTTIME)[0]
        permitted, why = False, ""
        try:
            before = os.sched_getscheduler(0), os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(max(priority, 1)))
            os.sched_setscheduler(0, before[0], before[1])
            permitted = True
        except (OSError, AttributeError) as exc:
            why = str(exc)
        return cls(kernel=release, fair_server=_kernel_version(release) >= (6, 12),
                   rt_runtime_us=_read_int("/proc/sys/kernel/sched_rt_runtime_us"),
                   rt_period_us=_read_int("/proc/sys/kernel/sched_rt_period_us"),
                   rttime_us=None if soft == resource.RLIM_INFINITY else soft,
                   fifo_permitted=permitted, fifo_error=why,
                   cpus=len(os.sched_getaffinity(0)), pageout=_damon_pageout())

    def guard(self) -> str:
        """The kernel's starvation guard, in words."""
        if self.fair_server:
            return (f"Linux {self.kernel}: the fair deadline server gives waiting normal "
                    "tasks 50 ms of every 1 s per CPU")
        if self.rt_runtime_us is None or self.rt_runtime_us < 0:
            return f"Linux {self.kernel}: RT throttling off (sched_rt_runtime_us -1)"
        return (f"Linux {self.kernel}: RT throttling, {self.rt_runtime_us} of every "
                f"{self.rt_period_us} µs to real-time tasks")

    def warnings(self, priority: int) -> list[str]:
        """What the run should know of these limits under SCHED_FIFO ``priority``."""
        out: list[str] = []
        if priority <= 0:
            return out
        if not self.fifo_permitted:
            out.append(f"--rt-priority {priority} cannot be applied ({self.fifo_error}): "
                       "the nodes run under normal scheduling (grant CAP_SYS_NICE or an "
                       "RLIMIT_RTPRIO, or pass --rt-priority 0 to silence this)")
        if self.cpus < 2:
            out.append(f"only {self.cpus} CPU: SCHED_FIFO nodes share it with every "
                       "normal task, so the starvation guard will take its share")
        return out

    def describe(self, priority: int, node_limit_us: int) -> str:
        """One line for the run's log: the policy the nodes will run under, and the limits."""
        rttime = f"{self.rttime_us / 1e6:g} s" if self.rttime_us is not None else "unlimited"
        sched = (f"SCHED_FIFO {priority}, each node sleeping to its deadlines"
                 if priority > 0 and self.fifo_permitted else "normal scheduling")
        damon = "; DAMON pages out cold memory (nodes lock theirs)" if self.pageout else ""
        return (f"real time: {sched}; {self.guard()}; sched_rt_runtime_us "
                f"{self.rt_runtime_us} of {self.rt_period_us}; RLIMIT_RTTIME here {rttime} "
                f"(nodes: {node_limit_us / 1e6:g} s); {self.cpus} CPUs{damon}")

    def summary(self, priority: int) -> dict[str, object]:
        """The limits as plain data, for summary.json."""
        return {"kernel": self.kernel, "fair_server": self.fair_server,
                "sched_rt_runtime_us": self.rt_runtime_us,
                "sched_rt_period_us": self.rt_period_us, "rlimit_rttime_us": self.rttime_us,
                "fifo_permitted": self.fifo_permitted, "cpus": self.cpus,
                "damon_pageout": self.pageout,
                "rt_priority": priority if self.fifo_permitted else 0}


def _cpu_cgroups(cgroup_file: Path, root: Path) -> list[tuple[float, Path]]:
    """``(quota [cores], directory)`` of every CPU cgroup this process is in, up to each
    hierarchy's root (cgroup v1 ``cpu.cfs_quota_us`` or v2 ``cpu.max``; inf: no quota)."""
    try:
        lines = cgroup_file.read_text().splitlines()
    except OSError:
        return []
    found = []
    for line in lines:
        _, controllers, path = line.split(":", 2)
        if controllers and "cpu" not in controllers.split(","):
            continue
        bases = [root / d for d in ("cpu", "cpu,cpuacct", "cpuacct,cpu")] if controllers \
            else [root]
        for base in bases:
            here = base / path.lstrip("/")
            while here != base.parent and base in [here, *here.parents]:
                found.append((_quota(here), here))
                here = here.parent
    return found


def _quota(d: Path) -> float:
    try:
        if (d / "cpu.max").exists():
            quota, period = (d / "cpu.max").read_text().split()
            return float("inf") if quota == "max" else float(quota) / float(period)
        quota_us = float((d / "cpu.cfs_quota_us").read_text())
        period_us = float((d / "cpu.cfs_period_us").read_text())
    except (OSError, ValueError):
        return float("inf")
    return float("inf") if quota_us <= 0 else quota_us / period_us


def cpu_share(cgroup_file: Path = Path("/proc/self/cgroup"),
              root: Path = Path("/sys/fs/cgroup")) -> float:
    """The CPU this process may have, in cores: its cgroup's quota (v1 ``cfs_quota_us``
    or v2 ``cpu.max``, the tightest up the hierarchy), else 1 (the composed graph runs on
    one thread)."""
    return min([1.0, *(q for q, _ in _cpu_cgroups(cgroup_file, root))])


def cpu_throttling(cgroup_file: Path = Path("/proc/self/cgroup"),
                   root: Path = Path("/sys/fs/cgroup")) -> tuple[int, int]:
    """``(periods, throttled)`` so far of the tightest CPU quota over this process: the
    quota periods in which its cgroup ran, and those in which it ran out of quota and
    waited (``cpu.stat``'s ``nr_periods``, ``nr_throttled``); (0, 0) without a quota.

    A starved quota shows here first: a throttled process does less per wake-up, so its
    own CPU time understates what it would use, but every period it ran out is counted.
    """
    limited = [(q, d) for q, d in _cpu_cgroups(cgroup_file, root) if q != float("inf")]
    if not limited:
        return 0, 0
    try:
        text = (min(limited, key=lambda x: x[0])[1] / "cpu.stat").read_text()
        counts = dict(line.split()[:2] for line in text.splitlines() if line.strip())
        return int(counts.get("nr_periods", 0)), int(counts.get("nr_throttled", 0))
    except (OSError, ValueError):
        return 0, 0
