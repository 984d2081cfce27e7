"""recording.trials: the recorder's bag policy, state by state (fake bags, no ROS)."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest
from ilc_ros.core.errors import IlcError
from ilc_ros.recording.trials import (
    GRACE,
    PER_SAMPLE,
    BagFailed,
    TrialBags,
    recorded_topics,
)
from ilc_ros.transport import topics
from ilc_ros.transport.protocol import Abort, End, Fault, Prepare, Ready, Recorded, Shutdown

N = 3  # samples a trial


class FakeBag:
    """A TrialBag that keeps what it is given; ``fail`` names the call that raises."""

    def __init__(self, path: Path, trial: int, fail: str = "") -> None:
        if fail == "open":
            raise IlcError(f"no space left on device creating {path}")
        self.path, self.trial, self.fail = path, trial, fail
        self.counts: dict[str, int] = {}
        self.written: list[tuple[str, bytes, int, int]] = []
        self.flushed = self.closed = False

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        self.written.append((topic, data, log_time_ns, publish_time_ns))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def flush(self) -> None:
        if self.fail == "flush":
            raise IlcError(f"no space left on device writing {self.path}")
        self.flushed = True

    def close(self) -> Path:
        if self.fail == "close":
            raise IlcError(f"no space left on device finishing {self.path}")
        self.closed = True
        return self.path


def stamped(ns: int) -> bytes:
    """CDR of a message that starts with a stamp (little-endian)."""
    return b"\x00\x01\x00\x00" + struct.pack("<iI", *divmod(ns, 10**9)) + b"\x00" * 8


class Recorder:
    """TrialBags with fake bags, and the bags it opened."""

    def __init__(self, mode: str = "lockstep", fail: dict[int, str] | None = None) -> None:
        self.opened: list[FakeBag] = []
        self.fail = fail or {}

        def open_bag(path: Path, trial: int) -> FakeBag:
            bag = FakeBag(path, trial, self.fail.get(trial, ""))
            self.opened.append(bag)
            return bag

        self.tb = TrialBags(Path("/run/bags"), recorded_topics(mode), mode == "lockstep",
                            open_bag, "bag_recorder")

    def whole_trial(self, now: float = 0.0) -> None:
        """Every per-sample topic's N messages of the open trial."""
        got = [(10 + i, t, stamped(1000 + i)) for i in range(N) for t in PER_SAMPLE
               if t in self.tb.recorded]
        self.tb.take(got, 99, now)


def prepare(k: int, homing: bool = False) -> Prepare:
    return Prepare(k, start_ns=1000, n_samples=N, period_ns=1, homing=homing)


def test_recorded_topics_by_mode() -> None:
    lock, rt, hw = (recorded_topics(m) for m in ("lockstep", "realtime", "hardware"))
    assert topics.CLOCK in lock and topics.CLOCK not in rt and topics.CLOCK not in hw
    assert topics.TRUE_TRAJECTORY in rt and topics.TRUE_TRAJECTORY not in hw
    assert topics.EFFORT_TOTAL not in lock  # a stamped copy of the command: not recorded
    assert set(lock) - {topics.CLOCK} == set(rt)


def test_prepare_opens_the_trials_bag_with_the_latched_inputs_and_answers_ready() -> None:
    r = Recorder()
    r.tb.take([(5, topics.REFERENCE, stamped(1000)), (6, topics.FEEDFORWARD, b"ff")], 99, 0.0)
    assert r.tb.dropped == 0  # latched topics are kept for the next bag, not dropped
    out = r.tb.event(prepare(0), 0.0)
    assert out == [Ready(0, node="bag_recorder")]
    (bag,) = r.opened
    assert bag.path == Path("/run/bags/trial_0000") and bag.trial == 0
    assert [w[0] for w in bag.written] == [topics.REFERENCE, topics.FEEDFORWARD]
    assert r.tb.event(prepare(0), 1.0) == [Ready(0, node="bag_recorder")]  # lost ready
    assert len(r.opened) == 1  # the same bag
    assert r.tb.event(prepare(1, homing=True), 2.0) == []  # a homing move: no bag
    assert len(r.opened) == 1 and r.tb.writer is bag


def test_log_and_publish_times() -> None:
    lock = Recorder()
    lock.tb.event(prepare(0), 0.0)
    lock.tb.take([(20, topics.COMMANDS, b"cmd"), (10, topics.CLOCK, stamped(5000))], 99, 0.0)
    # in the order received; lockstep logs at the latest /clock; unstamped: pub = log
    assert [w[0] for w in lock.opened[0].written] == [topics.CLOCK, topics.COMMANDS]
    assert lock.opened[0].written[1][2:] == (5000, 5000)
    rt = Recorder("realtime")
    rt.tb.event(prepare(0), 0.0)
    rt.tb.take([(0, topics.JOINT_STATES, stamped(1234)), (77, topics.COMMANDS, b"c")], 99, 0.0)
    # real time logs the receive time (0: none, the wall clock); stamped: pub = stamp
    assert rt.opened[0].written[0][2:] == (99, 1234)
    assert rt.opened[0].written[1][2:] == (77, 77)
    assert rt.opened[0].flushed


def test_samples_with_no_bag_open_are_counted_dropped() -> None:
    r = Recorder()
    r.tb.take([(1, topics.JOINT_STATES, stamped(1)), (2, topics.COMMANDS, b"c")], 99, 0.0)
    assert r.tb.dropped == 2 and not r.opened


def test_end_closes_once_the_update_and_every_sample_are_in() -> None:
    r = Recorder()
    r.tb.event(prepare(0), 0.0)
    assert r.tb.event(End(0, status="done"), 1.0) == []
    assert r.tb.closing_at == 1.0 + GRACE  # nothing in yet: wait, GRACE at most
    r.whole_trial(now=2.0)
    assert r.tb.closing_at == 1.0 + GRACE  # the update is still missing
    r.tb.take([(50, topics.FEEDFORWARD_NEXT, b"next")], 99, 3.0)
    assert r.tb.closing_at == 3.0  # all in: close now
    assert r.tb.due(2.9) == []
    (rec,) = r.tb.due(3.0)
    assert isinstance(rec, Recorded) and rec.trial == 0 and rec.path == "/run/bags/trial_0000"
    assert json.loads(rec.counts)[topics.JOINT_STATES] == N and r.opened[0].closed
    assert r.tb.writer is None and r.tb.due(100.0) == []


def test_all_in_before_the_end_closes_at_the_end() -> None:
    r = Recorder()
    r.tb.event(prepare(0), 0.0)
    r.whole_trial()
    r.tb.take([(50, topics.FEEDFORWARD_NEXT, b"next")], 99, 0.5)
    assert r.tb.closing_at is None  # the trial has not ended
    r.tb.event(End(0, status="done"), 4.0)
    assert r.tb.closing_at == 4.0


def test_end_without_the_update_closes_after_grace() -> None:
    r = Recorder()
    r.tb.event(prepare(0), 0.0)
    r.tb.event(End(1, status="done"), 1.0)  # another trial's end: ignored
    assert r.tb.closing_at is None
    r.tb.event(End(0, status="done"), 1.0)
    assert r.tb.due(1.0 + GRACE - 0.01) == []
    assert len(r.tb.due(1.0 + GRACE)) == 1


@pytest.mark.parametrize("ev", [End(0, status="aborted"), Abort(0)])
def test_an_aborted_trial_closes_at_once(ev: End | Abort) -> None:
    r = Recorder()
    r.tb.event(prepare(0), 0.0)
    r.tb.event(ev, 2.0)
    assert r.tb.closing_at == 2.0 and len(r.tb.due(2.0)) == 1


def test_the_next_prepare_closes_the_open_bag_first() -> None:
    r = Recorder()
    r.tb.event(prepare(0), 0.0)
    out = r.tb.event(prepare(1), 1.0)
    assert [type(o) for o in out] == [Recorded, Ready]
    assert out[0].trial == 0 and out[1].trial == 1 and r.opened[0].closed
    assert r.tb.trial == 1 and r.tb.writer is r.opened[1]
    assert r.tb.closing_at is None and not r.tb.ended and not r.tb.next_seen


def test_shutdown_closes_the_open_bag() -> None:
    r = Recorder()
    assert r.tb.event(Shutdown(), 0.0) == []
    r.tb.event(prepare(0), 0.0)
    (rec,) = r.tb.event(Shutdown(), 1.0)
    assert isinstance(rec, Recorded) and r.tb.writer is None


def _fault(k: int, why: str) -> Fault:
    return Fault(k, source="bag_recorder", reason=why)


def test_a_bag_that_cannot_open_stops_the_recording_in_place_of_ready() -> None:
    r = Recorder(fail={0: "open"})
    out = r.tb.event(prepare(0), 0.0)
    why = "recording stopped: no space left on device creating /run/bags/trial_0000 (trial 0)"
    assert out == [BagFailed(why), _fault(0, why)]  # the manager waits for a ready now
    assert r.tb.writer is None and r.tb.failed == why
    assert r.tb.event(prepare(0), 1.0) == []  # a repeated prepare: nothing more
    assert r.tb.event(prepare(1), 2.0) == [] and len(r.opened) == 0


def test_a_bag_that_cannot_close_stops_the_recording_in_place_of_recorded() -> None:
    r = Recorder(fail={1: "close"})
    r.tb.event(prepare(0), 0.0)
    r.tb.event(prepare(1), 1.0)  # trial 0's bag closes fine
    out = r.tb.event(prepare(2), 2.0)
    why = ("recording stopped: no space left on device finishing /run/bags/trial_0001 "
           "(trial 1); earlier trials' bags are intact")
    assert out == [BagFailed(why), _fault(1, why)]
    assert r.opened[0].closed and len(r.opened) == 2  # no bag for trial 2


def test_a_failed_write_is_told_once_when_its_trial_has_ended() -> None:
    """The trial runs on unrecorded: a fault while it runs would abort it, and a resumed
    run could not give the unbroken run's figures."""
    r = Recorder(fail={0: "flush"})
    r.tb.event(prepare(0), 0.0)
    out = r.tb.take([(1, topics.COMMANDS, b"c")], 99, 0.0)
    why = "recording stopped: no space left on device writing /run/bags/trial_0000 (trial 0)"
    assert out == [BagFailed(why)] and r.tb.writer is None
    assert r.tb.take([(2, topics.COMMANDS, b"c")], 99, 0.0) == []  # stopped: dropped
    assert r.tb.event(Abort(0, reason="x"), 0.5) == []
    assert r.tb.event(End(0, status="ok"), 1.0) == [_fault(0, why)]
    assert r.tb.event(End(0, status="learning", resend=True), 4.0) == []  # once
    assert r.tb.due(20.0) == [] and r.tb.event(Shutdown(), 21.0) == []


def test_a_failure_after_the_end_is_told_at_once() -> None:
    r = Recorder(fail={0: "flush"})
    r.tb.event(prepare(0), 0.0)
    r.tb.event(End(0, status="ok"), 1.0)
    (failed, fault) = r.tb.take([(1, topics.FEEDFORWARD_NEXT, b"u")], 99, 1.1)
    assert isinstance(failed, BagFailed) and fault == _fault(0, failed.why)


def test_no_fault_to_a_manager_that_does_not_wait() -> None:
    r = Recorder(fail={0: "flush"})
    r.tb.waited = False
    r.tb.event(prepare(0), 0.0)
    (failed,) = r.tb.take([(1, topics.COMMANDS, b"c")], 99, 0.0)
    assert isinstance(failed, BagFailed)
    assert r.tb.event(End(0, status="ok"), 1.0) == []


def test_an_error_from_outside_the_policy_stops_it_too() -> None:
    r = Recorder()
    r.tb.event(prepare(0), 0.0)
    (failed,) = r.tb.stop("the bag writer process is gone (exit code -9): EOFError")
    assert failed.why == ("recording stopped: the bag writer process is gone (exit code -9): "
                          "EOFError (trial 0)")
    assert r.tb.stop("again") == []  # one line, once


def test_awaited_publishers_leave_out_what_comes_after_the_start() -> None:
    r = Recorder("realtime")
    assert topics.TRUE_TRAJECTORY not in r.tb.awaited and topics.EVENTS not in r.tb.awaited
    assert topics.JOINT_STATES in r.tb.awaited and topics.REFERENCE in r.tb.awaited
