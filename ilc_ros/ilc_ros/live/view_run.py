"""``scripts/view_run.py RUN_DIR``: a run's bags served to Foxglove with playback control.

Exit codes: 0 stopped (Ctrl-C, or ``--exit-at-end``), 2 bad input (no such run, no
bags, the address in use), as the runner.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from ilc_ros.core.errors import IlcConfigError, exit_code

__all__ = ["main"]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    from ilc_ros.live.server import DEFAULT_ADDRESS

    ap = argparse.ArgumentParser(prog="view_run.py", description=(
        "Serve a run's bags to Foxglove (ws://HOST:PORT, layout foxglove/ilc_ros.json) "
        "with play, pause, seek and speed; trials one after another."))
    ap.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    ap.add_argument("--address", default=DEFAULT_ADDRESS, metavar="HOST:PORT",
                    help=f"where to listen (default {DEFAULT_ADDRESS})")
    ap.add_argument("--speed", type=float, default=1.0, help="initial speed (x real time)")
    ap.add_argument("--play", action="store_true", help="start playing without a client's "
                    "play command (the app normally sends one)")
    ap.add_argument("--exit-at-end", action="store_true", help="exit when the run has played")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    args = parse_args(argv)
    try:
        from ilc_ros.live.playback import RunPlayer
        from ilc_ros.live.server import check_port, parse_address

        host, port = parse_address(args.address, "--address")
        check_port(host, port, "--address")
        player = RunPlayer(args.run_dir)
        server = _server(player, host, port)
    except IlcConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exit_code(exc)
    first, last = player.range
    print(f"view_run: {len(player.trials)} trials, {(last - first) * 1e-9:.1f} s of "
          f"experiment time; Foxglove: connect to ws://{host}:{server.port}, layout "
          "foxglove/ilc_ros.json; Ctrl-C stops", flush=True)
    player.control(args.play or None, args.speed, None)
    was_playing, t = player.playing, time.perf_counter()
    try:
        while True:
            now = time.perf_counter()
            player.step(server.emit, now - t)
            t = now
            server.time(player.now)
            if was_playing and not player.playing and player.ended():
                _state(server, player, None)  # tell the app the run has played
                if args.exit_at_end:
                    break
            was_playing = player.playing
            time.sleep(player.wall_sleep())
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0


def _server(player: Any, host: str, port: int) -> Any:
    from foxglove.websocket import Capability, PlaybackCommand, ServerListener

    from ilc_ros.live.server import LiveServer

    class Listener(ServerListener):
        def on_playback_control_request(self, req: Any) -> Any:
            seeked = player.control(req.playback_command == PlaybackCommand.Play,
                                    req.playback_speed, req.seek_time)
            return _state(None, player, req.request_id, seeked)

    return LiveServer(host, port, name=f"ilc_ros run {player.trials[0].path.parents[2].name}",
                      capabilities=[Capability.PlaybackControl], server_listener=Listener(),
                      playback_time_range=player.range)


def _state(server: Any, player: Any, request_id: str | None, seeked: bool = False) -> Any:
    from foxglove.websocket import PlaybackState, PlaybackStatus

    status = PlaybackStatus.Playing if player.playing else (
        PlaybackStatus.Ended if player.ended() else PlaybackStatus.Paused)
    state = PlaybackState(status=status, current_time=player.now,
                          playback_speed=player.speed, did_seek=seeked, request_id=request_id)
    if server is not None:
        server.server.broadcast_playback_state(state)
    return state
