"""core.mixer: the per-stamp join, saturation, the hold law and the watchdog's use."""

from __future__ import annotations

import numpy as np
from ilc_ros.core.checks import FloatArray
from ilc_ros.core.control.mixer import Command, Fault, Mixer, Note

LIMIT = np.array([5.0, 5.0])
KP, KD = np.array([8.0, 4.0]), np.array([0.5, 0.25])


def _gravity(q: FloatArray) -> FloatArray:
    return np.asarray(np.array([1.0, -2.0]) * np.cos(q))


def _mixer(hold_off_trial: bool = False) -> Mixer:
    return Mixer(LIMIT, KP, KD, _gravity, timeout=0.1, hold_off_trial=hold_off_trial)


def _commands(actions: list) -> list[Command]:
    return [a for a in actions if isinstance(a, Command)]


def test_one_command_per_stamp_once_all_three_are_in() -> None:
    m = _mixer()
    m.prepare(1000)
    a, b, c = np.array([0.1, 0.2]), np.array([1.0, -1.0]), np.array([0.5, 0.5])
    assert m.contribution(0, 1000, a, 0.0) == []
    assert m.contribution(2, 1000, c, 0.0) == []
    out = _commands(m.contribution(1, 1000, b, 0.0))
    assert len(out) == 1 and out[0].ns == 1000
    np.testing.assert_array_equal(out[0].tau, c + a + b)  # eq. 3: ilc + id + pd
    assert m.contribution(1, 1000, b, 0.0) == []  # a late repeat: answered already
    assert m.last_ns == 1000 and 1000 not in m.buf


def test_contributions_are_joined_by_stamp_in_any_order() -> None:
    m = _mixer()
    m.prepare(0)
    z = np.zeros(2)
    m.contribution(0, 20, z + 1, 0.0)  # the feedforward answers one sample ahead
    m.contribution(2, 20, z + 1, 0.0)
    m.contribution(0, 10, z, 0.0)
    m.contribution(2, 10, z, 0.0)
    assert _commands(m.contribution(1, 10, z, 0.0))[0].ns == 10
    assert _commands(m.contribution(1, 20, z, 0.0))[0].tau.tolist() == [2.0, 2.0]


def test_saturation_clips_to_the_effort_limit() -> None:
    m = _mixer()
    m.prepare(0)
    for k in range(2):
        m.contribution(k, 0, np.array([4.0, -4.0]), 0.0)
    tau = _commands(m.contribution(2, 0, np.array([4.0, -4.0]), 0.0))[0].tau
    np.testing.assert_array_equal(tau, [5.0, -5.0])


def test_a_non_finite_sum_is_never_a_command() -> None:
    m = _mixer()
    m.prepare(0)
    m.sample(0, np.array([0.2, 0.3]), np.zeros(2), 0.0)
    m.contribution(0, 0, np.array([np.nan, 0.0]), 0.0)
    m.contribution(1, 0, np.zeros(2), 0.0)
    out = m.contribution(2, 0, np.zeros(2), 0.0)
    assert any(isinstance(a, Note) and a.level == "error" for a in out)
    tau = _commands(out)[0].tau
    assert np.all(np.isfinite(tau))
    np.testing.assert_allclose(tau, _gravity(np.array([0.2, 0.3])))  # the hold, at rest


def test_the_hold_law() -> None:
    """tau = gravity(q) + Kp (q_hold - q) - Kd v, q_hold where the hold began."""
    m = _mixer()
    m.prepare(0)
    m.start((0, 100))
    q0, q1, v1 = np.array([0.2, -0.1]), np.array([0.25, -0.2]), np.array([1.0, -2.0])
    m.sample(0, q0, np.zeros(2), 0.0)
    out = m.abort("trial 0 aborted: test")
    assert m.holding is not None
    np.testing.assert_allclose(_commands(out)[0].tau, _gravity(q0))
    tau = _commands(m.sample(10, q1, v1, 0.001))[0].tau
    np.testing.assert_allclose(tau, np.clip(_gravity(q1) + KP * (q0 - q1) - KD * v1,
                                            -LIMIT, LIMIT))
    assert m.abort("again") == []  # held already
    # contributions are no longer joined while held
    assert _commands(m.contribution(0, 20, np.zeros(2), 0.002)) == []


def test_after_a_settled_homing_the_hold_keeps_the_last_command() -> None:
    m = _mixer(hold_off_trial=True)
    m.prepare(0)
    m.start((0, 11))
    q = np.array([0.1, 0.1])
    m.sample(0, q, np.zeros(2), 0.0)
    for k in range(3):
        out = m.contribution(k, 0, np.array([0.4, 0.6]), 0.0)
    last = _commands(out)[0].tau
    m.homed()
    tau = _commands(m.sample(20, q, np.zeros(2), 0.01))[0].tau  # after the phase: held
    np.testing.assert_allclose(tau, last)  # bias = tau_last - gravity(q_hold)
    m.prepare(100)
    m.start((100, 200))  # heard before the trial's window: the arm is still held so
    np.testing.assert_allclose(_commands(m.sample(90, q, np.zeros(2), 0.02))[0].tau, last)
    m.sample(100, q, np.zeros(2), 0.03)  # the trial runs: no bias any more
    assert not m.keep_last


def test_a_hold_after_a_phase_begins_where_the_phase_left_the_arm() -> None:
    """'start' before the window: the arm is held where it is; once the phase is over the
    hold begins where the phase left it, not where the arm was before it."""
    m = _mixer(hold_off_trial=True)
    m.prepare(100)
    m.start((100, 200))
    before, after = np.array([0.3, -0.6]), np.array([0.0, 0.0])
    np.testing.assert_allclose(_commands(m.sample(90, before, np.zeros(2), 0.0))[0].tau,
                               _gravity(before))
    for ns in (100, 150):  # the phase moves the arm
        m.sample(ns, after, np.zeros(2), 0.0)
        for k in range(3):
            m.contribution(k, ns, np.zeros(2), 0.0)
    tau = _commands(m.sample(200, after, np.zeros(2), 0.01))[0].tau  # after the phase
    np.testing.assert_allclose(tau, _gravity(after))  # held at rest there, not pulled back


def test_between_trials_a_real_arm_is_held_a_simulated_one_is_not() -> None:
    q = np.array([0.3, 0.0])
    hw, sim = _mixer(hold_off_trial=True), _mixer()
    for m in (hw, sim):
        m.prepare(1000)
    assert _commands(hw.sample(500, q, np.zeros(2), 0.0))[0].tau.tolist() == \
        _gravity(q).tolist()
    assert sim.sample(500, q, np.zeros(2), 0.0) == []


def test_a_silent_contributor_is_a_fault_and_the_arm_is_held() -> None:
    m = _mixer()
    m.prepare(0)
    m.start((0, 1000))
    z = np.zeros(2)
    m.contribution(0, 10, z, 0.0)  # ID and ILC answer ahead, PD never does
    m.contribution(2, 10, z, 0.0)
    assert m.sample(10, z, z, 0.0) == []
    out: list = []
    for i in range(14):  # checked every 10 ms (the node's timer: 2 ms)
        now = 0.01 * i
        m.contribution(0, 20 + 10 * i, z, now)  # others still answer: samples flow
        found = m.check(now)
        assert found == [] or now > 0.1  # not before the timeout
        out += found
    faults = [a for a in out if isinstance(a, Fault)]
    assert [f.source for f in faults] == [1] and faults[0].silent > 0.1
    assert m.holding is not None and "feedback silent" in m.holding
    assert len(_commands(out)) == 1  # the hold's first command, for the latest sample
    assert m.check(0.14) == []  # reported once
    back = m.contribution(1, 30, z, 0.15)
    assert any(isinstance(a, Note) and "back" in a.text for a in back)
    assert m.holding is not None  # held for the rest of the trial


def test_a_new_phase_keeps_its_early_contributions_and_ends_the_hold() -> None:
    m = _mixer()
    m.prepare(0)
    m.sample(0, np.zeros(2), np.zeros(2), 0.0)
    m.abort("x")
    m.contribution(0, 5000, np.ones(2), 0.0)  # the next phase's, before its prepare
    m.prepare(5000)
    assert m.holding is None and m.last_ns == -1 and list(m.buf) == []  # dropped: held
    m.contribution(0, 5000, np.ones(2), 0.0)
    m.prepare(5000)  # a repeated prepare changes nothing
    assert list(m.buf) == [5000]
