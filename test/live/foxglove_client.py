"""A Foxglove WebSocket client for the tests, written from the protocol, not the project.

Speaks ``foxglove.sdk.v1`` by hand with the ``websockets`` package (ws-protocol spec:
JSON text frames ``serverInfo``/``advertise``/``subscribe``; binary frames, opcode 1
message data ``u32 subscription, u64 log time, payload``, 2 time, 5 playback state)
and decodes CDR with rosbags, so nothing of ilc_ros checks itself.
"""

from __future__ import annotations

import asyncio
import functools
import json
import struct
import threading
import time
from typing import Any

SUBPROTOCOL = "foxglove.sdk.v1"


class Client(threading.Thread):
    """Connects to ``ws://127.0.0.1:PORT`` (retrying until ``connect_timeout``),
    subscribes to every advertised channel and keeps every message:
    ``messages[topic] = [(log_time, payload), ...]``; ``channels[topic]`` the advert."""

    def __init__(self, port: int, connect_timeout: float = 120.0,
                 only: set[str] | None = None) -> None:
        super().__init__(daemon=True)
        self.port, self.connect_timeout, self.only = port, connect_timeout, only
        self.messages: dict[str, list[tuple[int, bytes]]] = {}
        self.channels: dict[str, dict[str, Any]] = {}
        self.server_info: dict[str, Any] = {}
        self.states: list[dict[str, Any]] = []
        self.subscribed = threading.Event()
        self.closed = threading.Event()
        self.error: BaseException | None = None
        self._outbox: asyncio.Queue[bytes | str] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._halt = False

    def run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # reported by the test
            self.error = exc
        finally:
            self.closed.set()

    def send(self, frame: bytes | str) -> None:
        """Send a frame from the test's thread."""
        assert self._loop is not None and self._outbox is not None
        self._loop.call_soon_threadsafe(self._outbox.put_nowait, frame)

    def stop(self) -> None:
        self._halt = True

    def playback(self, play: bool, speed: float = 1.0, seek: int | None = None,
                 request_id: str = "r") -> None:
        """A ``playbackControlRequest`` (binary opcode 3)."""
        rid = request_id.encode()
        self.send(struct.pack("<BBfBQI", 3, 0 if play else 1, speed, seek is not None,
                              seek or 0, len(rid)) + rid)

    async def _main(self) -> None:
        import websockets

        self._loop = asyncio.get_running_loop()
        self._outbox = asyncio.Queue()
        end = time.monotonic() + self.connect_timeout
        while True:
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{self.port}", max_size=None,
                                              subprotocols=[SUBPROTOCOL])  # type: ignore[list-item]
                break
            except (OSError, websockets.InvalidHandshake):  # not listening yet
                if time.monotonic() > end:
                    raise
                await asyncio.sleep(0.05)
        assert ws.subprotocol == SUBPROTOCOL
        sender = asyncio.create_task(self._send(ws))
        topics: dict[int, str] = {}
        try:
            while not self._halt:
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "serverInfo":
                        self.server_info = msg
                    elif msg["op"] == "advertise":
                        subs = []
                        for ch in msg["channels"]:
                            if self.only is not None and ch["topic"] not in self.only:
                                continue
                            self.channels[ch["topic"]] = ch
                            topics[len(topics) + 1] = ch["topic"]
                            subs.append({"id": len(topics), "channelId": ch["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                        self.subscribed.set()
                elif frame[0] == 1:
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    self.messages.setdefault(topics[sub], []).append((log_time, frame[13:]))
                elif frame[0] == 5:  # playback state: status, time, speed, did_seek, id
                    status, now, speed, seeked, n = struct.unpack_from("<BQfBI", frame, 1)
                    self.states.append({"status": status, "time": now, "speed": speed,
                                        "did_seek": bool(seeked),
                                        "request_id": frame[19:19 + n].decode()})
        except websockets.ConnectionClosed:
            pass
        finally:
            sender.cancel()
            await ws.close()

    async def _send(self, ws: Any) -> None:
        assert self._outbox is not None
        while True:
            await ws.send(await self._outbox.get())


@functools.cache
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def decode(payload: bytes, ros_type: str) -> Any:
    """CDR -> message, with rosbags' Jazzy type store (not the project's code)."""
    return _typestore().deserialize_cdr(payload, ros_type)
