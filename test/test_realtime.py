"""ilc_ros.host.realtime: sleeping to a deadline, the idle guard, and the machine's limits."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ilc_ros.host.realtime import (
    IdleGuard,
    MachineLimits,
    _damon_pageout,
    apply_priority,
    sleep_until,
)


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
    from ilc_ros.host.realtime import _kernel_version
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
    code = ("import os; from ilc_ros.host.realtime import apply_priority, drop_priority; "
            "print(apply_priority(10, 5_000_000)); "
            "assert os.sched_getscheduler(0) == os.SCHED_FIFO; drop_priority(); "
            "assert os.sched_getscheduler(0) == os.SCHED_OTHER")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("SCHED_FIFO priority 10")


def test_damon_pageout_is_read_from_a_running_context_with_that_action(tmp_path: Path) -> None:
    kd = tmp_path / "0"
    (kd / "contexts" / "0" / "schemes" / "0").mkdir(parents=True)
    (kd / "state").write_text("on\n")
    action = kd / "contexts" / "0" / "schemes" / "0" / "action"
    action.write_text("pageout\n")
    assert _damon_pageout(str(tmp_path))
    action.write_text("stat\n")
    assert not _damon_pageout(str(tmp_path))
    action.write_text("pageout\n")
    (kd / "state").write_text("off\n")
    assert not _damon_pageout(str(tmp_path))
    assert not _damon_pageout(str(tmp_path / "missing"))


def test_lock_memory_locks_what_the_process_touches() -> None:
    code = ("from ilc_ros.host.realtime import lock_memory; print(lock_memory()); "
            "import numpy; a = numpy.ones(1 << 20); "  # 8 MB touched after the lock
            "print([l for l in open('/proc/self/status') if l.startswith('VmLck')][0])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    if out[0] == "memory locked":
        assert int(out[1].split()[1]) >= 8 * 1024  # kB: MCL_FUTURE covers new pages too
    else:  # refused (no CAP_IPC_LOCK and a small RLIMIT_MEMLOCK): said, with the limit
        assert out[0].startswith("memory not locked (") and "RLIMIT_MEMLOCK" in out[0]
