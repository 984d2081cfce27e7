"""The mixer's watchdog rule (core/safety.Watchdog); the envelope is in test_experiment."""

from __future__ import annotations

import pytest
from ilc_ros.core.control.safety import Watchdog
from ilc_ros.core.errors import IlcConfigError

T = 0.015  # timeout [s]


def _flowing(dog: Watchdog, t0: float, t1: float, silent: int | None) -> float:
    """Samples every 1 ms from t0 to t1 [s], checked as they come; ``silent`` never answers."""
    t = t0
    while t < t1:
        dog.arrived(t, [False] * dog.n)
        for k in range(dog.n):
            if k != silent:
                dog.answer(k, t + 2e-4)
        dog.check(t + 3e-4)
        t += 1e-3
    return t


def test_answering_contributors_are_never_silent() -> None:
    dog = Watchdog(3, T)
    _flowing(dog, 0.0, 1.0, None)
    assert dog.stale == [False] * 3


def test_a_dead_contributor_is_found_within_the_timeout_and_a_period() -> None:
    dog = Watchdog(3, T)
    t = _flowing(dog, 0.0, 0.5, None)
    dog.arrived(t, [False] * 3)  # contributor 1 dies: this sample is its first unanswered
    found = []
    while not found:
        t += 1e-3
        dog.arrived(t, [False] * 3)
        dog.answer(0, t + 2e-4)
        dog.answer(2, t + 2e-4)
        found = dog.check(t + 3e-4)
    k, silent = found[0]
    assert k == 1 and T < silent <= T + 2e-3
    assert dog.check(t + 0.1) == []  # reported once
    assert dog.answer(1, t + 0.2) is True  # and back


def test_quiet_between_trials_marks_nobody() -> None:
    dog = Watchdog(3, T)
    _flowing(dog, 0.0, 0.2, None)
    assert dog.check(5.0) == []  # no sample waits: nobody is silent


def test_a_stall_of_the_watcher_restarts_every_wait() -> None:
    # The watcher itself stalled 85 ms with a sample waiting for contributor 1 (whose
    # answer is queued behind): an answer of contributor 0 taken first is no evidence.
    dog = Watchdog(3, T)
    _flowing(dog, 0.0, 0.2, None)
    dog.arrived(0.2, [True, False, True])
    dog.check(0.2001)
    dog.answer(0, 0.2851)  # after the stall, the other answers come first
    assert dog.check(0.2852) == []
    dog.answer(1, 0.2853)
    assert dog.stale == [False] * 3


def test_after_a_stall_of_the_watcher_a_dead_one_is_still_found_and_its_wait_told() -> None:
    dog = Watchdog(3, T)
    dog.check(0.1)
    dog.arrived(0.1, [True, False, True])
    dog.answer(0, 0.15)
    assert dog.check(0.2) == []  # stalled 100 ms: the wait starts again
    t, found = 0.2, []
    while not found:
        t += 1e-3
        dog.answer(0, t)
        found = dog.check(t)
    assert found[0][0] == 1
    assert T < t - 0.2 <= T + 2e-3  # found one timeout after the restart
    assert found[0][1] == pytest.approx(t - 0.1)  # and told since the sample arrived


def test_without_the_stall_rule_the_same_wait_would_be_a_fault() -> None:
    # The same 85 ms wait, seen by a watcher that kept checking: a fault.
    dog = Watchdog(3, T)
    dog.arrived(0.2, [True, False, True])
    t = 0.2
    while t < 0.285:
        t += 2e-3
        dog.check(t)
    dog.answer(0, t)
    assert [k for k, _ in dog.check(t + 1e-4)] == [1]


@pytest.mark.parametrize(("n", "timeout"), [(0, T), (3, 0.0), (3, float("nan"))])
def test_bad_watchdog_settings_are_named(n: int, timeout: float) -> None:
    with pytest.raises(IlcConfigError):
        Watchdog(n, timeout)
