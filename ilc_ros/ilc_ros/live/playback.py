"""A finished run's bags played to Foxglove, trial after trial, with playback control.

:class:`RunPlayer` puts a run's trial bags on one timeline (their log times: the
experiment's clock) and plays it through the same :class:`~ilc_ros.live.feed.LiveFeed`
the live view uses, so a recorded run shows the same channels (q_d, error, transforms,
per-trial RMSE) and the same layout works. One trial is in memory at a time, derived
when playback enters it. The Foxglove app's controls (play, pause, seek, speed) reach
:meth:`RunPlayer.control` through foxglove-sdk's playback-control capability.
"""

from __future__ import annotations

import bisect
import json
import re
import threading
import time
from pathlib import Path
from typing import Any

from ilc_ros.core.config import validate_config
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.live.arm import ArmKinematics, display_urdf
from ilc_ros.live.feed import (
    ROBOT_DESCRIPTION,
    TF_STATIC,
    TRIAL_RMSE,
    LiveFeed,
    cdr_string,
    cdr_tf,
    rmse_message,
)

__all__ = ["RunPlayer", "TrialSpan"]

_TRIAL = re.compile(r"^trial_(\d{4})$")
#: Playback speeds the player accepts (factor of the experiment's time).
SPEEDS = (0.01, 100.0)
#: A pause between trials longer than this [s of experiment time] is skipped.
MAX_GAP = 0.5


class TrialSpan:
    """One trial's bag: index, MCAP file, first and last log time [ns]."""

    def __init__(self, index: int, path: Path, start: int, end: int) -> None:
        self.index, self.path, self.start, self.end = index, path, start, end


def _span(index: int, path: Path) -> TrialSpan | None:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        reader = make_reader(fh)
        try:
            stats = reader.get_summary()
            if stats is not None and stats.statistics is not None \
                    and stats.statistics.message_count:
                st = stats.statistics
                return TrialSpan(index, path, st.message_start_time, st.message_end_time)
        except Exception:  # no summary (a recovered or cut file): read it through
            pass
        times = [m.log_time for _, _, m in reader.iter_messages()]
    return TrialSpan(index, path, min(times), max(times)) if times else None


class RunPlayer:
    """Plays ``run_dir``'s bags to a :class:`~ilc_ros.live.server.LiveServer`.

    Parameters
    ----------
    run_dir : Path
        A run directory with ``summary.json`` and ``bags/trial_XXXX/``.
    """

    def __init__(self, run_dir: Path) -> None:
        from ilc_ros.core.model.robot import resolve_package_uri

        try:
            doc = json.loads((run_dir / "summary.json").read_text())
        except (OSError, ValueError) as exc:
            raise IlcConfigError("RUN_DIR", str(run_dir), f"no summary.json: {exc}") from None
        cfg = validate_config(doc["config"])
        self.joints = list(cfg.robot.joints)
        self.scored_from = cfg.scored_from  # the run-up's samples are not scored
        self.urdf = resolve_package_uri(cfg.robot.urdf, Path(cfg.config_dir))
        spans = []
        for bag in sorted((run_dir / "bags").glob("trial_*")):
            m = _TRIAL.match(bag.name)
            files = sorted(bag.glob("*.mcap"))
            if m and files and (s := _span(int(m.group(1)), files[0])) is not None:
                spans.append(s)
        if not spans:
            raise IlcConfigError("RUN_DIR", str(run_dir), "no trial bags in its bags/")
        self.trials = spans
        self.range = (spans[0].start, spans[-1].end)
        self.lock = threading.Lock()
        self.playing, self.speed, self.now = False, 1.0, self.range[0]
        self.loaded: int | None = None
        self.times: list[int] = []
        self.msgs: list[tuple[int, str, bytes]] = []
        self.pos = 0
        self.seeked = True  # the statics and the RMSE history go out first
        self.statics_sent = 0.0
        # Per trial, from summary.json at its bag's end: a seek shows every earlier one.
        by_index = {t.index: t for t in spans}
        self.rmse = {int(t["index"]): (by_index[int(t["index"])].end, rmse_message(
            int(t["index"]), str(t.get("status", "")), self.joints, t["rmse"],
            int(t.get("samples", 0)), t.get("abort_reason"))) for t in doc.get("trials", [])
            if int(t["index"]) in by_index}
        self.description = cdr_string(display_urdf(self.urdf))
        self.arm = ArmKinematics(self.urdf, self.joints)

    def _trial_at(self, ns: int) -> int:
        """Index into :attr:`trials` of the trial playing at ``ns`` (or the next one)."""
        starts = [t.start for t in self.trials]
        i = bisect.bisect_right(starts, ns) - 1
        if i >= 0 and ns > self.trials[i].end and i + 1 < len(self.trials):
            i += 1
        return max(i, 0)

    def _load(self, i: int) -> None:
        """Read trial ``i``'s bag through a fresh feed into a time-ordered list."""
        from mcap.reader import make_reader

        out: list[tuple[int, str, bytes]] = []
        feed = LiveFeed(self.joints, self.urdf, lambda c, d, t: out.append((t, c, d)),
                        scored_from=self.scored_from)
        with self.trials[i].path.open("rb") as fh:
            for _, ch, m in make_reader(fh).iter_messages(log_time_order=True):
                feed.on_message(ch.topic, m.data, m.log_time)
        out = [m for m in out if m[1] != TRIAL_RMSE]  # summary.json's, at the bag's end:
        if (fig := self.rmse.get(self.trials[i].index)) is not None:
            out.append((fig[0], TRIAL_RMSE, fig[1]))
        out.sort(key=lambda x: x[0])
        self.loaded, self.msgs = i, out
        self.times = [t for t, _, _ in out]

    def seek(self, ns: int) -> None:
        ns = min(max(ns, self.range[0]), self.range[1])
        i = self._trial_at(ns)
        if i != self.loaded:
            self._load(i)
        self.now = max(ns, self.trials[i].start)
        self.pos = bisect.bisect_left(self.times, self.now)
        self.seeked = True

    def control(self, play: bool | None, speed: float | None, seek: int | None) -> bool:
        """Apply a client's request; returns whether it seeked."""
        with self.lock:
            if seek is not None:
                self.seek(int(seek))
            if speed is not None and speed > 0:
                self.speed = min(max(float(speed), SPEEDS[0]), SPEEDS[1])
            if play is not None:
                self.playing = play and self.now < self.range[1]
            return seek is not None

    def ended(self) -> bool:
        return self.now >= self.range[1] and self.pos >= len(self.msgs)

    def step(self, emit: Any, dt: float) -> None:
        """Advance by ``dt`` wall seconds (times the speed) and emit what falls due.

        The messages are collected under the lock and emitted after it: the server's
        thread takes the lock for a client's request (:meth:`control`).
        """
        due: list[tuple[int, str, bytes]] = []
        with self.lock:
            if self.loaded is None:
                self.seek(self.now)
            if self.seeked:
                self._resend(due)
            elif time.monotonic() - self.statics_sent > 1.0:  # for clients that came later
                self._statics(due)
            if self.playing:
                self._advance(round(dt * self.speed * 1e9), due)
        for t, c, d in due:
            emit(c, d, t)

    def _advance(self, step_ns: int, due: list[tuple[int, str, bytes]]) -> None:
        self.now += step_ns
        while True:
            while self.pos < len(self.msgs) and self.times[self.pos] <= self.now:
                due.append(self.msgs[self.pos])
                self.pos += 1
            if self.pos < len(self.msgs) or self.loaded is None \
                    or self.loaded + 1 >= len(self.trials):
                break
            nxt = self.trials[self.loaded + 1]  # trial after trial
            self._load(self.loaded + 1)
            self.pos = 0
            if nxt.start - self.now > MAX_GAP * 1e9:
                self.now = nxt.start  # no waiting through the pause between trials
            if nxt.start > self.now:
                break
        if self.now >= self.range[1] and self.pos >= len(self.msgs):
            self.now, self.playing = self.range[1], False

    def wall_sleep(self) -> float:
        """How long the serving loop sleeps between steps [s]."""
        return 0.01 if self.playing else 0.05

    def _resend(self, due: list[tuple[int, str, bytes]]) -> None:
        """After a seek: the robot, and the figures of the trials finished by now."""
        self.seeked = False
        self._statics(due)
        for t, d in sorted(self.rmse.values()):
            if t < self.now:
                due.append((self.now, TRIAL_RMSE, d))

    def _statics(self, due: list[tuple[int, str, bytes]]) -> None:
        self.statics_sent = time.monotonic()
        due.append((self.now, ROBOT_DESCRIPTION, self.description))
        due.append((self.now, TF_STATIC, cdr_tf(self.arm.static(), self.now)))
