"""ilc_ros.realtime: sleeping to a deadline, the idle guard, and the machine's limits."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
from ilc_ros.realtime import IdleGuard, MachineLimits, apply_priority, sleep_until


def test_sleep_until_never_returns_before_the_deadline() -> None:
    for dt in (1e-4, 1e-3, 5e-3):
        due = time.perf_counter() + dt
        sleep_until(due)
        assert time.perf_counter() >= due


def test_sleep_until_a_past_deadline_returns_at_once() -> None:
    t0 = time.perf_counter()
    sleep_until(t0 - 1.0)
    assert time.perf_counter() - t0 < 0.05


def test_idle_guard_sleeps_only_when_the_thread_did_not_block_for_max_busy() -> None:
    guard = IdleGuard(min_idle=1e-4, max_busy=5e-3)
    time.sleep(1e-3)  # blocked: nothing to do
    guard.check()
    assert guard.forced == 0
    end = time.perf_counter() + 1e-3
    while time.perf_counter() < end:  # busy, but for less than max_busy: no sleep
        pass
    guard.check()
    assert guard.forced == 0
    end = time.perf_counter() + 6e-3
    while time.perf_counter() < end:  # never blocked for max_busy: it must sleep
        pass
    guard.check()
    assert guard.forced == 1
    guard.check()  # that sleep was a block: the clock starts again
    assert guard.forced == 1


def test_limits_read_this_machine() -> None:
    lim = MachineLimits.read()
    assert lim.cpus >= 1 and lim.kernel
    assert isinstance(lim.fifo_permitted, bool)
    # reading tried SCHED_FIFO and undid it
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert lim.summary(20)["rt_priority"] in (0, 20)


@pytest.mark.parametrize(("release", "fair"), [("6.18.44-fc", True), ("6.12.0", True),
                                               ("6.11.9-generic", False), ("5.15.0", False)])
def test_the_guard_follows_the_kernel(release: str, fair: bool) -> None:
    lim = MachineLimits(release, fair, 950000, 1000000, None, True)
    from ilc_ros.realtime import _kernel_version
    assert (_kernel_version(release) >= (6, 12)) == fair
    assert ("fair deadline server" in lim.guard()) == fair
    assert ("RT throttling" in MachineLimits(release, False, 950000, 1000000, None,
                                             True).guard())


def test_a_refused_policy_is_a_warning_that_names_the_flag() -> None:
    lim = MachineLimits("6.18", True, 950000, 1000000, None, False, "Operation not permitted",
                        cpus=2)
    (w,) = lim.warnings(20)
    assert "--rt-priority 20" in w and "not permitted" in w
    assert lim.warnings(0) == []
    assert lim.summary(20)["rt_priority"] == 0
    assert any("1 CPU" in x for x in MachineLimits("6.18", True, 1, 1, None, True,
                                                    cpus=1).warnings(20))


def test_priority_zero_is_normal_scheduling() -> None:
    assert apply_priority(0, 1_000_000) == "normal scheduling"


def test_a_helper_process_drops_the_real_time_policy() -> None:
    if not MachineLimits.read().fifo_permitted:
        pytest.skip("SCHED_FIFO not permitted here")
    code = ("import os; from ilc_ros.realtime import apply_priority, drop_priority; "
            "print(apply_priority(10, 5_000_000)); "
            "assert os.sched_getscheduler(0) == os.SCHED_FIFO; drop_priority(); "
            "assert os.sched_getscheduler(0) == os.SCHED_OTHER")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("SCHED_FIFO priority 10")
