"""The host calibration's rules: the CPU quota read from cgroup files, and the verdict."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import ROOT
from ilc_ros.core.config.schema import load_config
from ilc_ros.host.realtime import cpu_share, cpu_throttling
from ilc_ros.runner.calibrate import (
    MAX_THROTTLED,
    OVERLOAD,
    calibration_config,
    verdict,
)

HEALTHY = {"latency_p99_ms": 0.8, "on_time_fraction": 1.0, "answered_fraction": 1.0,
           "cpu_fraction": 0.3, "throttled_fraction": 0.0}
BOUND = 9.63e-3  # s


def _v1(tmp_path: Path, quota_us: int, period_us: int = 10_000,
        stat: str = "nr_periods 300\nnr_throttled 30\nthrottled_time 1\n") -> tuple[Path, Path]:
    """A cgroup v1 tree ``cpu/outer/inner``; the quota is on ``outer``."""
    root = tmp_path / "fs"
    inner = root / "cpu" / "outer" / "inner"
    inner.mkdir(parents=True)
    for d, q in ((root / "cpu", -1), (root / "cpu" / "outer", quota_us), (inner, -1)):
        (d / "cpu.cfs_quota_us").write_text(f"{q}\n")
        (d / "cpu.cfs_period_us").write_text(f"{period_us}\n")
        (d / "cpu.stat").write_text("nr_periods 0\nnr_throttled 0\n")
    (root / "cpu" / "outer" / "cpu.stat").write_text(stat)
    cg = tmp_path / "cgroup"
    cg.write_text("12:memory:/other\n4:cpu:/outer/inner\n0::/\n")
    return cg, root


def test_the_tightest_quota_up_the_hierarchy_is_the_share(tmp_path: Path) -> None:
    cg, root = _v1(tmp_path, 3_500)
    assert cpu_share(cg, root) == pytest.approx(0.35)
    assert cpu_throttling(cg, root) == (300, 30)  # the quota's own cgroup counts


def test_no_quota_is_one_core_and_never_throttled(tmp_path: Path) -> None:
    cg, root = _v1(tmp_path, -1)
    assert cpu_share(cg, root) == 1.0
    assert cpu_throttling(cg, root) == (0, 0)
    assert cpu_share(tmp_path / "missing", root) == 1.0


def test_a_cgroup_v2_quota_is_read_from_cpu_max(tmp_path: Path) -> None:
    root = tmp_path / "fs"
    (root / "run").mkdir(parents=True)
    (root / "run" / "cpu.max").write_text("60000 100000\n")
    (root / "run" / "cpu.stat").write_text("usage_usec 5\nnr_periods 10\nnr_throttled 2\n")
    (root / "cpu.max").write_text("max 100000\n")
    cg = tmp_path / "cgroup"
    cg.write_text("0::/run\n")
    assert cpu_share(cg, root) == pytest.approx(0.6)
    assert cpu_throttling(cg, root) == (10, 2)


def test_a_healthy_host_may_run_the_arm() -> None:
    assert verdict(HEALTHY, BOUND, 200.0, "composed") is None


@pytest.mark.parametrize(("change", "named"), [
    ({"throttled_fraction": MAX_THROTTLED + 0.01}, "ran out of its CPU quota"),
    ({"latency_p99_ms": 12.0}, "latency p99 12.00 ms against the 9.63 ms"),
    ({"on_time_fraction": 0.98}, "98.0 % of samples on time"),
    ({"answered_fraction": 0.5}, "50.0 % answered"),
    ({"cpu_fraction": 1.0}, "needs 0.83 of a core and may have 1.00"),
    ({"latency_p99_ms": -1.0}, "no command came back"),
])
def test_each_sign_of_a_starved_host_refuses_it_in_one_line_naming_the_figure(
        change: dict[str, float], named: str) -> None:
    why = verdict({**HEALTHY, **change}, BOUND, 200.0, "composed")
    assert why is not None and named in why, why
    assert "\n" not in why and "200 Hz" in why


def test_an_empty_trial_refuses_the_host() -> None:
    why = verdict({}, BOUND, 200.0, "separate")
    assert why is not None and "no command came back" in why and "--processes composed" in why


def test_the_demand_is_judged_against_the_quota() -> None:
    # 0.3 at 1.5x the rate: 0.25 of a core at the arm's rate, fine on 0.6, not on 0.3
    assert verdict(HEALTHY, BOUND, 200.0, "composed", share=0.6) is None
    why = verdict(HEALTHY, BOUND, 200.0, "composed", share=0.3)
    assert why is not None and "may have 0.30" in why


def test_the_calibration_trial_runs_faster_than_the_arm() -> None:
    cfg = load_config(ROOT / "config" / "hardware.yaml")
    cal = calibration_config(cfg)
    assert cal.trial.rate == pytest.approx(OVERLOAD * cfg.trial.rate)
    assert cal.trial.iterations == 0 and cal.learning.monitor == "none"
