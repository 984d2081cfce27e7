"""Unit tier: the controller nodes' trial bookkeeping (no ROS graph needed)."""

from __future__ import annotations

import numpy as np
from ilc_ros.core.trajectory import ReferenceTable
from ilc_ros.nodes._trial import FeedforwardPacer, TrialClock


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
