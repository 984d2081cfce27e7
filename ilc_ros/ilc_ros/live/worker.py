"""The live view's child process: the feed and the Foxglove server, off the graph's thread.

The live-view node only takes the graph's messages (CDR, about 2 µs each) and hands them
over in batches; this process (``python -m ilc_ros.live.worker``, no rclpy node in it)
derives q_d, the error and the transforms, and serves them, on the other core. The
hand-over never blocks the graph: batches wait in a bounded queue that a sender thread
empties into the pipe, and when the child falls behind (or is gone) the oldest batches
are dropped and counted: the view loses messages, the graph no samples.

Protocol: parent -> child the spec (dict), then batches ``[(topic, cdr, received_ns)]``;
child -> parent ``("ready", port)`` or ``("error", text)``, then ``("sources", [...])``
whenever the set of topics its clients need changes.
"""

from __future__ import annotations

import collections
import json
import os
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.transport import topics
from ilc_ros.transport.cdr import cdr_stamp_ns

if TYPE_CHECKING:  # imported where used: the parent side needs neither
    from ilc_ros.live.feed import LiveFeed
    from ilc_ros.live.server import LiveServer

__all__ = ["FeedProcess", "Decimator", "serve", "cost_line"]

#: Batches (one per take, 10 ms of lockstep) held for a child that lags: about 5 s.
MAX_BATCHES = 500
STARTUP_TIMEOUT = 30.0
_STAMPED = {topics.JOINT_STATES, topics.EFFORT_ID, topics.EFFORT_FB, topics.EFFORT_ILC}


class FeedProcess:
    """Parent side: start the child with ``spec`` and feed it batches without blocking.

    ``spec`` holds ``joints``, ``urdf`` (path), ``address`` (``HOST:PORT`` or empty: no
    server), ``progress`` (path of the progress file or empty), and optionally
    ``period_ns`` and ``scored_from`` (the first sample after the run-up).
    """

    def __init__(self, spec: dict[str, Any]) -> None:
        to_r, to_w = os.pipe()
        from_r, from_w = os.pipe()
        self.proc = subprocess.Popen([sys.executable, "-m", "ilc_ros.live.worker", str(to_r),
                                      str(from_w)], pass_fds=(to_r, from_w))
        os.close(to_r)
        os.close(from_w)
        self.out = Connection(to_w, readable=False)
        self.inp = Connection(from_r, writable=False)
        self.out.send(spec)
        if not self.inp.poll(STARTUP_TIMEOUT):
            self.proc.kill()
            raise IlcError(f"the live view's process did not start in {STARTUP_TIMEOUT:g} s")
        try:
            kind, value = self.inp.recv()
        except EOFError:
            kind, value = "error", f"its process exited with code {self.proc.wait()}"
        if kind != "ready":
            self.proc.wait()
            raise IlcConfigError("live.address", spec.get("address"), str(value))
        self.port = int(value)
        self.queue: collections.deque[list[Any] | None] = collections.deque()
        self.cv = threading.Condition()
        self.dropped = 0
        self.wanted: set[str] = {topics.EVENTS}
        self.thread = threading.Thread(target=self._send, name="live-feed", daemon=True)
        self.thread.start()

    def put(self, batch: list[Any] | None) -> None:
        """Queue ``batch`` (None: the end); drops the oldest batch when the queue is full."""
        with self.cv:
            if len(self.queue) >= MAX_BATCHES and self.queue[0] is not None:
                self.dropped += len(self.queue.popleft() or ())
            self.queue.append(batch)
            self.cv.notify()

    def _send(self) -> None:
        while True:
            with self.cv:
                while not self.queue:
                    self.cv.wait()
                batch = self.queue.popleft()
            if batch is None:
                break
            try:
                self.out.send(batch)  # the write releases the GIL while the pipe is full
            except OSError:
                self.dropped += len(batch)  # the child is gone: the view ends, not the run
        self.out.close()

    def sources(self) -> set[str]:
        """The graph topics the child's clients need now (the last it said)."""
        try:
            while self.inp.poll(0):
                kind, value = self.inp.recv()
                if kind == "sources":
                    self.wanted = set(value)
        except (EOFError, OSError):
            self.wanted = set()
        return self.wanted

    def stop(self, timeout: float = 10.0) -> float:
        """Send what is queued, close the pipe, wait for the child; its CPU time [s]."""
        self.put(None)
        self.thread.join(timeout)
        end = time.monotonic() + timeout
        while True:  # reaped here, not by Popen, for its resource usage
            pid, status, usage = os.wait4(self.proc.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() > end:
                self.proc.kill()
                pid, status, usage = os.wait4(self.proc.pid, 0)
                break
            time.sleep(0.02)
        self.proc.returncode = os.waitstatus_to_exitcode(status)
        cpu = usage.ru_utime + usage.ru_stime
        self.inp.close()
        return cpu


class Decimator:
    """Which messages the view takes: every ``k``-th sample, on the stamp grid.

    Stamped per-sample topics keep the samples whose stamp is a multiple of ``k`` periods
    of ``period_ns`` [ns], so all streams keep the same ones; the commands (no stamp)
    every ``k``-th in order; anything else all.
    """

    def __init__(self, k: int, period_ns: int) -> None:
        self.k, self.period_ns, self.commands = k, period_ns, 0

    def keep(self, topic: str, data: bytes) -> bool:
        """Whether the view takes this message of ``topic`` (CDR ``data``)."""
        if self.k <= 1:
            return True
        if topic in _STAMPED:
            return (_stamp(data) or 0) // self.period_ns % self.k == 0
        if topic == topics.COMMANDS:
            self.commands += 1
            return self.commands % self.k == 0
        return True


def cost_line(callbacks: float, thread: float, child: float, taken: int) -> str:
    """The live-view node's closing line: its CPU cost [s] (``bench_live.py`` reads it).

    In CPU time, because a loaded machine's wall time hides a 5 % cost: the node's
    callbacks against everything else its thread did (in the composed layout, the whole
    graph), and the child process.
    """
    return (f"live view cost: callbacks {1e3 * callbacks:.1f} ms CPU of this thread's "
            f"{1e3 * thread:.1f} ms ({100 * callbacks / max(thread - callbacks, 1e-9):.2f} % "
            f"on top of the rest); view process {1e3 * child:.1f} ms CPU; {taken} messages "
            "taken")


def serve(inp: Connection, out: Connection) -> int:
    """Child side: run the feed and the server until the parent closes the pipe."""
    from ilc_ros.live.feed import LiveFeed

    try:  # a real-time graph's SCHED_FIFO is inherited: the view must not compete with it
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    spec = inp.recv()
    server = None
    try:
        if spec["address"]:
            from ilc_ros.live.server import LiveServer, parse_address

            server = LiveServer(*parse_address(spec["address"], "live.address"))
        feed = LiveFeed(spec["joints"], Path(spec["urdf"]), server.emit if server else _drop,
                        server.wanted if server else _never, int(spec.get("period_ns", 0)),
                        int(spec.get("scored_from", 0)))
    except IlcError as exc:
        out.send(("error", str(exc)))
        return 2
    out.send(("ready", server.port if server else 0))
    progress = Path(spec["progress"]) if spec.get("progress") else None
    _Serving(feed, server, out, progress).run(inp)
    return 0


class _Serving:
    """The child's loop: the parent's batches into the feed, and what the feed derives out
    to the server, to the parent (the topics its clients need) and to the progress file."""

    def __init__(self, feed: LiveFeed, server: LiveServer | None, out: Connection,
                 progress: Path | None) -> None:
        self.feed, self.server, self.out, self.progress = feed, server, out, progress
        self.last = {"statics": 0.0, "progress": 0.0}
        self.said: list[str] = []
        self.sent_ns, self.announced = -1, 0

    def run(self, inp: Connection) -> None:
        """Serve until the parent closes the pipe, then mark the progress done and stop."""
        while True:
            try:
                batch = inp.recv() if inp.poll(0.01) else []
            except (EOFError, OSError):
                break
            self.take(batch)
            self.publish(time.monotonic())
        if self.progress is not None:
            _write_json(self.progress, {**self.feed.progress(), "done": True})
        if self.server is not None:
            self.server.stop()

    def take(self, batch: list[Any]) -> None:
        """Feed a batch's messages, each at its stamp (or the feed's latest, or the start)."""
        feed = self.feed
        for topic, data, received in batch:
            if topic in _STAMPED:
                ns = _stamp(data)
            elif feed.now_ns:
                ns = feed.now_ns
            else:  # before the first sample: the trial start announced, on its clock
                self.announced = _first(data, self.announced)
                ns = self.announced or received
            if ns is not None:
                feed.on_message(topic, data, ns)

    def publish(self, now: float) -> None:
        """Send what is due at ``now`` [s, monotonic]: the server's clock, the RMSE history
        to a new subscriber, the statics each second, the sources, the progress."""
        feed, server = self.feed, self.server
        if server is not None:
            if feed.now_ns != self.sent_ns:
                self.sent_ns = feed.now_ns
                server.time(self.sent_ns)
            if server.rmse_subscribed:
                server.rmse_subscribed = False
                feed.history()
            if now - self.last["statics"] >= 1.0:
                self.last["statics"] = now
                feed.statics()
        if sorted(feed.sources()) != self.said:
            self.said = sorted(feed.sources())
            self.out.send(("sources", self.said))
        if self.progress is not None and now - self.last["progress"] >= 0.2:
            self.last["progress"] = now
            _write_json(self.progress, {**feed.progress(), "done": False})


def _stamp(data: bytes) -> int | None:
    try:
        return cdr_stamp_ns(data)
    except IlcError:
        return None


def _first(data: bytes, known: int) -> int:
    """The trial start [ns] an event announces (the experiment's clock: simulated in
    lockstep), else ``known``."""
    if data.find(b'"start_ns"') < 0:
        return known
    try:
        return int(json.loads(data[8:].rstrip(b"\x00").decode())["start_ns"])
    except (ValueError, KeyError, TypeError):
        return known


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    try:
        tmp.write_text(json.dumps(doc))
        os.replace(tmp, path)
    except OSError:
        pass  # the progress line is a convenience; the run goes on without it


def _drop(channel: str, data: bytes, log_ns: int) -> None:
    """No server: nothing is sent."""


def _never(channel: str) -> bool:
    return False


if __name__ == "__main__":
    sys.exit(serve(Connection(int(sys.argv[1]), writable=False),
                   Connection(int(sys.argv[2]), readable=False)))
