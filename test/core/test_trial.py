"""core.trial: the one stamp -> sample mapping, the trial clock, the pacer, the handshake."""

from __future__ import annotations

import numpy as np
import pytest
from ilc_ros.core.errors import IlcError
from ilc_ros.core.sim.timing import TickStats
from ilc_ros.core.trajectory import Knots, ReferenceTable
from ilc_ros.core.trial import (
    FeedforwardPacer,
    Handshake,
    TrialClock,
    grid_index,
    interpolate,
    locate,
    nearest_index,
    unmatched,
)


def _clock(n: int = 5, start: int = 1000, period: int = 10) -> TrialClock:
    z = np.zeros((n, 2))
    return TrialClock(0, start, period, ReferenceTable(np.arange(n) * period * 1e-9, z, z, z))


def test_pacer_answers_the_next_sample_once() -> None:
    tr, p = _clock(), FeedforwardPacer(ahead=True)
    assert p.targets(tr, 1000) == [1010]  # sample 0 itself went out at 'start'
    assert p.targets(tr, 1010) == [1020]
    assert p.targets(tr, 1010) == []  # a repeat asks for nothing
    assert p.targets(tr, 1000) == [1000, 1010]  # a resent sample 0 is answered again
    assert p.targets(tr, 1005) == []  # backwards
    assert p.targets(tr, 1020) == [1030]
    assert p.targets(tr, 1030) == [1040]
    assert p.targets(tr, 1040) == []  # the last sample has no next one


def test_pacer_answers_a_sample_skipped_to_and_the_next() -> None:
    tr, p = _clock(n=8), FeedforwardPacer(ahead=True)
    assert p.targets(tr, 1000) == [1010]
    assert p.targets(tr, 1010) == [1020]
    assert p.targets(tr, 1040) == [1040, 1050]  # 1020 and 1030 skipped: 1040 unanswered
    assert p.targets(tr, 1050) == [1060]  # back to one ahead
    assert p.targets(tr, 1070) == [1070]  # skipped to the last sample: no next one


def test_pacer_a_new_trial_is_no_skip() -> None:
    p = FeedforwardPacer(ahead=True)
    first, second = _clock(start=1000), _clock(start=5000)
    p.started(1000)
    assert p.targets(first, 1000) == [1010]
    assert p.targets(first, 1010) == [1020]
    p.started(5000)
    assert p.targets(second, 5000) == [5010]  # sample 0 went out at 'start' already


def test_pacer_sample_0_before_start_has_sample_1_answered_again() -> None:
    """js(0) overtook 'start': its answer (sample 1) may have gone out unmatched."""
    tr, p = _clock(), FeedforwardPacer(ahead=True)
    assert p.targets(tr, 1000) == [1010]
    p.started(1000)
    assert p.targets(tr, 1010) == [1010, 1020]  # once more, and the next as always
    assert p.targets(tr, 1020) == [1030]


def test_pacer_sample_0_before_start_then_resent() -> None:
    tr, p = _clock(), FeedforwardPacer(ahead=True)
    assert p.targets(tr, 1000) == [1010]
    p.started(1000)
    assert p.targets(tr, 1000) == [1000, 1010]  # the plant resent it: no command came


def test_pacer_on_hardware_answers_each_new_stamp() -> None:
    tr, p = _clock(), FeedforwardPacer(ahead=False)
    assert p.targets(tr, 1003) == [1003]
    assert p.targets(tr, 1003) == []
    assert p.targets(tr, 999) == []  # before the trial
    assert p.targets(tr, 1041) == []  # after its last grid sample


def test_pacer_answers_a_trial_whose_first_samples_it_missed() -> None:
    tr, p = _clock(n=8), FeedforwardPacer(ahead=True)
    p.started(1000)
    assert p.targets(tr, 1030) == [1030, 1040]  # 0 went out at 'start'; 1030 nobody's
    assert p.targets(tr, 1040) == [1050]


# -- the one stamp -> sample mapping ------------------------------------------------------
@pytest.mark.parametrize("start,period,n", [(0, 1, 1), (1000, 10, 5), (-37, 1_000_000, 9),
                                            (10**18, 999_983, 4)])
def test_locate_inverts_the_grid(start: int, period: int, n: int) -> None:
    for i in range(n):
        ns = start + i * period
        assert locate(ns, start, period, n) == (i, 0.0)
        assert grid_index(ns, start, period, n) == i
        if i < n - 1 and period > 1:  # between grid points: frac in (0, 1), same i
            j, frac = locate(ns + period // 2, start, period, n)  # type: ignore[misc]
            assert j == i and 0.0 < frac < 1.0
            assert grid_index(ns + period // 2, start, period, n) == -1
    assert locate(start - 1, start, period, n) is None  # before sample 0
    assert locate(start + (n - 1) * period + 1, start, period, n) is None  # past the last
    assert locate(start + n * period, start, period, n) is None
    assert grid_index(start + n * period, start, period, n) == -1


def test_an_empty_grid_has_no_sample() -> None:
    assert locate(0, 0, 10, 0) is None and grid_index(0, 0, 10, 0) == -1


def test_nearest_index_rounds_half_up_and_stays_on_the_grid() -> None:
    assert nearest_index((3, 0.0), 10) == 3
    assert nearest_index((3, 0.49), 10) == 3
    assert nearest_index((3, 0.5), 10) == 4
    assert nearest_index((9, 0.0), 10) == 9
    assert nearest_index((9, 0.9), 10) == 9  # cannot happen from locate, but stays in range


def test_interpolate_is_exact_on_the_grid_and_linear_between() -> None:
    table = np.array([[0.0, 1.0], [2.0, 5.0], [4.0, -3.0]])
    assert interpolate(table, 1, 0.0) is not table[1]
    np.testing.assert_array_equal(interpolate(table, 1, 0.0), table[1])
    np.testing.assert_allclose(interpolate(table, 0, 0.25), [0.5, 2.0])
    np.testing.assert_allclose(interpolate(table, 1, 0.5), [3.0, 1.0])


def test_trial_clock_and_tick_stats_use_the_same_mapping() -> None:
    tr = _clock(n=6, start=5000, period=7)
    stats = TickStats(7, 6, start_ns=5000)
    for ns in range(4990, 5050):
        loc = tr.locate(ns)
        on_grid = loc is not None and loc[1] == 0.0
        assert stats.index(ns) == (loc[0] if on_grid else -1)  # type: ignore[index]
    assert tr.time(5007) == 7 * 1e-9  # as the offline loop forms it
    assert tr.matches(0, 5000) and not tr.matches(1, 5000) and not tr.matches(0, 5001)


# -- the handshake ------------------------------------------------------------------------
class _Ann:
    def __init__(self, trial: int, start_ns: int, n_samples: int = 3,
                 period_ns: int = 10) -> None:
        self.trial, self.start_ns, self.n_samples, self.period_ns = \
            trial, start_ns, n_samples, period_ns


def _knots(n_pts: int = 4, dt: int = 10) -> Knots:
    t = np.arange(n_pts, dtype=np.int64) * dt
    q = np.linspace(0.0, 1.0, n_pts)[:, None] * np.ones((1, 2))
    return Knots(t, q, np.zeros_like(q), np.zeros_like(q))


def test_handshake_needs_the_reference_of_the_announced_trial() -> None:
    h = Handshake()
    assert not h.prepare(_Ann(0, 1000))
    assert h.candidate() is None  # no reference yet
    h.offer_reference(999, _knots())
    assert h.candidate() is None  # an older trial's reference
    h.offer_reference(1000, _knots())
    ann, tr = h.candidate()  # type: ignore[misc]
    assert ann.trial == 0 and (tr.trial, tr.start_ns, tr.period_ns) == (0, 1000, 10)
    assert tr.n_samples == 3
    np.testing.assert_allclose(tr.ref.q[:, 0], [0.0, 1 / 3, 2 / 3])
    h.confirm(tr)
    assert h.trial is tr and h.pending is None


def test_handshake_answers_a_repeated_prepare_at_once() -> None:
    h = Handshake()
    h.prepare(_Ann(0, 1000))
    h.offer_reference(1000, _knots())
    h.confirm(h.candidate()[1])  # type: ignore[index]
    assert h.prepare(_Ann(0, 1000))  # the 'ready' was lost: answer again
    assert not h.prepare(_Ann(1, 2000))  # the next trial: pending again
    assert h.pending is not None and h.candidate() is None
    assert not h.prepare(_Ann(0, 1000))  # while one is pending, even a match waits


def test_unmatched_names_each_link_short_of_its_endpoints() -> None:
    links = [("/joint_states", 1, 1), ("/ilc/effort/feedback", 1, 2), ("/cmd", 0, 1)]
    assert unmatched(links) == ["/ilc/effort/feedback (1 of 2)", "/cmd (0 of 1)"]
    assert unmatched([("/joint_states", 4, 3)]) == []


def test_handshake_is_not_ready_before_its_links_are_connected() -> None:
    # The start-up race of a loaded separate-layout run: 'prepare' and the reference are
    # in (the events topic is connected), the per-sample topics are not matched yet. A
    # 'ready' then let the trial start with its first sample, contribution or command
    # going nowhere, never sent again: "no command for trial 0 sample 0" 10 s later.
    h = Handshake()
    assert not h.prepare(_Ann(0, 1000))
    h.offer_reference(1000, _knots())
    assert h.candidate(linked=False) is None and h.pending is not None
    assert not h.prepare(_Ann(0, 1000))  # the manager's resend: still pending
    assert h.candidate(linked=False) is None
    found = h.candidate(linked=True)  # the links came up (no message says so)
    assert found is not None and found[1].trial == 0
    h.confirm(found[1])
    assert h.prepare(_Ann(0, 1000))  # now a repeat is answered at once


def test_handshake_rejects_a_reference_short_of_the_grid() -> None:
    h = Handshake()
    h.prepare(_Ann(0, 1000, n_samples=50))
    h.offer_reference(1000, _knots())
    with pytest.raises(IlcError):
        h.candidate()
