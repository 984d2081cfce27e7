"""Disk space the bag writer holds back for the end of a run, given up when the disk fills.

The recorder writes far more than anything else in a run directory (about 0.4 MB a
second of a 1 kHz trial), so it is what fills a disk. What has to be written after that
is small but vital: the bag's seal (:func:`~ilc_ros.recording.recovery.seal_bag`), the
manager's ``summary.json`` and the memory of the next trial (what ``--resume`` continues
from), and the log lines that say why the run stopped. Measured on a 6 MB tmpfs without
a reserve: the bag took the disk to its last byte, the manager's ``summary.json`` write
failed and took the composed process down with it, and the log was cut before the cause.
So the writer holds an allocated file of that size from its first bag on and deletes it
the moment a write is refused.
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

__all__ = ["RESERVE_FILE", "RESERVE_MARGIN", "DiskReserve", "reserve_size"]

#: The reserve's name in the bags directory (hidden: no ``trial_*`` bag)
RESERVE_FILE = ".disk_reserve"
#: Besides one memory file: summary.json (and its temporary copy), the bag's
#: metadata.yaml and marker, the last log lines [bytes]
RESERVE_MARGIN = 512 * 1024


def reserve_size(n_samples: int, n_joints: int) -> int:
    """Bytes to hold back for a run whose memory files are ``(n_samples, n_joints)``."""
    memory = 128 + 8 * n_samples * n_joints  # .npy header + float64 data
    return memory + RESERVE_MARGIN


class DiskReserve:
    """An allocated, empty-looking file whose blocks a run can take back at once.

    Parameters
    ----------
    path : Path
        The reserve file (made or reused by :meth:`hold`).
    size : int
        Its size [bytes].
    """

    def __init__(self, path: Path, size: int) -> None:
        self.path = Path(path)
        self.size = int(size)
        self.held = False

    def hold(self) -> bool:
        """Allocate the reserve (a file left by a killed run is reused); True if held.

        A file system that cannot allocate it for another reason than room (no
        ``fallocate`` where glibc cannot emulate it) records without a reserve.

        Raises
        ------
        OSError
            The disk has not that much room (the partial file is removed).
        """
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT, 0o600)
            try:
                os.posix_fallocate(fd, 0, self.size)  # blocks, not a sparse file: held
            finally:
                os.close(fd)
        except OSError as exc:
            with contextlib.suppress(OSError):
                self.path.unlink(missing_ok=True)
            if exc.errno in (errno.ENOSPC, errno.EDQUOT):
                raise
            return False
        self.held = True
        return True

    def release(self) -> None:
        """Give the space back (idempotent; a failure to is no worse than no reserve)."""
        if self.held:
            self.held = False
            with contextlib.suppress(OSError):
                self.path.unlink(missing_ok=True)
