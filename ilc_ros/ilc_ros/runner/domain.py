"""A private ROS graph per run: its own ROS_DOMAIN_ID, environment and /dev/shm clean-up."""

from __future__ import annotations

import fcntl
import os
import random
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ilc_ros.core.errors import IlcError

__all__ = ["GraphError", "LOCK_DIR", "private_domain", "cleanup_shm", "graph_env"]

LOCK_DIR = Path("/tmp/ilc_ros_domains")


class GraphError(IlcError):
    """The node graph could not be set up, or a node process failed."""


def _domain_busy(d: int) -> bool:
    """Whether a Fast DDS participant on this machine uses domain ``d``.

    Every participant of domain d opens shared-memory ports 7400 + 250 d + (0..249)
    (RTPS port mapping); a live one has a ``fastrtps_port<port>`` file in /dev/shm.
    """
    base = 7400 + 250 * d
    shm = Path("/dev/shm")
    if not shm.is_dir():
        return False
    for f in shm.glob("fastrtps_port*"):
        digits = f.name[len("fastrtps_port"):].split("_")[0]
        if digits.isdigit() and base <= int(digits) < base + 250:
            return True
    return False


@contextmanager
def private_domain(requested: int | None) -> Iterator[int]:
    """A ROS_DOMAIN_ID no other ilc_ros run on this machine holds, locked for the run."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    candidates = [requested] if requested is not None else random.sample(range(1, 101), 100)
    for d in candidates:
        fh = open(LOCK_DIR / f"{d}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            if requested is not None:
                # The user named this domain (a real robot's, or one a test shares with a
                # stand-in arm): their choice stands, but say that it is shared.
                print(f"warning: ROS_DOMAIN_ID {d} is also in use by another ilc_ros run "
                      "on this machine", file=sys.stderr)
            else:
                fh.close()
                continue
        if requested is None and _domain_busy(d):
            fh.close()
            continue
        try:
            yield d
        finally:
            fh.close()
        return
    raise GraphError("no free ROS_DOMAIN_ID in 1..100")


def cleanup_shm(since: float) -> int:
    """Remove Fast DDS files in /dev/shm made after ``since`` that no live process maps.

    Fast DDS removes its files on a clean exit but not when a process is killed.
    Returns how many were removed.
    """
    shm = Path("/dev/shm")
    if not shm.is_dir():
        return 0
    used: set[str] = set()
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            used.update(line.split()[-1] for line in (proc / "maps").read_text().splitlines()
                        if "/dev/shm/" in line)
            for fd in (proc / "fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("/dev/shm/"):
                    used.add(target)
        except OSError:
            continue
    removed = 0
    for f in shm.iterdir():
        if "fastrtps" not in f.name and "fastdds" not in f.name:
            continue
        try:
            if f.stat().st_mtime >= since - 1 and str(f) not in used:
                f.unlink()
                removed += 1
        except OSError:
            continue
    return removed


def graph_env(domain: int, discovery: str) -> dict[str, str]:
    """The environment of every node process of a run on ``domain``."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery.upper()
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env
