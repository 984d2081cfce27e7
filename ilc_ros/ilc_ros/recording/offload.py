"""A :class:`~ilc_ros.recording.writer.TrialBagWriter` that runs in a child process.

The recorder node takes messages and hands them over in batches through a pipe; a
child process (``python -m ilc_ros.recording.offload``, no ROS in it) does the MCAP
framing and zstd compression, on the other core. In the composed layout that keeps
the bag writing (about 6 µs a message, measured) off the graph's one thread. Nothing the
recorder hands over waits for the child either: a thread of the recorder's feeds the pipe
(a pipe that a slow child let fill would block the thread closing the arm's loop until
the child caught up). Opening and closing a bag are waited for; they come between phases.

Crash safety is the writer's own: if the recorder dies, the child reads end-of-file,
writes the chunk it holds and exits without finishing the bag, which the runner then
recovers and marks incomplete, as for a recorder killed while writing itself.

A write the disk refuses (:class:`~ilc_ros.recording.layout.BagWriteError`: no space, a
quota, an I/O error) ends the bag in the child: it gives up its disk reserve
(:mod:`~ilc_ros.recording.reserve`), seals the bag in place (readable up to its last
complete chunk, marked ``INCOMPLETE``) and sends the recorder one line saying why,
unasked, at once; the writes after it are dropped. The recorder raises that line as a
:class:`BagError` at its next hand-over (:meth:`BagWriterProcess.send`). Nothing in the
child ends in a traceback: its errors are answers.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
from collections.abc import Collection, Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from ilc_ros.host.realtime import drop_priority
from ilc_ros.recording.layout import BagError, BagWriteError, os_error_text
from ilc_ros.recording.reserve import RESERVE_FILE, DiskReserve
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
        #: requests on their way to the child, in order (None ends the feeder)
        self.outbox: queue.Queue[tuple[Any, ...] | None] = queue.Queue()
        self.lost: OSError | None = None  #: why the pipe took no more, if it did not
        self.feeder = threading.Thread(target=self._feed, name="bag feeder", daemon=True)
        self.feeder.start()
        #: the child's report that the open bag's writing stopped, once it came
        self.failure: str | None = None
        # Ready when it answers: its start (imports, a second of CPU) is over before the
        # arm moves, not competing with the homing's loop on a CPU-capped host.
        self.call("ping")

    def call(self, *request: Any) -> Any:
        """Send ``request`` and return the child's answer; raises :class:`BagError`."""
        self._post(request)
        try:
            while True:  # a failure report may come before the answer
                if not self.inp.poll(REPLY_TIMEOUT):
                    raise BagError(f"the bag writer process did not answer {request[0]!r} "
                                   f"within {REPLY_TIMEOUT:g} s")
                status, value = self.inp.recv()
                if status != "failed":
                    break
                self.failure = str(value)
        except (OSError, EOFError) as exc:
            raise self._gone(exc) from exc
        if status != "ok":
            raise BagError(str(value))
        if request[0] == "open":
            self.failure = None  # a new bag
        return value

    def send(self, *request: Any) -> None:
        """Send ``request`` without waiting (batches of messages).

        Raises
        ------
        BagError
            The child reported that the open bag's writing stopped (its one line), or
            it is gone.
        """
        self.check()
        self._post(request)

    def _post(self, request: tuple[Any, ...]) -> None:
        if self.lost is not None:
            raise self._gone(self.lost)
        self.outbox.put(request)

    def _feed(self) -> None:
        """The feeder thread: the requests to the pipe, blocking there if the child lags."""
        while (request := self.outbox.get()) is not None:
            try:
                if self.lost is None:
                    self.out.send(request)
            except OSError as exc:  # the child is gone: told at the next request
                self.lost = exc
            finally:
                self.outbox.task_done()
        self.outbox.task_done()

    def sent(self) -> None:
        """Wait until every request so far is in the pipe."""
        self.outbox.join()

    def check(self) -> None:
        """Raise the child's failure report, if one came (a poll: no wait)."""
        try:
            while self.failure is None and self.inp.poll(0):
                status, value = self.inp.recv()
                if status == "failed":  # (the only message that comes unasked)
                    self.failure = str(value)
        except (OSError, EOFError) as exc:
            raise self._gone(exc) from exc
        if self.failure is not None:
            raise BagError(self.failure)

    def _gone(self, exc: BaseException) -> BagError:
        return BagError(f"the bag writer process is gone (exit code {self.proc.poll()}): "
                        f"{str(exc) or type(exc).__name__}")

    def stop(self) -> None:
        """Let the child finish what it holds and exit."""
        self.outbox.put(None)
        self.feeder.join(timeout=REPLY_TIMEOUT)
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
                 trial: int | None = None, reserve: int = 0) -> None:
        self.worker = worker
        self.path = Path(path)
        self.counts: dict[str, int] = {}
        self._queue: list[tuple[str, bytes, int, int]] = []
        # reserve: bytes the child holds back beside the bag (reserve.py), from the first
        # Waited for: the recorder is ready for a trial once its bag is open (the child
        # opening it as the trial began took the CPU the trial needed, under a cap).
        worker.call("open", str(path), dict(topics), config_yaml, list(latched), trial,
                    reserve)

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


class _Server:
    """The child's side: one bag at a time, the disk reserve, a failure told once.

    Parameters
    ----------
    out : Connection
        Answers and the failure report go here.
    """

    def __init__(self, out: Connection) -> None:
        self.out = out
        self.writer: TrialBagWriter | None = None
        self.reserve: DiskReserve | None = None
        self.failure: str | None = None  #: why the open bag stopped; its writes are dropped

    def serve(self, inp: Connection) -> None:
        """Answer requests until the recorder closes the pipe (or dies)."""
        while True:
            try:
                op, *args = inp.recv()
            except EOFError:
                self.end()
                return
            if op == "write":
                self.write(args[0])
                continue
            try:
                self.tell("ok", self.answer(op, args))
            except (BagError, OSError, ValueError, TypeError) as exc:
                self.tell("error", str(exc))

    def tell(self, status: str, value: Any) -> None:
        try:
            self.out.send((status, value))
        except OSError:
            pass  # the recorder is gone: end-of-file comes next

    def answer(self, op: str, args: list[Any]) -> Any:
        if op == "ping":
            return None
        if op == "open":
            return self.open(*args)
        if op == "close":
            w, self.writer = self.writer, None
            if w is None or self.failure is not None:
                raise BagError(self.failure or "no bag is open")
            w.close()
            return w.counts
        raise BagError(f"unknown request {op!r}")

    def open(self, path: str, topics: dict[str, str], config_yaml: str, latched: list[str],
             trial: int | None, reserve: int) -> None:
        if self.writer is not None and self.failure is None:
            self.writer.close()
        self.writer, self.failure = None, None
        bag = Path(path)
        if reserve and self.reserve is None:
            self.reserve = DiskReserve(bag.parent / RESERVE_FILE, reserve)
            try:
                self.reserve.hold()
            except OSError as exc:  # the disk has not that much room left
                self.reserve = None
                raise BagWriteError(f"{os_error_text(exc)} reserving {reserve / 1e6:.1f} MB "
                                    f"in {bag.parent}") from exc
        try:
            self.writer = TrialBagWriter(bag, topics, config_yaml, latched, trial)
        except BagWriteError:
            self.give_back()  # no bag to seal, but the run's end needs the room
            raise

    def write(self, batch: list[tuple[str, bytes, int, int]]) -> None:
        if self.writer is None or self.failure is not None:
            return
        try:
            for item in batch:
                self.writer.write(*item)
        except (BagError, ValueError, TypeError) as exc:
            self.failure = self.seal(exc)
            self.tell("failed", self.failure)

    def seal(self, exc: Exception) -> str:
        """End the open bag after ``exc`` as well as it can be; returns the one line."""
        if isinstance(exc, BagWriteError):
            self.give_back()  # first: the seal and the run's last files need room
        line = str(exc)
        assert self.writer is not None
        try:
            self.writer.abort(line)
        except BagError as why:
            line += f"; {why}"
        return line

    def give_back(self) -> None:
        if self.reserve is not None:
            self.reserve.release()

    def end(self) -> None:
        """The recorder closed the pipe: keep what arrived, recoverably; the reserve goes."""
        if self.writer is not None and self.failure is None:
            try:
                self.writer.flush()
            except BagError as exc:  # nobody to tell: seal what reached the file
                self.seal(exc)
        self.give_back()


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
    _Server(out).serve(inp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
