"""core.sequencer: the iteration manager's protocol, state by state, on a fake clock."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from ilc_ros.core.checks import array_crc
from ilc_ros.core.protocol import actions as act
from ilc_ros.core.protocol.actions import State
from ilc_ros.core.protocol.sequencer import FOLLOWERS, Sequencer
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.transport import protocol as evt

NS = 1_000_000_000


class FakeClock:
    def __init__(self) -> None:
        self.t, self.p, self.wall = 100.0, 5.0, 7 * NS

    def monotonic(self) -> float:
        return self.t

    def perf(self) -> float:
        return self.p

    def wall_ns(self) -> int:
        return self.wall


class FakeStore:
    def __init__(self) -> None:
        self.memories: dict[int, np.ndarray] = {}
        self.trials: list[tuple[int, np.ndarray, str, dict[str, Any]]] = []
        self.writes: list[dict[str, Any]] = []

    def save_memory(self, trial: int, memory: np.ndarray) -> None:
        self.memories[trial] = memory.copy()

    def add_trial(self, trial: int, rmse: np.ndarray, status: str, **fields: Any) -> None:
        self.trials.append((trial, rmse, status, fields))

    def write(self, **fields: Any) -> None:
        self.writes.append(fields)


Made = tuple[Sequencer, FakeClock, FakeStore]


@pytest.fixture
def make(paper_config: Callable[..., dict[str, Any]]) -> Callable[..., Made]:
    def build(mode: str = "lockstep", iterations: int = 1, wait_recorder: bool = False,
              *overrides: str) -> Made:
        cfg = paper_config(f"trial.iterations={iterations}", "trial.duration=0.05", *overrides)
        clock, store = FakeClock(), FakeStore()
        exp = Experiment(cfg)
        return Sequencer(exp, cfg, mode, store, clock, wait_recorder), clock, store

    return build


def sent(actions: list[act.Action], kind: type[evt.Event] = evt.Event) -> list[evt.Event]:
    return [a.event for a in actions if isinstance(a, act.Send) and isinstance(a.event, kind)]


def to_running(seq: Sequencer, clock: FakeClock) -> list[act.Action]:
    """idle -> preparing -> (every ready) -> resetting -> running."""
    seq.tick()
    for node in FOLLOWERS:
        seq.on_event(evt.Ready(seq.k, node=node))
    assert seq.tick(can_reset=True) == [act.CallReset()]
    return seq.on_reset(True, "")


def test_a_fresh_run_stores_trial_0s_memory(make: Callable[..., Made]) -> None:
    seq, _, store = make()
    seq.begin()
    assert list(store.memories) == [0] and not store.memories[0].any()


def test_idle_prepares_the_trial(make: Callable[..., Made]) -> None:
    seq, _, _ = make()
    (phase,) = seq.tick()
    assert seq.state is State.PREPARING
    assert isinstance(phase, act.PublishPhase)
    assert phase.start_ns == 2 * NS  # a whole second after the end of the 0.05 s trial at 0
    assert phase.knots is seq.exp.knots
    (prep,) = sent(seq.tick())  # the next check announces it
    assert isinstance(prep, evt.Prepare) and prep.start_ns == 2 * NS and not prep.homing
    assert prep.n_samples == seq.exp.n_samples and prep.period_ns == seq.exp.period_ns
    assert prep.feedforward_crc == array_crc(seq.book.memory)


def test_preparing_waits_for_every_ready_and_resends_prepare(make: Callable[..., Made]) -> None:
    seq, clock, _ = make()
    seq.tick()
    assert [type(e) for e in sent(seq.tick())] == [evt.Prepare]
    assert seq.tick() == []  # within RESEND
    clock.t += 1.1
    assert [type(e) for e in sent(seq.tick())] == [evt.Prepare]
    seq.on_event(evt.Ready(seq.k, node="id_controller"))
    seq.on_event(evt.Ready(seq.k + 1, node="pd_controller"))  # another trial's: ignored
    seq.on_event(evt.Ready(seq.k, node="ilc_controller"))
    assert seq.ready == {"id_controller", "ilc_controller"}
    seq.on_event(evt.Ready(seq.k, node="pd_controller"))
    assert seq.tick() == [] and seq.state is State.PREPARING  # the mixer's links are not up
    seq.on_event(evt.Ready(seq.k, node="effort_mixer"))
    assert seq.tick(can_reset=False) == []  # the reset service is not up yet
    assert seq.state is State.PREPARING
    assert seq.tick(can_reset=True) == [act.CallReset()]
    assert seq.state is State.RESETTING


def test_preparing_times_out_and_fails_the_run(make: Callable[..., Made]) -> None:
    seq, clock, store = make()
    seq.tick()
    clock.t += seq.cfg.graph.ready_timeout + 1
    out = seq.tick()
    assert isinstance(out[0], act.Log) and out[0].level == "fatal" and "ready" in out[0].text
    assert [type(e) for e in sent(out)] == [evt.Abort, evt.Shutdown]
    assert out[-1] == act.Finish(1) and seq.state is State.DONE
    assert store.writes[-1]["finished"] is False and "ready" in store.writes[-1]["error"]


def test_a_refused_reset_prepares_again(make: Callable[..., Made]) -> None:
    seq, clock, _ = make()
    seq.tick()
    for node in FOLLOWERS:
        seq.on_event(evt.Ready(seq.k, node=node))
    seq.tick()
    out = seq.on_reset(False, "no reference")
    assert seq.state is State.PREPARING and isinstance(out[0], act.Log)
    assert not any(isinstance(a, act.ResendReference) for a in out)  # sent < 1 s ago
    seq.tick()
    clock.t += 1.5
    out = seq.on_reset(False, "no reference")
    assert act.ResendReference() in out and [type(e) for e in sent(out)] == [evt.Prepare]


def test_running_resends_start_until_the_plant_started(make: Callable[..., Made]) -> None:
    seq, clock, _ = make()
    clock.p = 9.0
    out = to_running(seq, clock)
    (start,) = sent(out)
    assert isinstance(start, evt.Start) and start.start_ns == seq.start_ns
    assert seq.state is State.RUNNING and seq.t_wall == 9.0
    clock.t += 1.1
    assert [type(e) for e in sent(seq.tick())] == [evt.Start]
    seq.on_event(evt.Started(seq.k))
    clock.t += 1.1
    assert seq.tick() == []


def test_the_trial_ends_with_truth_and_plant_done_in_either_order(
        make: Callable[..., Made]) -> None:
    for truth_first in (True, False):
        seq, clock, store = make()
        to_running(seq, clock)
        q = seq.exp.ref.q + 0.01
        q[-1] = np.nan  # a sample never run is not scored
        clock.p += 2.5
        done = evt.PlantDone(seq.k, status="done", stats={"on_time": 0.9})
        first = seq.on_truth(q) if truth_first else seq.on_event(done)
        assert first == [] and seq.state is State.RUNNING
        out = seq.on_event(done) if truth_first else seq.on_truth(q)
        assert seq.state is State.LEARNING
        (end,) = sent(out)
        assert isinstance(end, evt.End) and end.samples == seq.exp.n_samples - 1
        np.testing.assert_allclose(end.rmse, 0.01)
        k, _, status, fields = store.trials[-1]
        assert k == 0 and status == end.status and fields["on_time"] == 0.9
        assert fields["wall_s"] == 2.5 and fields["samples"] == seq.exp.n_samples - 1


def test_learning_takes_the_update_and_goes_on(make: Callable[..., Made]) -> None:
    seq, clock, store = make(iterations=1)
    to_running(seq, clock)
    seq.on_truth(seq.exp.ref.q.copy())
    seq.on_event(evt.PlantDone(seq.k, status="done"))
    clock.t += 3.1
    (resend,) = sent(seq.tick())
    assert isinstance(resend, evt.End) and resend.status == "learning" and resend.resend
    assert seq.on_update(np.zeros((3, 4))) == [] and seq.state is State.LEARNING  # bad shape
    update = np.full_like(seq.book.memory, 0.25)
    seq.on_update(update)
    assert seq.k == 1 and seq.state is State.IDLE
    np.testing.assert_array_equal(store.memories[1], update)
    np.testing.assert_array_equal(seq.book.memory, update)


def test_the_last_trial_closes_the_run(make: Callable[..., Made]) -> None:
    seq, clock, store = make(iterations=0)
    to_running(seq, clock)
    seq.on_truth(seq.exp.ref.q.copy())
    seq.on_event(evt.PlantDone(seq.k, status="done"))
    out = seq.on_update(np.zeros_like(seq.book.memory))
    assert [type(e) for e in sent(out)] == [evt.Shutdown] and seq.state is State.CLOSING
    assert store.writes == [{"finished": True, "incidents": []}] and 1 not in store.memories
    assert seq.tick() == []
    clock.t += 0.6
    assert seq.tick() == [act.Finish(0)] and seq.state is State.DONE


def test_a_bad_update_fails_the_run_only_while_one_is_awaited(
        make: Callable[..., Made]) -> None:
    seq, clock, _ = make()
    assert seq.on_bad_update("layout") == []
    to_running(seq, clock)
    seq.on_truth(seq.exp.ref.q.copy())
    seq.on_event(evt.PlantDone(seq.k, status="done"))
    assert seq.on_bad_update("layout")[-1] == act.Finish(1)


def test_an_abort_is_passed_on_and_the_trial_is_not_learned_from(
        make: Callable[..., Made]) -> None:
    seq, clock, store = make(iterations=2)
    to_running(seq, clock)
    seq.on_event(evt.Abort(seq.k, reason="manager's own"))  # no source: not a trip
    assert seq.abort_reason is None
    out = seq.on_event(evt.Abort(seq.k, reason="tracking error", source="pd_controller"))
    (fwd,) = sent(out)
    assert isinstance(fwd, evt.Abort) and fwd.reason == "pd_controller: tracking error"
    seq.on_event(evt.Fault(source="/ilc/effort/feedback", reason="watchdog"))  # one reason
    seq.on_truth(seq.exp.ref.q.copy())
    out = seq.on_event(evt.PlantDone(seq.k, status="aborted"))
    assert store.trials[-1][2] == "aborted"
    assert store.trials[-1][3]["abort_reason"] == "pd_controller: tracking error"
    assert seq.k == 1 and seq.state is State.IDLE  # no update awaited
    np.testing.assert_array_equal(store.memories[1], store.memories.get(0, seq.book.memory))


def test_a_fault_names_the_silence(make: Callable[..., Made]) -> None:
    seq, clock, _ = make()
    to_running(seq, clock)
    seq.on_event(evt.Fault(source="/ilc/effort/feedback", reason="watchdog", silent_ms=123.0))
    assert seq.abort_reason == "/ilc/effort/feedback: watchdog (silent 123.0 ms)"


def test_the_recorder_is_waited_for(make: Callable[..., Made]) -> None:
    seq, clock, _ = make(iterations=2, wait_recorder=True)
    seq.tick()
    seq.tick()
    for node in FOLLOWERS:
        seq.on_event(evt.Ready(seq.k, node=node))
    assert seq.tick() == [] and seq.state is State.PREPARING  # bag_recorder not ready yet
    seq.on_event(evt.Ready(seq.k, node="bag_recorder"))
    seq.tick()
    seq.on_reset(True, "")
    seq.on_truth(seq.exp.ref.q.copy())
    seq.on_event(evt.PlantDone(seq.k, status="done"))
    seq.on_update(np.zeros_like(seq.book.memory))
    assert seq.state is State.RECORDING
    seq.on_event(evt.Recorded(seq.k + 1))
    assert seq.state is State.RECORDING
    seq.on_event(evt.Recorded(seq.k))
    assert seq.state is State.IDLE and seq.k == 1
    seq.tick()  # trial 1 ... its recorder never answers
    for node in (*FOLLOWERS, "bag_recorder"):
        seq.on_event(evt.Ready(seq.k, node=node))
    seq.tick()
    seq.on_reset(True, "")
    seq.on_truth(seq.exp.ref.q.copy())
    seq.on_event(evt.PlantDone(seq.k, status="done"))
    seq.on_update(np.zeros_like(seq.book.memory))
    clock.t += 31
    assert seq.tick()[-1] == act.Finish(1)


def test_resume_continues_the_simulated_clock_and_the_memory(
        make: Callable[..., Made]) -> None:
    seq, _, _ = make(iterations=3)
    unbroken = [seq.next_sim_start()]
    seq.start_ns = unbroken[0]
    unbroken.append(seq.next_sim_start())
    seq.start_ns = unbroken[1]
    unbroken.append(seq.next_sim_start())
    seq2, _, _ = make(iterations=3)
    mem = {2: np.full_like(seq2.book.memory, 0.5), 0: np.zeros_like(seq2.book.memory)}
    done = [{"index": 0, "rmse": [0.01] * 4, "status": "learned"},
            {"index": 1, "rmse": [0.02] * 4, "status": "aborted"}]
    seq2.resume(2, done, mem.__getitem__)
    assert seq2.k == 2 and seq2.start_ns == unbroken[1]
    np.testing.assert_array_equal(seq2.book.memory, mem[2])
    assert seq2.book.monitor.best_trial == 0  # the aborted trial was not judged
    (phase,) = seq2.tick()
    assert (isinstance(phase, act.PublishPhase) and phase.start_ns == seq2.next_sim_start()) \
        or seq2.start_ns == phase.start_ns
    assert sent(seq2.tick())[0].trial == 2


def test_realtime_starts_ahead_of_the_wall_clock(make: Callable[..., Made]) -> None:
    seq, clock, _ = make("realtime")
    seq.tick()
    assert seq.start_ns == clock.wall + round(seq.cfg.graph.realtime_lead * NS)


def test_hardware_homes_the_arm_before_each_trial(make: Callable[..., Made]) -> None:
    seq, _, _ = make("hardware")
    assert seq.tick() == [] and seq.state is State.IDLE  # no sample from the arm yet
    q0 = seq.exp.ref.q[0] + 0.2
    seq.book.memory[0] = 0.3  # a learned start: not what homing holds
    seq.on_sample(1000 * NS, q0, np.zeros(4))
    (phase,) = seq.tick()
    assert isinstance(phase, act.PublishPhase)
    np.testing.assert_array_equal(phase.memory, 0.0)  # no static correction yet
    (prep,) = sent(seq.tick())
    assert isinstance(prep, evt.Prepare) and prep.homing and seq.hw.attempts == 1
    lead = round(seq.cfg.hardware.start_lead * NS)
    assert prep.start_ns == 1000 * NS + lead
    for node in FOLLOWERS:  # the recorder is not waited for while homing
        seq.on_event(evt.Ready(seq.k, node=node))
    (start,) = sent(seq.tick())
    assert isinstance(start, evt.Start) and seq.state is State.RUNNING
    hw = seq.cfg.hardware
    late = prep.start_ns + round((hw.home_time + hw.settle_window + 0.1) * NS)
    assert sent(seq.on_sample(late - NS, q0, np.zeros(4))) == []  # still moving
    assert seq.on_sample(late - NS, q0, np.zeros(4)) == []  # a repeated stamp
    (end,) = sent(seq.on_sample(late, q0, np.zeros(4)))  # never settled: failed
    assert isinstance(end, evt.End) and end.status == "homing" and end.settled is False
    assert seq.state is State.IDLE and not seq.hw.homed
    seq.tick()
    (again,) = sent(seq.tick())
    assert isinstance(again, evt.Prepare) and again.homing and seq.hw.attempts == 2


def test_hardware_announces_a_trial_again_when_its_followers_were_late(
        make: Callable[..., Made]) -> None:
    seq, _, _ = make("hardware")
    lead = round(seq.cfg.hardware.start_lead * NS)
    seq.on_sample(1000 * NS, seq.exp.ref.q[0], np.zeros(4))
    seq.hw.homed = True  # the arm rests at q_d(0): the trial itself is prepared
    (phase,) = [a for a in seq.tick() if isinstance(a, act.PublishPhase)]
    assert phase.start_ns == 1000 * NS + lead and seq.state is State.PREPARING
    # The controllers answer 'ready' only when the arm's clock is a tenth of the lead
    # from the start stamp: a start now would reach the mixer after the trial's first
    # samples (the arm held at rest while q_d moves on). Announced again, later.
    seq.on_sample(phase.start_ns - lead // 10, seq.exp.ref.q[0], np.zeros(4))
    for node in FOLLOWERS:
        seq.on_event(evt.Ready(seq.k, node=node))
    out = seq.tick()
    assert sent(out, evt.Start) == [] and seq.state is State.PREPARING
    (again,) = [a for a in out if isinstance(a, act.PublishPhase)]
    assert again.start_ns == phase.start_ns - lead // 10 + 2 * lead  # twice the lead
    assert any(isinstance(a, act.Log) and "announced again" in a.text for a in out)
    # ready in time for that one: it starts at its own stamp
    for node in FOLLOWERS:
        seq.on_event(evt.Ready(seq.k, node=node))
    (start,) = sent(seq.tick(), evt.Start)
    assert start.start_ns == again.start_ns and seq.state is State.RUNNING


def test_hardware_fails_when_the_followers_are_always_late(make: Callable[..., Made]) -> None:
    seq, _, _ = make("hardware")
    seq.on_sample(NS, seq.exp.ref.q[0], np.zeros(4))
    seq.hw.homed = True
    seq.tick()
    for _ in range(4):
        seq.on_sample(seq.start_ns + 1, seq.exp.ref.q[0], np.zeros(4))  # past the start
        for node in FOLLOWERS:
            seq.on_event(evt.Ready(seq.k, node=node))
        out = seq.tick()
        assert sent(out, evt.Start) == []
    assert out[-1] == act.Finish(1) and seq.state is State.DONE
    assert any(isinstance(a, act.Log) and "hardware.start_lead" in a.text for a in out)


def test_hardware_gives_up_after_three_homing_moves(make: Callable[..., Made]) -> None:
    seq, _, _ = make("hardware")
    seq.on_sample(NS, seq.exp.ref.q[0], np.zeros(4))
    seq.hw.attempts = 3
    assert seq.tick()[-1] == act.Finish(1)
