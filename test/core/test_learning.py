"""ILC update laws and the learning monitor."""

from __future__ import annotations

import numpy as np
import pytest
from ilc_ros.core.errors import IlcConfigError, IlcShapeError, IlcValueError
from ilc_ros.core.filters import QFilter
from ilc_ros.core.laws.learning import (
    LearningLaw,
    LearningMonitor,
    MemoryBook,
    PaperLaw,
    RobustLaw,
)

N, NJ = 2000, 4


@pytest.fixture
def memory(rng: np.random.Generator) -> np.ndarray:
    return rng.normal(0.0, 0.5, (N, NJ))


@pytest.fixture
def feedback(rng: np.random.Generator) -> np.ndarray:
    return rng.normal(0.0, 0.1, (N, NJ))


def robust(gamma: float = 1.0, limit: np.ndarray | None = None) -> RobustLaw:
    return RobustLaw(gamma, QFilter(2.5, 1000.0, 2), limit)


def test_paper_law_with_zero_feedback_is_a_no_op(memory: np.ndarray) -> None:
    out = PaperLaw(0.3).update(memory, np.zeros_like(memory))
    np.testing.assert_array_equal(out, memory)
    assert out is not memory


def test_robust_law_on_constant_memory_with_zero_feedback(rng: np.random.Generator) -> None:
    const = np.tile(rng.normal(0.0, 1.0, NJ), (N, 1))
    out = robust().update(const, np.zeros_like(const))
    np.testing.assert_allclose(out, const, rtol=1e-12, atol=0)


def test_paper_law_is_eq8(memory: np.ndarray, feedback: np.ndarray) -> None:
    np.testing.assert_array_equal(PaperLaw(0.3).update(memory, feedback),
                                  memory + 0.3 * feedback)


def test_robust_law_is_filtered_eq8(memory: np.ndarray, feedback: np.ndarray) -> None:
    law = robust(0.7)
    np.testing.assert_array_equal(law.update(memory, feedback),
                                  law.qfilter(memory + 0.7 * feedback))
    # The filter removes the high-frequency part the paper law would keep adding up.
    assert np.std(law.update(np.zeros_like(feedback), feedback)) < 0.25 * np.std(0.7 * feedback)


def test_laws_do_not_modify_their_inputs(memory: np.ndarray, feedback: np.ndarray) -> None:
    m0, f0 = memory.copy(), feedback.copy()
    for law in (PaperLaw(0.3), robust()):
        law.update(memory, feedback)
    np.testing.assert_array_equal(memory, m0)
    np.testing.assert_array_equal(feedback, f0)


@pytest.mark.parametrize("make", [lambda lim: PaperLaw(1.0, lim), lambda lim: robust(1.0, lim)])
def test_feedforward_limit_clips(make: object, memory: np.ndarray, feedback: np.ndarray) -> None:
    limit = np.array([0.1, 0.2, 0.3, 4.1])
    law: LearningLaw = make(limit)  # type: ignore[operator]
    unclipped: LearningLaw = make(None)  # type: ignore[operator]
    out, raw = law.update(memory * 10, feedback), unclipped.update(memory * 10, feedback)
    assert np.all(np.abs(out) <= limit)
    assert np.any(np.abs(raw) > limit)  # the limit was active
    np.testing.assert_array_equal(out, np.clip(raw, -limit, limit))


def test_feedforward_limit_of_wrong_length_raises(memory: np.ndarray) -> None:
    with pytest.raises(IlcShapeError, match="feedforward_limit"):
        PaperLaw(1.0, np.ones(3)).update(memory, memory)


@pytest.mark.parametrize(("a", "b"), [
    ((N, NJ), (N, NJ - 1)),
    ((N, NJ), (N - 1, NJ)),
    ((N,), (N,)),
    ((N, NJ, 1), (N, NJ, 1)),
])
def test_shape_mismatch_raises(a: tuple[int, ...], b: tuple[int, ...]) -> None:
    for law in (PaperLaw(0.3), robust()):
        with pytest.raises(IlcShapeError):
            law.update(np.zeros(a), np.zeros(b))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("which", ["tau_ilc", "tau_fb"])
def test_non_finite_raises(memory: np.ndarray, feedback: np.ndarray, bad: float,
                           which: str) -> None:
    arrays = {"tau_ilc": memory.copy(), "tau_fb": feedback.copy()}
    arrays[which][123, 2] = bad
    for law in (PaperLaw(0.3), robust()):
        with pytest.raises(IlcValueError, match=which):
            law.update(arrays["tau_ilc"], arrays["tau_fb"])


@pytest.mark.parametrize("gamma", [0.0, -0.3, np.nan, np.inf])
def test_bad_gamma_raises(gamma: float) -> None:
    with pytest.raises(IlcConfigError) as info:
        PaperLaw(gamma)
    assert info.value.key == "learning.gamma"


# -- monitor -----------------------------------------------------------------------------------
GROWING = [np.array([1.0, 1.0]), np.array([0.5, 0.5]), np.array([0.6, 0.5]),
           np.array([0.4, 0.4])]


def run_monitor(action: str, history: list[np.ndarray]) -> tuple[LearningMonitor, list]:
    mon = LearningMonitor(action, tolerance=0.1)
    return mon, [mon.observe(k, r) for k, r in enumerate(history)]


def test_monitor_learning_while_rmse_falls() -> None:
    mon, dec = run_monitor("stop", [np.array([1.0, 2.0]) * 0.5**k for k in range(5)])
    assert [d.status for d in dec] == ["learning"] * 5
    assert all(d.learn and not d.use_best for d in dec)
    assert mon.best_trial == 4


def test_monitor_growth_within_tolerance_is_learning() -> None:
    _, dec = run_monitor("stop", [np.array([1.0]), np.array([0.5]), np.array([0.549])])
    assert [d.status for d in dec] == ["learning"] * 3


def test_monitor_none_reports_diverging_and_keeps_learning() -> None:
    mon, dec = run_monitor("none", GROWING)
    assert [d.status for d in dec] == ["learning", "learning", "diverging", "learning"]
    assert all(d.learn for d in dec)
    assert not mon.frozen


def test_monitor_stop_freezes_learning() -> None:
    mon, dec = run_monitor("stop", GROWING)
    assert [d.status for d in dec] == ["learning", "learning", "stopped", "stopped"]
    assert [d.learn for d in dec] == [True, True, False, False]
    assert not any(d.use_best for d in dec)
    assert mon.frozen and mon.best_trial == 1


def test_monitor_rollback_returns_to_best_then_stays_stopped() -> None:
    mon, dec = run_monitor("rollback", GROWING)
    assert [d.status for d in dec] == ["learning", "learning", "rolled_back", "stopped"]
    assert [d.use_best for d in dec] == [False, False, True, False]
    assert [d.learn for d in dec] == [True, True, False, False]
    assert mon.best_trial == 1
    assert len(mon.history) == 4


def test_monitor_rollback_with_patience_resumes_learning_after_one_bad_trial() -> None:
    mon = LearningMonitor("rollback", tolerance=0.1, patience=2)
    dec = [mon.observe(k, r) for k, r in enumerate(GROWING)]
    assert [d.status for d in dec] == ["learning", "learning", "rolled_back", "learning"]
    assert [d.learn for d in dec] == [True, True, False, True]
    assert not mon.frozen and mon.best_trial == 3


def test_monitor_patience_counts_consecutive_trips_only() -> None:
    bad = np.array([0.9, 0.9])
    mon = LearningMonitor("stop", tolerance=0.1, patience=2)
    hist = [np.array([1.0, 1.0]), np.array([0.5, 0.5]), bad, np.array([0.5, 0.5]), bad, bad,
            np.array([0.1, 0.1])]
    dec = [mon.observe(k, r) for k, r in enumerate(hist)]
    assert [d.status for d in dec] == ["learning", "learning", "skipped", "learning",
                                       "skipped", "stopped", "stopped"]
    assert mon.frozen


def test_monitor_growth_on_one_joint_is_enough() -> None:
    _, dec = run_monitor("stop", [np.array([1.0, 1.0, 1.0]), np.array([0.1, 2.0, 0.1])])
    assert dec[1].status == "stopped"


@pytest.mark.parametrize(("kwargs", "key"), [
    ({"action": "panic"}, "learning.monitor"),
    ({"tolerance": -0.1}, "learning.monitor_tolerance"),
    ({"tolerance": float("nan")}, "learning.monitor_tolerance"),
    ({"patience": 0}, "learning.monitor_patience"),
    ({"patience": 1.5}, "learning.monitor_patience"),
])
def test_monitor_bad_parameters(kwargs: dict[str, object], key: str) -> None:
    with pytest.raises(IlcConfigError) as info:
        LearningMonitor(**kwargs)  # type: ignore[arg-type]
    assert info.value.key == key


# -- MemoryBook: which memory each trial plays ------------------------------------------------
def _book(action: str = "rollback") -> MemoryBook:
    return MemoryBook(LearningMonitor(action, tolerance=0.1), np.zeros((3, 2)))


def test_book_plays_the_update_while_learning() -> None:
    book = _book()
    assert book.judge(0, np.ones(2)).learn
    assert book.advance(np.full((3, 2), 1.0)) is book.memory
    np.testing.assert_array_equal(book.memory, 1.0)


def test_book_replays_the_memory_of_an_aborted_trial_and_judges_nothing() -> None:
    book = _book()
    book.judge(0, np.ones(2))
    book.advance(np.full((3, 2), 1.0))
    before = book.memory
    d = book.judge(1, np.full(2, 50.0), aborted=True)  # an RMSE that would trip the monitor
    assert (d.status, d.learn) == ("aborted", False)
    assert book.advance(None) is before
    assert book.monitor.history == [pytest.approx(np.ones(2))] and not book.monitor.frozen


def test_book_rollback_restores_the_best_trials_memory() -> None:
    book = _book()
    book.judge(0, np.ones(2))
    book.advance(np.full((3, 2), 1.0))
    book.judge(1, np.full(2, 0.5))  # the best trial: it played memory 1.0
    book.advance(np.full((3, 2), 2.0))
    d = book.judge(2, np.full(2, 0.9))  # grew beyond 10 %: roll back
    assert d.use_best and not d.learn
    np.testing.assert_array_equal(book.advance(np.full((3, 2), 3.0)), 1.0)


def test_book_stop_keeps_the_memory_and_ignores_the_update() -> None:
    book = _book("stop")
    book.judge(0, np.ones(2))
    book.advance(np.full((3, 2), 1.0))
    assert book.judge(1, np.full(2, 2.0)).status == "stopped"
    np.testing.assert_array_equal(book.advance(np.full((3, 2), 9.0)), 1.0)


def test_book_misuse_raises() -> None:
    book = _book()
    with pytest.raises(IlcValueError, match="before a trial was judged"):
        book.advance(None)
    book.judge(0, np.ones(2))
    with pytest.raises(IlcValueError, match="no update came"):
        book.advance(None)
    with pytest.raises(IlcShapeError, match=r"\(4, 2\)"):
        book.advance(np.zeros((4, 2)))
