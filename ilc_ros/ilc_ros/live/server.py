"""The Foxglove WebSocket server of the live view and of playback (foxglove-sdk).

One :class:`LiveServer` per process: its own ``foxglove.Context`` (so nothing else in
the process logs to it), one channel per output of :mod:`ilc_ros.live.feed` with the
ROS 2 schema (``ros2msg``, CDR messages, as foxglove_bridge advertises them) or, for
``/ilc/trial_rmse``, a JSON schema. The server runs on foxglove-sdk's own threads: a
``log`` queues the message for each subscribed client and returns (about 3 µs,
measured); a client that falls :data:`BACKLOG` messages behind loses its oldest ones,
and the graph never waits for it.
"""

from __future__ import annotations

import errno
import socket
from typing import Any

from ilc_ros.core.errors import IlcConfigError

__all__ = ["LiveServer", "parse_address", "check_port", "DEFAULT_ADDRESS", "BACKLOG"]

DEFAULT_ADDRESS = "127.0.0.1:8765"
#: Messages queued per client before its oldest are dropped: 2 s of a lockstep run's
#: samples and derived channels (about 8 a sample at 7,000 samples/s would be 56,000;
#: a client that keeps up never holds more than a few hundred).
BACKLOG = 32768


def parse_address(text: str, flag: str = "--live") -> tuple[str, int]:
    """``HOST:PORT`` (or ``PORT``) as ``(host, port)``; a bad one raises naming ``flag``."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "127.0.0.1", text
    try:
        number = int(port)
    except ValueError:
        raise IlcConfigError(flag, text, "expected HOST:PORT, e.g. 127.0.0.1:8765") from None
    if not 0 <= number <= 65535:
        raise IlcConfigError(flag, text, "the port must be in 0..65535")
    return host.strip("[]") or "127.0.0.1", number


def check_port(host: str, port: int, flag: str = "--live") -> None:
    """Raise :class:`IlcConfigError` naming ``flag`` if ``host:port`` cannot be listened on.

    Bound with SO_REUSEADDR, as the server binds: a port left in TIME_WAIT by the last
    run is free, one another process listens on is not.
    """
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError as exc:
        raise IlcConfigError(flag, f"{host}:{port}", f"unknown host: {exc}") from None
    family, kind, proto, _, addr = infos[0]
    with socket.socket(family, kind, proto) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as exc:
            why = "the port is in use (another viewer or run?); choose another with " \
                  f"{flag} HOST:PORT" if exc.errno == errno.EADDRINUSE else str(exc)
            raise IlcConfigError(flag, f"{host}:{port}", why) from None


class LiveServer:
    """A Foxglove server with the view's channels.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: any free one; see :attr:`port`).
    name : str
        The server name the app shows.
    **options
        Passed to ``foxglove.start_server`` (playback: ``playback_time_range``,
        ``server_listener``, capabilities).
    """

    def __init__(self, host: str, port: int, name: str = "ilc_ros", **options: Any) -> None:
        from foxglove.websocket import Capability, ServerListener

        import foxglove
        from foxglove import Channel, Schema
        from ilc_ros.live.feed import OUTPUTS, RMSE_SCHEMA, TRIAL_RMSE
        from ilc_ros.recording.definitions import message_definition

        owner = self

        class _Listener(ServerListener):
            def on_subscribe(self, client: Any, channel: Any) -> None:
                if channel.topic == TRIAL_RMSE:
                    owner.rmse_subscribed = True  # the node re-sends the past trials

        self.rmse_subscribed = False
        self.context = foxglove.Context()
        self.channels: dict[str, Any] = {}
        for topic, ros_type in OUTPUTS.items():
            if ros_type is None:
                self.channels[topic] = Channel(topic, schema=RMSE_SCHEMA, context=self.context)
            else:
                schema = Schema(name=ros_type, encoding="ros2msg",
                                data=message_definition(ros_type).encode())
                self.channels[topic] = Channel(topic, schema=schema, message_encoding="cdr",
                                               context=self.context)
        caps = options.pop("capabilities", [])
        options.setdefault("server_listener", _Listener())
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, context=self.context,
                capabilities=[Capability.Time, *caps], message_backlog_size=BACKLOG,
                **options)
        except RuntimeError as exc:  # foxglove raises FoxgloveError as a RuntimeError
            raise IlcConfigError("live.address", f"{host}:{port}", str(exc)) from None
        self.port = int(self.server.port)
        self._logs = {t: c.base.log for t, c in self.channels.items()}
        self._sinks = {t: c.base.has_sinks for t, c in self.channels.items()}

    def emit(self, channel: str, data: bytes, log_ns: int) -> None:
        """Queue ``data`` on ``channel`` for every client subscribed to it."""
        self._logs[channel](data, log_ns)

    def wanted(self, channel: str) -> bool:
        """Whether a client is subscribed to ``channel``."""
        return bool(self._sinks[channel]())

    def time(self, ns: int) -> None:
        """Tell the clients the experiment's time [ns] (their clock in lockstep)."""
        self.server.broadcast_time(ns)

    def stop(self) -> None:
        self.server.stop()
