"""A :class:`~ilc_ros.recording.writer.TrialBagWriter` that runs in a child process.

The recorder node takes messages and hands them over in batches through a pipe; a
child process (``python -m ilc_ros.recording.offload``, no ROS in it) does the MCAP
framing and zstd compression, on the other core. In the composed layout that keeps
the bag writing (about 6 µs a message, measured) off the graph's one thread.

Crash safety is the writer's own: if the recorder dies, the child reads end-of-file,
writes the chunk it holds and exits without finishing the bag, which the runner then
recovers and marks incomplete, as for a recorder killed while writing itself.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Collection, Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from ilc_ros.realtime import drop_priority
from ilc_ros.recording.layout import BagError
from ilc_ros.recording.writer import TrialBagWriter

__all__ = ["BagWriterProcess", "OffloadedBag"]

#: How long to wait for the child to open or close a bag [s] (closing compresses the last
#: chunk and writes the summary: milliseconds; a dead child is an error, not a hang).
REPLY_TIMEOUT = 60.0


class BagWriterProcess:
    """The child process; one serves a recorder's whole run, one bag at a time."""

    def __init__(self) -> None:
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ilc_ros.recording.offload", str(to_child_r),
             str(from_child_w)], pass_fds=(to_child_r, from_child_w))
        os.close(to_child_r)
        os.close(from_child_w)
        self.out = Connection(to_child_w, readable=False)
        self.inp = Connection(from_child_r, writable=False)

    def call(self, *request: Any) -> Any:
        """Send ``request`` and return the child's answer; raises :class:`BagError`."""
        try:
            self.out.send(request)
            if not self.inp.poll(REPLY_TIMEOUT):
                raise BagError(f"the bag writer process did not answer {request[0]!r} "
                               f"within {REPLY_TIMEOUT:g} s")
            status, value = self.inp.recv()
        except (OSError, EOFError) as exc:
            raise BagError(f"the bag writer process is gone (exit code "
                           f"{self.proc.poll()}): {exc}") from exc
        if status != "ok":
            raise BagError(str(value))
        return value

    def send(self, *request: Any) -> None:
        """Send ``request`` without waiting (batches of messages)."""
        try:
            self.out.send(request)
        except OSError as exc:
            raise BagError(f"the bag writer process is gone: {exc}") from exc

    def stop(self) -> None:
        """Let the child finish what it holds and exit."""
        self.out.close()
        try:
            self.proc.wait(timeout=REPLY_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.inp.close()


class OffloadedBag:
    """The :class:`TrialBagWriter` interface the recorder uses, written by ``worker``.

    ``write`` only queues; :meth:`flush` sends the queue (the recorder calls it after each
    bulk take), :meth:`close` sends the rest and waits until the bag is complete on disk.
    ``counts`` are those queued; after :meth:`close`, those the child wrote.
    """

    def __init__(self, worker: BagWriterProcess, path: Path, topics: Mapping[str, str],
                 config_yaml: str, latched: Collection[str] = (),
                 trial: int | None = None) -> None:
        self.worker = worker
        self.path = Path(path)
        self.counts: dict[str, int] = {}
        self._queue: list[tuple[str, bytes, int, int]] = []
        worker.call("open", str(path), dict(topics), config_yaml, list(latched), trial)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Queue one serialized message (see :meth:`TrialBagWriter.write`)."""
        self._queue.append((topic, data, log_time_ns, publish_time_ns))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def flush(self) -> None:
        """Hand the queued messages to the child."""
        if self._queue:
            batch, self._queue = self._queue, []
            self.worker.send("write", batch)

    def close(self) -> Path:
        """Finish the bag (``metadata.yaml`` included) and return its directory."""
        self.flush()
        self.counts = self.worker.call("close")
        return self.path


def _serve(inp: Connection, out: Connection) -> None:
    writer: TrialBagWriter | None = None
    error: str | None = None  # the first failed write, reported at close
    while True:
        try:
            op, *args = inp.recv()
        except EOFError:
            if writer is not None:  # the recorder died: keep what arrived, recoverably
                writer.flush()
            return
        try:
            if op == "write":
                if writer is not None and error is None:
                    for item in args[0]:
                        writer.write(*item)
                continue
            if op == "open":
                if writer is not None:
                    writer.close()
                path, topics, config_yaml, latched, trial = args
                writer, error = TrialBagWriter(Path(path), topics, config_yaml, latched,
                                               trial), None
                out.send(("ok", None))
            elif op == "close":
                if writer is None:
                    raise BagError("no bag is open")
                w, writer = writer, None
                w.close()
                out.send(("ok", w.counts) if error is None else ("error", error))
            else:
                out.send(("error", f"unknown request {op!r}"))
        except (BagError, OSError, ValueError, TypeError) as exc:
            if op == "write":
                error = error or f"writing to {writer.path if writer else '?'}: {exc}"
            else:
                out.send(("error", str(exc)))


def main(argv: list[str] | None = None) -> int:
    """Child entry point: ``python -m ilc_ros.recording.offload READ_FD WRITE_FD``."""
    args = sys.argv[1:] if argv is None else argv
    # A Ctrl-C reaches the whole process group; the recorder decides when a bag ends
    # (and end-of-file says it died), so the writer must not die half-way on its own.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Normal scheduling, whatever the recorder runs under: compressing a chunk holds a
    # core for milliseconds, which under SCHED_FIFO the real-time graph would wait out.
    drop_priority()
    inp = Connection(int(args[0]), writable=False)
    out = Connection(int(args[1]), readable=False)
    _serve(inp, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
