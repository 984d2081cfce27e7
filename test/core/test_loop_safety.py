"""Hardware safety rules: the loop's timing (LoopMonitor), the brake and the engage ramp
(Mixer with a Guard), the latency budget (design), and the run's first cause (cli)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from ilc_ros.core.checks import FloatArray
from ilc_ros.core.config.schema import load_config
from ilc_ros.core.control.mixer import Command, Guard, Mixer, Trip
from ilc_ros.core.control.safety import LoopMonitor
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.laws.design import latency_budget, loop_matrices
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.runner.cli import first_cause

ROOT = Path(__file__).resolve().parents[2]
MS = 1_000_000  # ns
LIMIT = np.array([5.0, 5.0])
KP, KD = np.array([8.0, 4.0]), np.array([0.5, 0.25])
BKP, BKD = np.array([0.5, 0.25]), np.array([0.1, 0.05])


def _gravity(q: FloatArray) -> FloatArray:
    return np.asarray(np.array([1.0, -2.0]) * np.cos(q))


def _feed(mon: LoopMonitor, latency: float, n: int, t0: float = 100.0, offset: float = 0.0,
          period: float = 0.005) -> list[tuple[str, str] | None]:
    """``n`` samples ``period`` apart, each answered ``latency`` [s] after it was stamped;
    the arm's clock is ``offset`` [s] behind this host's."""
    out = []
    for i in range(n):
        t = t0 + i * period
        ns = round((t - offset) * 1e9)
        out += [mon.state(ns, t + 1e-4), mon.command(ns, t + 1e-4 + latency)]
    return out


def test_the_arms_clock_offset_does_not_change_a_verdict() -> None:
    for offset in (0.0, 3.7, -1234.5):
        mon = LoopMonitor(bound=0.01, stall=0.1, window=8)
        assert not any(_feed(mon, 0.002, 40, offset=offset))
        assert any(v and v[0] == "slow" for v in _feed(mon, 0.02, 40, t0=101, offset=offset))


def test_a_sustained_latency_is_slow_and_a_short_burst_is_not() -> None:
    mon = LoopMonitor(bound=0.01, stall=0.1, window=20)
    _feed(mon, 0.001, 20)
    # 9 of 20 samples late (under half the window): the median stays low
    assert not any(_feed(mon, 0.03, 9, t0=100.1))
    assert not any(_feed(mon, 0.001, 11, t0=100.145))
    verdicts = _feed(mon, 0.03, 11, t0=100.2)
    assert verdicts[-1] is not None and verdicts[-1][0] == "slow"
    assert "above the 10.00 ms" in verdicts[-1][1]


def test_a_gap_or_a_late_sample_is_a_stall_and_restarts_the_median() -> None:
    mon = LoopMonitor(bound=0.01, stall=0.1, window=8)
    _feed(mon, 0.001, 10)
    t = 100.0 + 10 * 0.005 + 0.3  # the graph froze for 300 ms: a gap in the stamps
    v = mon.state(round(t * 1e9), t + 1e-4)
    assert v is not None and v[0] == "stall" and "no sample of the arm for 3" in v[1]
    assert mon.count == 0
    # a stale sample (delivered 150 ms late) is a stall too
    v = mon.state(round((t + 0.005) * 1e9), t + 0.155)
    assert v is not None and v[0] == "stall" and "late by 15" in v[1]
    with pytest.raises(IlcConfigError, match=r"safety\.max_latency"):
        LoopMonitor(bound=0.0, stall=0.1)


def _guarded(engage: float = 0.1, ramp: float = 0.1) -> Mixer:
    guard = Guard(LoopMonitor(0.01, 0.1, 4), np.array([-1.0, -1.0]), np.array([1.0, 1.0]),
                  BKP, BKD, ramp, engage, ["a", "b"])
    return Mixer(LIMIT, KP, KD, _gravity, timeout=0.05, hold_off_trial=True, guard=guard)


def _sample(m: Mixer, i: int, q: FloatArray, v: FloatArray | None = None,
            late: float = 0.0) -> list:
    t = 50.0 + 0.005 * i
    return m.sample(i * 5 * MS + 50_000 * MS, q, np.zeros(2) if v is None else v, t, t + late)


def test_no_command_before_the_managers_first_phase_then_a_ramp_in() -> None:
    m = _guarded(engage=0.1)
    q, v = np.array([0.2, -0.3]), np.array([0.1, -0.2])
    assert [a for a in _sample(m, 0, q, v) if isinstance(a, Command)] == []
    m.prepare(10**18)  # the manager runs: the idle hold may engage
    first = [a for a in _sample(m, 1, q, v) if isinstance(a, Command)]
    # gravity at the pose in full at once (a held arm would drop), the rest ramped in
    np.testing.assert_allclose(first[0].tau, _gravity(q))
    taus = [c.tau for i in range(2, 30) for c in _sample(m, i, q, v) if isinstance(c, Command)]
    w = 0.005 / 0.1  # the second command, a period into the ramp
    np.testing.assert_allclose(taus[0], _gravity(q) - w * KD * v)
    np.testing.assert_allclose(taus[-1], _gravity(q) - KD * v)  # the hold, in full


def test_a_graph_that_answers_too_few_samples_is_slow() -> None:
    mon = LoopMonitor(bound=0.01, stall=0.1, window=8)
    period, t = 0.005, 100.0
    for i in range(10):  # a healthy loop: every sample answered 1 ms after it
        ns = round((t + i * period) * 1e9)
        mon.state(ns, t + i * period)
        mon.command(ns, t + i * period + 0.001)
        assert mon.unanswered(ns + round(period * 1e9), ns) is None
        assert mon.unanswered(ns + round(2 * period * 1e9), ns) is None  # one in flight
    verdicts = []
    for i in range(10, 40):  # one sample in three answered: the command in force ages
        ns = round((t + i * period) * 1e9)
        mon.state(ns, t + i * period)
        verdicts.append(mon.unanswered(ns, ns - round(3 * period * 1e9)))
    assert any(v is not None and v[0] == "slow" for v in verdicts), verdicts
    v = mon.unanswered(round(101 * 1e9), round(100.85 * 1e9))
    assert v is not None and v[0] == "stall" and "no command for 14" in v[1]


def test_an_arm_found_at_its_limit_is_never_commanded() -> None:
    m = _guarded()
    m.prepare(10**18)
    out = _sample(m, 0, np.array([0.0, -1.02]))
    trips = [a for a in out if isinstance(a, Trip)]
    assert len(trips) == 1 and trips[0].brake and "b at -1.020 rad" in trips[0].cause
    assert "rests at its stop" in trips[0].cause
    assert not any(isinstance(a, Command) for a in out + _sample(m, 1, np.array([0.0, -1.0])))
    assert m.final() is None


def test_a_slow_loop_brakes_the_arm_from_its_last_command_to_the_brake() -> None:
    m = _guarded(engage=0.0, ramp=0.1)
    m.prepare(10**18)
    q = np.array([0.3, 0.4])
    for i in range(6):
        _sample(m, i, q)
    held = m.last_tau.copy()
    out = []
    for i in range(6, 12):  # answered 30 ms late: the median of 4 goes over 10 ms
        out += _sample(m, i, q, late=0.03)
    trip = [a for a in out if isinstance(a, Trip)]
    assert len(trip) == 1 and trip[0].brake and trip[0].reason.startswith("brake: ")
    assert m.braking is not None
    q2, v2 = q + 0.05, np.array([0.2, -0.1])
    brake = _gravity(q2) + m.static_bias + BKP * (m.brake_q - q2) - BKD * v2
    taus = [c.tau for i in range(12, 60) for c in _sample(m, i, q2, v2)
            if isinstance(c, Command)]
    w = min(1.0, (50.0 + 0.005 * 12 - m.brake_at) / 0.1)
    np.testing.assert_allclose(taus[0], (1 - w) * m.brake_from + w * brake, rtol=1e-12)
    np.testing.assert_allclose(taus[-1], brake, rtol=1e-12)  # ramped in fully by 0.1 s
    assert not np.allclose(held, brake)
    # the last command left to the arm: the brake's static part (no velocity term)
    np.testing.assert_allclose(m.final(), brake + BKD * v2)
    assert m.abort("late") == []  # a braked arm stays braked


def test_a_stall_in_a_trial_aborts_it_once_and_holds_the_arm() -> None:
    m = _guarded(engage=0.0)
    m.prepare(50_000 * MS)
    m.start((50_000 * MS, 60_000 * MS))
    q = np.array([0.1, 0.1])
    for i in range(4):
        _sample(m, i, q)
    out = _sample(m, 4, q, late=0.2)
    trip = [a for a in out if isinstance(a, Trip)]
    assert len(trip) == 1 and not trip[0].brake and trip[0].reason.startswith("stall: ")
    assert m.holding is not None and m.braking is None


def test_the_latency_budget_is_the_edge_of_stability() -> None:
    cfg = load_config(ROOT / "config" / "hardware.yaml")
    exp = Experiment(cfg, duration=2.0)
    b = latency_budget(cfg, exp.model, exp.ref)
    period = 1.0 / cfg.trial.rate
    known = cfg.design.delay + period
    assert b.bound == pytest.approx(0.8 * (b.tolerance.min() - known))
    assert 0 < b.brake_scale < 1 and "the brake" in b.lines[0]
    np.testing.assert_allclose(b.brake_kp, np.asarray(cfg.safety.hold_kp) * b.brake_scale**2)
    # the bisection's edge: a pure inertia with the least friction, the hold's gains
    j, fric = 0.004, 0.1

    def rho(delay: float, kp: float, kd: float) -> float:
        a = loop_matrices(j, fric, 0.0, kp, kd, period, delay, "measured", 0.0)[0]
        return float(np.max(np.abs(np.linalg.eigvals(a))))

    assert rho(0.0, 8.0, 0.1) < 1.0 and rho(0.1, 8.0, 0.1) > 1.0
    # the brake's gains are stable with safety.brake_delay where the hold's are not
    d = cfg.safety.brake_delay
    assert rho(d, 8.0 * b.brake_scale**2, 0.1 * b.brake_scale) < 1.0 < rho(d, 8.0, 0.1)


def test_the_first_cause_is_named(tmp_path: Path) -> None:
    def summary(**doc: object) -> Path:
        (tmp_path / "summary.json").write_text(json.dumps(doc))
        return tmp_path

    assert first_cause(summary(trials=[{"index": 0, "status": "learning"}])) is None
    out = summary(trials=[{"index": 0, "status": "learning"},
                          {"index": 1, "status": "aborted", "abort_reason": "pd: envelope"}])
    assert first_cause(out) == "trial 1 aborted: pd: envelope"
    out = summary(trials=[], incidents=["trial 0 aborted by x"], error="the arm was braked")
    assert first_cause(out) == "the arm was braked"
    assert first_cause(summary(trials=[], incidents=["trial 2 aborted by y"])) == \
        "trial 2 aborted by y"


def test_a_second_stall_or_a_lasting_one_is_a_slow_loop() -> None:
    mon = LoopMonitor(bound=0.01, stall=0.1, window=8)
    _feed(mon, 0.001, 10)  # stamps up to 100.045 s
    # a 300 ms freeze: the queued samples arrive at once at 100.35 s, the stale ones first
    kinds = []
    for k in range(10, 62):
        stamp = 100.0 + 0.005 * k
        v = mon.state(round(stamp * 1e9), max(stamp, 100.35) + 1e-4)
        kinds.append(None if v is None else v[0])
    assert kinds[0] == "stall" and "slow" not in kinds and kinds[-1] is None  # one episode
    assert _feed(mon, 0.001, 60, t0=100.31) == [None] * 120  # the loop recovered
    stamp = 100.0 + 0.005 * 122
    v = mon.state(round(stamp * 1e9), stamp + 0.2)  # another within 2 s: slow
    assert v is not None and v[0] == "slow" and "again within 2 s" in v[1]
    mon = LoopMonitor(bound=0.01, stall=0.1, window=8)
    _feed(mon, 0.001, 10)
    verdicts = [mon.state(round((100.05 + 0.005 * i) * 1e9), 100.05 + 0.005 * i + 0.4)
                for i in range(120)]  # every sample 400 ms late, for 0.6 s
    assert verdicts[0] is not None and verdicts[0][0] == "stall"
    assert any(v is not None and v[0] == "slow" and "stalling for" in v[1] for v in verdicts)


def test_a_gap_and_the_backlog_it_leaves_unanswered_are_one_stall() -> None:
    """The arm's stream stops for 420 ms, then catches up in a burst: its next sample is a
    gap, and the samples that arrive before the graph answers it leave the command in
    force 420 ms old. One stall (the trial is aborted), not two (the arm braked)."""
    mon = LoopMonitor(bound=0.01, stall=0.1, window=8)
    _feed(mon, 0.001, 10)  # stamps up to 100.045 s, answered
    answered = round(100.045 * 1e9)
    kinds = []
    for k in range(94, 100):  # the burst: stamps 100.47.. arrive at once, at 100.5 s
        ns = round((100.0 + 0.005 * k) * 1e9)
        kinds += [mon.state(ns, 100.5), mon.unanswered(ns, answered)]
    assert kinds[0] is not None and kinds[0][0] == "stall" and "no sample" in kinds[0][1]
    assert all(v is None or v[0] == "stall" for v in kinds), kinds
    assert any(v is not None and "no command for" in v[1] for v in kinds)


def test_the_brake_keeps_the_command_that_held_the_arm_at_rest() -> None:
    """An arm heavier than its model sags under the hold until the hold's spring carries
    the difference; at rest, that command is what holds it. The brake and the final command
    keep it (on gravity alone, a soft brake would let the arm sag again, further)."""
    m = _guarded(engage=0.0, ramp=0.1)
    m.prepare(10**18)
    q0, q1 = np.array([0.3, 0.4]), np.array([0.25, 0.32])
    _sample(m, 0, q0)  # the hold begins here; the arm sags to q1 and rests there
    held = []
    for i in range(1, 80):
        held += [c.tau for c in _sample(m, i, q1) if isinstance(c, Command)]
    np.testing.assert_allclose(held[-1], _gravity(q1) + KP * (q0 - q1))
    np.testing.assert_allclose(m.static_bias, KP * (q0 - q1), rtol=1e-12)
    out = []
    for i in range(80, 86):
        out += _sample(m, i, q1, late=0.03)  # the loop goes slow: the brake
    assert any(isinstance(a, Trip) and a.brake for a in out)
    taus = [c.tau for i in range(86, 120) for c in _sample(m, i, q1) if isinstance(c, Command)]
    np.testing.assert_allclose(taus[-1], held[-1], rtol=1e-12)
    np.testing.assert_allclose(m.final(), held[-1], rtol=1e-12)


def test_between_phases_only_a_latency_past_the_loops_whole_tolerance_brakes() -> None:
    # 11 ms: 1.1 times the 10 ms budget, under the 12.5 ms tolerance it is 0.8 of
    m = _guarded(engage=0.0)
    m.prepare(10**18)  # the manager runs, no phase moves the arm: held at rest
    q = np.array([0.3, 0.4])
    for i in range(6):  # on time: the arm's clock offset is learned from these
        _sample(m, i, q)
    out = [a for i in range(6, 46) for a in _sample(m, i, q, late=0.011)]
    assert not [a for a in out if isinstance(a, Trip)] and m.braking is None
    # past the whole tolerance, it brakes there too
    out = [a for i in range(46, 66) for a in _sample(m, i, q, late=0.013)]
    assert [a for a in out if isinstance(a, Trip) and a.brake] and m.braking is not None
