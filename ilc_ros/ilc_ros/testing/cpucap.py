"""Run a process tree under a CPU cap, or stall it: a slower or busier machine, on demand.

``cpu_cap(share)`` makes a cgroup whose processes together get at most ``share`` of one
core (0.35: 3.5 ms of every 10 ms period), and removes it afterwards::

    with cpu_cap(0.35) as cg:
        proc = subprocess.Popen(args, preexec_fn=cg.enter)  # capped from its first
        ...                                                  # instruction, children too
    # or cg.add(pid) for a process already running (its later children follow it)

It uses the first of, in order:

1. cgroup v1's cpu controller (``cpu.cfs_period_us`` = 10000, ``cpu.cfs_quota_us`` =
   share * 10000), where ``/proc/mounts`` shows it (``/sys/fs/cgroup/cpu`` as a rule).
   Not mounted and root: mounted at ``/sys/fs/cgroup/cpu`` first.
2. cgroup v2's ``cpu.max`` ("quota period") where the v2 hierarchy offers ``cpu``.

and raises :class:`CpuCapUnavailableError` (a test skips on it) when neither works.
``mechanism()`` says which one this machine has without making anything.

``freeze(pids, seconds)`` stops processes (SIGSTOP) and continues them (SIGCONT), as
test/conftest.py's ``run_and_kill(stall=...)`` does for a named victim; ``tree(pid)``
lists a process and its descendants, to freeze or cap a whole runner;
``processes_mentioning(text)`` finds processes by their command line, and
``cpu_seconds(pid)`` tells what one used.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CpuCap", "CpuCapUnavailableError", "cpu_cap", "freeze", "mechanism", "tree",
           "cpu_seconds", "processes_mentioning"]

PERIOD_US = 10_000  # 10 ms: short enough that a capped 200 Hz loop is throttled per cycle
V1_DEFAULT = Path("/sys/fs/cgroup/cpu")
_seq = itertools.count()


class CpuCapUnavailableError(RuntimeError):
    """No cgroup CPU controller this process may use."""


def _mounts() -> list[tuple[Path, str, set[str]]]:
    """(mount point, fs type, options) of every cgroup mount."""
    out = []
    for line in Path("/proc/mounts").read_text().splitlines():
        _, point, fstype, opts, *_ = line.split()
        if fstype in ("cgroup", "cgroup2"):
            out.append((Path(point), fstype, set(opts.split(","))))
    return out


def _v1_root() -> Path | None:
    """The cgroup v1 hierarchy with the cpu controller (cpu, or cpu,cpuacct), if any."""
    for point, fstype, opts in _mounts():
        if fstype == "cgroup" and "cpu" in opts:
            return point
    return None


def _try_mount_v1() -> Path | None:
    """Mount v1's cpu controller at /sys/fs/cgroup/cpu (root only; fails if v2 holds it)."""
    if os.geteuid() != 0:
        return None
    try:
        V1_DEFAULT.mkdir(parents=True, exist_ok=True)
        subprocess.run(["mount", "-t", "cgroup", "-o", "cpu", "cpu", str(V1_DEFAULT)],
                       check=True, capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return _v1_root()


def _v2_parent() -> Path | None:
    """The v2 hierarchy's root if it offers ``cpu``: the root may hand a controller to its
    children while it holds processes itself, which no other v2 cgroup may."""
    for point, fstype, _ in _mounts():
        if fstype != "cgroup2":
            continue
        with contextlib.suppress(OSError):
            if "cpu" in (point / "cgroup.controllers").read_text().split():
                return point
    return None


def _own_path(controller: str) -> str:
    """This process's cgroup path in the v1 hierarchy of ``controller`` ("/" if none)."""
    for line in Path("/proc/self/cgroup").read_text().splitlines():
        _, ctrls, path = line.split(":", 2)
        if controller in ctrls.split(","):
            return path
    return "/"


def mechanism() -> str:
    """Which cap this machine offers: "cgroup v1 cpu at PATH", "cgroup v2 cpu.max at
    PATH", or "none: WHY" (nothing is created or mounted)."""
    if (root := _v1_root()) is not None:
        return f"cgroup v1 cpu at {root}"
    if (v2 := _v2_parent()) is not None:
        return f"cgroup v2 cpu.max at {v2}"
    return "none: no cgroup v1 cpu mount, no v2 hierarchy with cpu (root may mount v1's)"


@dataclass
class CpuCap:
    """One capped cgroup; see :func:`cpu_cap`."""

    path: Path
    share: float
    version: int  # 1 or 2

    def enter(self) -> None:
        """Move the calling process into the cgroup: ``Popen(preexec_fn=cg.enter)``."""
        self.add(os.getpid())

    def add(self, pid: int) -> None:
        """Move process ``pid`` (all its threads) into the cgroup."""
        (self.path / "cgroup.procs").write_text(f"{pid}\n")

    def pids(self) -> list[int]:
        """The processes in the cgroup now."""
        return [int(x) for x in (self.path / "cgroup.procs").read_text().split()]

    def stat(self) -> dict[str, int]:
        """``cpu.stat``: v1 nr_periods, nr_throttled, throttled_time [ns]; v2 also
        usage_usec and throttled_usec."""
        out = {}
        for line in (self.path / "cpu.stat").read_text().splitlines():
            k, _, v = line.partition(" ")
            out[k] = int(v)
        return out

    def describe(self) -> str:
        """E.g. "35 % of a core (cgroup v1 /sys/fs/cgroup/cpu/ilc_cpucap_12_0)"."""
        return f"{self.share:.0%} of a core (cgroup v{self.version} {self.path})"


@contextlib.contextmanager
def cpu_cap(share: float, name: str | None = None) -> Iterator[CpuCap]:
    """A cgroup whose processes share ``share`` cores' worth of CPU (0.1 upwards; above
    1 spans cores). Afterwards its processes are moved to the parent cgroup (they keep
    running, uncapped: ending them is the caller's) and the cgroup is removed."""
    quota = round(share * PERIOD_US)
    if quota < 1000:  # the kernel's floor for cfs_quota_us
        raise ValueError(f"share {share} is below 0.1 of a core")
    name = name or f"ilc_cpucap_{os.getpid()}_{next(_seq)}"
    root = _v1_root() or _try_mount_v1()
    v2 = None if root is not None else _v2_parent()
    if root is not None:
        parent, version = root / _own_path("cpu").lstrip("/"), 1
        limits = {"cpu.cfs_period_us": f"{PERIOD_US}\n", "cpu.cfs_quota_us": f"{quota}\n"}
    elif v2 is not None:
        parent, version = v2, 2
        limits = {"cpu.max": f"{quota} {PERIOD_US}\n"}
    else:
        raise CpuCapUnavailableError(mechanism())
    path = parent / name
    try:
        if version == 2 and "cpu" not in (parent / "cgroup.subtree_control").read_text().split():
            (parent / "cgroup.subtree_control").write_text("+cpu\n")
        path.mkdir()
    except OSError as exc:
        raise CpuCapUnavailableError(f"cannot make a cgroup at {path}: {exc}") from exc
    try:
        for key, text in limits.items():
            (path / key).write_text(text)
    except OSError as exc:
        _remove(path, parent)
        raise CpuCapUnavailableError(f"cannot cap {path}: {exc}") from exc
    try:
        yield CpuCap(path, share, version)
    finally:
        _remove(path, parent)


def _remove(path: Path, parent: Path) -> None:
    """Move stragglers to ``parent`` and remove ``path`` (a just-exited process can keep
    it busy for a moment: retried for 2 s)."""
    end = time.monotonic() + 2.0
    while True:
        try:
            for pid in (path / "cgroup.procs").read_text().split():
                with contextlib.suppress(OSError):  # gone meanwhile
                    (parent / "cgroup.procs").write_text(f"{pid}\n")
            path.rmdir()
            return
        except FileNotFoundError:
            return
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.05)


def tree(pid: int) -> list[int]:
    """``pid`` and its live descendants, parents first."""
    children: dict[int, list[int]] = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            # the command may hold spaces and parentheses: the ppid follows the last ")"
            ppid = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(proc.name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop(0)
        out.append(p)
        todo.extend(sorted(children.get(p, [])))
    return out


def processes_mentioning(text: str) -> list[tuple[int, str]]:
    """``(pid, command line)`` of the live processes, this one aside, whose command line
    contains ``text`` (a run directory, a ``--tag``)."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmd:
            found.append((int(proc.name), cmd))
    return found


def freeze(pids: Iterable[int], seconds: float) -> None:
    """Stop ``pids`` (SIGSTOP) for ``seconds``, then continue them, even when interrupted:
    a stall of the whole process, as a loaded machine gives now and then."""
    stopped = []
    try:
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGSTOP)
                stopped.append(pid)
        time.sleep(seconds)
    finally:
        for pid in stopped:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)


def cpu_seconds(pid: int) -> float:
    """CPU time process ``pid`` used so far, user plus system [s] (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    # fields[0] is the state (field 3): utime and stime are fields 14 and 15
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
