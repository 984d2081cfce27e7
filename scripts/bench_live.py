"""The ``--live`` part of ``bench_graph.py``: what the Foxglove view costs the graph.

Lockstep, per layout, ``--repeat`` rounds of three runs in turn (this machine's speed
drifts by 10-20 % over minutes): no view (the control), ``--live`` with no client, and
``--live`` with one client subscribed to every channel. The client runs in this
process (a thread, the ``websockets`` package, the Foxglove protocol by hand) and only
counts the message frames, as a viewer that keeps up would. Then real time (composed)
with one client: the real-time floors, per trial.
"""

from __future__ import annotations

import asyncio
import json
import re
import socket
import statistics
import struct
import threading
import time
from pathlib import Path
from typing import Any

#: The runs of a round: the control, then --live three ways.
VARIANTS = ("control", "no client", "one client", "one client, every sample")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class CountingClient(threading.Thread):
    """Connects to ``port`` (retrying), subscribes to every channel, counts frames."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port, self.frames, self.stop_at = port, 0, float("inf")
        self.counts: dict[str, int] = {}

    def run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        import websockets

        while time.time() < self.stop_at:
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{self.port}", max_size=None,
                                              subprotocols=["foxglove.sdk.v1"])  # type: ignore[list-item]
            except Exception:  # not up yet, or going down between runs
                await asyncio.sleep(0.1)
                continue
            topics: dict[int, str] = {}
            try:
                async for frame in ws:
                    if isinstance(frame, str):
                        msg = json.loads(frame)
                        if msg.get("op") == "advertise":
                            subs = []
                            for ch in msg["channels"]:
                                topics[len(topics) + 1] = ch["topic"]
                                subs.append({"id": len(topics), "channelId": ch["id"]})
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    elif frame[0] == 1:
                        t = topics[struct.unpack_from("<I", frame, 1)[0]]
                        self.counts[t] = self.counts.get(t, 0) + 1
                        self.frames += 1
            except Exception:  # the server went away with its run: connect to the next
                pass


_COST = re.compile(r"callbacks ([\d.]+) ms CPU of this thread's ([\d.]+) ms .*view process "
                   r"([\d.nan]+) ms CPU")


def cost(out: Path) -> tuple[float, float, float]:
    """(callbacks, thread, child) CPU [ms] from the live-view node's closing log line."""
    for log in ("composed.log", "live_view_node.log"):
        path = out / "logs" / log
        if path.exists() and (m := _COST.search(path.read_text())):
            return float(m.group(1)), float(m.group(2)), float(m.group(3))
    return (float("nan"),) * 3


def cpu_figures(cpu: dict[tuple[str, str], list[tuple[float, float, float]]],
                layout: str) -> None:
    """The composed graph's one thread, in CPU time: what --live adds to it.

    No client: the view's callbacks against the rest of the thread. A client: the whole
    thread (the taps' extra DDS deliveries are paid in the publishers) against the rest
    of the no-client runs' thread; the runs do the same work (lockstep, same config).
    """
    med = {w: tuple(statistics.median(x[i] for x in v) for i in range(3))
           for (lay, w), v in cpu.items() if lay == layout}
    cb, thread, _ = med["no client"]
    rest = thread - cb
    for what, (c, t, child) in med.items():
        extra = (t - rest) / rest
        print(f"live lockstep {layout:<9} --live {what}: graph thread CPU +{100 * extra:.2f} % "
              f"(median; thread {t:.0f} ms, view callbacks {c:.0f} ms, against {rest:.0f} ms "
              f"without); view process {child:.0f} ms CPU", flush=True)


def live_part(run: Any, rtf: Any, floors: dict[str, float], tmp: Path, config: Path,
              duration: float, iterations: int, repeat: int, layouts: list[str],
              realtime: bool) -> None:
    """Run and print the live view's cost figures (see the module notes)."""
    cpu: dict[tuple[str, str], list[tuple[float, float, float]]] = {}
    port = free_port()
    client = CountingClient(port)
    client.start()
    live = ["--live", f"127.0.0.1:{port}"]
    for layout in layouts:
        got: dict[str, list[float]] = {w: [] for w in VARIANTS}
        for rep in range(repeat):
            for what in got:
                out = tmp / f"live-{layout}-{what.replace(' ', '')}-{rep}"
                extra = [] if what == "control" else live
                if what == "no client":
                    extra = ["--live", f"127.0.0.1:{free_port()}"]  # nobody connects there
                if what == "one client, every sample":
                    extra = [*live, "--set", "live.rate=0"]
                before = client.frames
                doc = run("lockstep", out, config, duration, iterations, layout, extra=extra)
                got[what].append(rtf(doc, duration))
                if what != "control":
                    cpu.setdefault((layout, what), []).append(cost(out))
                seen = f"  client got {client.frames - before} messages" \
                    if what.startswith("one") else ""
                print(f"live lockstep {layout:<9} {what:<24} RTF {got[what][-1]:6.2f}{seen}",
                      flush=True)
        if layout == "composed":
            cpu_figures(cpu, layout)
        for what in VARIANTS[1:]:
            # Each run against the control of its own round: the drift cancels.
            ratios = [c / x for c, x in zip(got["control"], got[what], strict=True)]
            print(f"live lockstep {layout:<9} --live {what}: trial wall time x"
                  f"{statistics.median(ratios):.3f} of the control's (median of {repeat} "
                  f"rounds; each {' '.join(f'{r:.3f}' for r in ratios)})", flush=True)
    if realtime:
        before = client.frames
        doc = run("realtime", tmp / "live-realtime", config, duration, iterations,
                  "composed", extra=live)
        for t in doc["trials"]:
            ok = (t["on_time_fraction"] >= floors["on_time"]
                  and t["jitter_p99_ms"] <= floors["jitter_p99_ms"])
            print(f"live realtime composed, one client: trial {t['index']} on time "
                  f"{100 * t['on_time_fraction']:6.2f} %  jitter p99 {t['jitter_p99_ms']:.3f} "
                  f"ms  {t['status']}  {'meets' if ok else 'MISSES'} the timing floors",
                  flush=True)
        print(f"live realtime: client got {client.frames - before} messages", flush=True)
    client.stop_at = 0.0
