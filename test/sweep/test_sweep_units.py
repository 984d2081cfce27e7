"""Unit tests of the sweep's parts that need no cluster: ``--param`` parsing, points,
objectives, the results store (torn lines, refusal of another sweep's file), best.yaml,
and the Dask task run in-process (the model cache, a failing point)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from ilc_ros.core.config.schema import load_config
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.sweep.objective import aggregate, parse_objective
from ilc_ros.sweep.plan import Plan
from ilc_ros.sweep.space import corner_points, grid_points, parse_param, random_points
from ilc_ros.sweep.store import ResultsStore, write_best
from ilc_ros.sweep.task import PointTask, cache_stats, run_point

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "config" / "paper.yaml"


def test_param_list_range_and_vectors() -> None:
    p = parse_param("learning.gamma=0.1, 0.3,1")
    assert p.values == (0.1, 0.3, 1) and not p.is_range
    r = parse_param("controller.kp=2:8:4")
    assert r.grid() == [2.0, 4.0, 6.0, 8.0]
    g = parse_param("learning.q_cutoff=1:100:3:log")
    assert g.grid() == pytest.approx([1.0, 10.0, 100.0])
    v = parse_param("controller.kp=[8,8,8,4],[4,4,4,2]")
    assert v.values == ([8, 8, 8, 4], [4, 4, 4, 2])
    i = parse_param("plant.substeps=1:4:7")  # an integer key: rounded, repeats dropped
    assert i.grid() == [1, 2, 3, 4]


@pytest.mark.parametrize(("spec", "key", "why"), [
    ("controller.nope=1,2", "controller.nope", "unknown key"),
    ("nosection.kp=1", "nosection.kp", "unknown section"),
    ("learning.gamma=", "learning.gamma", "empty grid"),
    ("learning.gamma=1:2:0", "learning.gamma", "empty grid"),
    ("learning.gamma=2:1:3", "learning.gamma", "lo 2 > hi 1"),
    ("learning.law=0:1:2", "learning.law", "numeric key"),
    ("seed=1,2", "seed", "--seeds"),
    ("trial.iterations=1,2", "trial.iterations", "--iterations"),
    ("gamma", "--param", "section.key"),
])
def test_param_errors_name_the_key(spec: str, key: str, why: str) -> None:
    with pytest.raises(IlcConfigError) as err:
        parse_param(spec)
    assert err.value.key == key and why in str(err.value)


def test_grid_random_and_corners() -> None:
    a, b = parse_param("controller.kp=4,8"), parse_param("learning.gamma=0.3,0.6,0.9")
    pts = grid_points([a, b])
    assert len(pts) == 6 and pts[1] == {"controller.kp": 4, "learning.gamma": 0.6}
    with pytest.raises(IlcConfigError, match="given twice"):
        grid_points([a, a])
    with pytest.raises(IlcConfigError, match="lo:hi:n"):
        grid_points([parse_param("learning.gamma=0.1:1")])
    r = parse_param("learning.gamma=0.1:1")
    draws = random_points([r, a], 50, seed=3)
    assert draws == random_points([r, a], 50, seed=3)  # a resumed search sees the same
    assert all(0.1 <= d["learning.gamma"] <= 1 and d["controller.kp"] in (4, 8) for d in draws)
    corners = corner_points([r, a])
    assert {c["learning.gamma"] for c in corners} == {0.1, 1.0}


def test_objectives() -> None:
    rmse = [[0.04, 0.02], [0.01, 0.03], [0.005, 0.004], [0.008, 0.001]]
    assert parse_objective("worst", 3)(rmse, 3) == 0.008
    assert parse_objective("worst@1", 3)(rmse, 3) == 0.03
    assert parse_objective("mean@0", 3)(rmse, 3) == pytest.approx(0.03)
    assert parse_objective("trials@0.01", 3)(rmse, 3) == 2.0
    assert parse_objective("trials@1e-4", 3)(rmse, 3) == 4.0  # never: N + 1
    assert parse_objective("regrowth", 3)(rmse, 3) == pytest.approx(0.008 / 0.005 - 1)
    assert parse_objective("regrowth", 3)([[3.0], [2.0], [1.0]], 2) == 0.0
    assert math.isnan(parse_objective("worst", 3)(rmse[:2], 3))  # the trial never ran
    for bad in ("best", "worst@9", "trials", "trials@-1", "regrowth@2"):
        with pytest.raises(IlcConfigError, match="--objective"):
            parse_objective(bad, 3)
    assert aggregate([1.0, 3.0], "mean") == 2.0 and aggregate([1.0, 3.0], "max") == 3.0
    assert math.isnan(aggregate([1.0, math.nan], "mean"))


def _result(pid: str, seed: int, trials: int = 2) -> dict:
    return {"point_id": pid, "seed": seed, "status": "ok", "reason": "",
            "rmse": [[0.01 * (k + 1), 0.02] for k in range(trials)],
            "trial_status": ["learning"] * trials, "wall_s": 0.5, "worker": "h:1"}


def test_store_appends_whole_rows_and_cuts_a_torn_one(tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    store = ResultsStore(path, ["controller.kp"], 1, ["a", "b"])
    store.append(_result("p1", 0), {"controller.kp": [8, 8]}, 0.02)
    store.append(_result("p2", 0, trials=1), {"controller.kp": 4}, math.nan)
    with open(path, "ab") as fh:  # a kill in the middle of a write
        fh.write(b"p3,0,4,ok,,0.1")
    again = ResultsStore(path, ["controller.kp"], 1, ["a", "b"])
    assert again.done() == {("p1", 0), ("p2", 0)}
    assert path.read_bytes().endswith(b"\n")
    assert again.point_of(again.rows[0]) == {"controller.kp": [8, 8]}
    assert again.rmse_of(again.rows[0]) == [[0.01, 0.02], [0.02, 0.02]]
    assert again.rmse_of(again.rows[1]) == [[0.01, 0.02]]  # trial 1 never ran
    assert again.rows[1]["objective"] == ""
    with pytest.raises(IlcConfigError) as err:
        ResultsStore(path, ["learning.gamma"], 1, ["a", "b"])
    assert err.value.key == "--out"


def test_plan_resolves_points_and_checks_them_up_front(tmp_path: Path) -> None:
    plan = Plan(PAPER, ["trial.iterations=1", "trial.duration=0.5"],
                [parse_param("learning.gamma=0.3,0.6")], seeds=2)
    pts = grid_points(plan.params)
    assert plan.preflight(pts) == 2
    assert plan.seed_values() == [0, 1]
    assert plan.point_id(pts[0]) != plan.point_id(pts[1])
    assert plan.point_id(pts[0]) == plan.point_id({"learning.gamma": 0.3})
    tasks = plan.tasks(pts[0], done={(plan.point_id(pts[0]), 0)})
    assert [t.seed for t in tasks] == [1] and tasks[0].cfg.seed == 1
    bad = Plan(PAPER, [], [parse_param("trajectory.amplitude=1,4")])
    with pytest.raises(IlcConfigError) as err:  # inside the schema, outside the joints
        bad.preflight(grid_points(bad.params))
    assert err.value.key == "trajectory.amplitude"
    with pytest.raises(IlcConfigError) as err:
        Plan(PAPER, ["controller.kp=-2"], [])
    assert err.value.key == "controller.kp"
    # best.yaml: the runner's loader reads it back to the same configuration
    cfg = plan.resolve(pts[1])
    write_best(tmp_path / "best.yaml", cfg, "note\nsecond line")
    back = load_config(tmp_path / "best.yaml")
    drop = ("config_dir",)
    assert {k: v for k, v in back.to_dict().items() if k not in drop} == \
        {k: v for k, v in cfg.to_dict().items() if k not in drop}


def test_task_runs_offline_caches_the_model_and_reports_failure() -> None:
    plan = Plan(PAPER, ["trial.iterations=1", "trial.duration=0.3"],
                [parse_param("safety.max_tracking_error=0.5,1e-5")])
    good, bad = (plan.tasks(p, set())[0] for p in grid_points(plan.params))
    before = cache_stats()
    r = run_point(good)
    r2 = run_point(bad)
    after = cache_stats()
    assert r["status"] == "ok" and len(r["rmse"]) == 2
    assert np.all(np.isfinite(r["rmse"])) and r["reason"] == ""
    # The same model configuration: parsed at most once in this thread, then reused.
    assert after["builds"] - before["builds"] <= 1 and after["hits"] > before["hits"]
    assert not r2["model_built"]
    assert r2["status"] == "failed" and "trial 0 aborted at sample" in r2["reason"]
    assert len(r2["rmse"]) == 1  # stopped at the first aborted trial
    from ilc_ros.runner.offline import run_offline

    ref = run_offline(good.cfg)  # the task's figures are the offline runner's
    assert np.array_equal(np.asarray(r["rmse"]), np.asarray(ref.rmse))


def test_values_are_written_as_yaml_numbers() -> None:
    from ilc_ros.sweep.space import value_text

    assert value_text(1e-5) == "1.0e-05" and value_text([1e-5, 2.0]) == "[1.0e-05, 2.0]"
    assert parse_param("plant.sensor_noise=1e-5,2e-5").values == (1e-5, 2e-5)
    plan = Plan(PAPER, [], [parse_param("safety.max_tracking_error=1e-5")])
    assert plan.resolve(grid_points(plan.params)[0]).safety.max_tracking_error.tolist() == \
        [1e-5] * 4


def _fake(task: PointTask, worst: float) -> dict:
    return {"point_id": task.point_id, "seed": task.seed, "status": "ok", "reason": "",
            "rmse": [[worst, worst / 2, worst / 3, worst / 4]] * 2,
            "trial_status": ["learning"] * 2, "wall_s": 0.1, "worker": "test"}


def test_optuna_study_in_sqlite_resumes_after_its_owner_died(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import socket
    import subprocess
    import sys

    import ilc_ros.sweep.drivers as drivers
    from ilc_ros.sweep.report import score_points

    plan = Plan(PAPER, ["trial.iterations=1"],
                [parse_param("learning.gamma=0.1:1"), parse_param("controller.kp=4,8")])
    store = ResultsStore(tmp_path / "results.csv", plan.keys, 1, plan.joints)
    objective = parse_objective("worst", 1)

    def score(pid: str) -> float:
        return next(p.value for p in score_points(store, objective, "mean")
                    if p.point_id == pid)

    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    monkeypatch.setattr(drivers, "_owner", lambda: f"{socket.gethostname()}:{dead}")
    first = drivers.OptunaDriver(plan, store.done(), url, "s", 3, score)
    t1, t2 = first.next_task(), first.next_task()
    assert t1 is not None and t2 is not None and t1.point_id != t2.point_id
    store.append(_fake(t1, 0.02), t1.point, 0.02)
    first.finished(t1, _fake(t1, 0.02))
    # "first" dies here with t2 running; a new sweep takes its trial over.
    monkeypatch.undo()
    again = drivers.OptunaDriver(plan, store.done(), url, "s", 3, score)
    assert again.recovered == 1
    t2b = again.next_task()
    assert t2b is not None and (t2b.point_id, t2b.seed) == (t2.point_id, t2.seed)
    store.append(_fake(t2b, 0.01), t2b.point, 0.01)
    again.finished(t2b, _fake(t2b, 0.01))
    t3 = again.next_task()
    assert t3 is not None and t3.point_id not in (t1.point_id, t2.point_id)
    store.append(_fake(t3, 0.03), t3.point, 0.03)
    again.finished(t3, _fake(t3, 0.03))
    assert again.next_task() is None
    values = sorted(t.value for t in again.study.trials)
    assert values == pytest.approx([0.01, 0.02, 0.03])
    with pytest.raises(IlcConfigError) as err:
        drivers.OptunaDriver(plan, set(), "nosuchdb://x", "s", 3, score)
    assert err.value.key == "--storage"


def test_points_resolving_to_one_configuration_run_once() -> None:
    from ilc_ros.sweep.drivers import ListDriver

    plan = Plan(PAPER, [], [parse_param("controller.kp=8,[8,8,8,8],4")], seeds=2)
    driver = ListDriver(plan, grid_points(plan.params), done=set())
    rows = []
    while (t := driver.next_task()) is not None:
        rows.append((t.point_id, t.seed))
    assert driver.total == 4 and len(set(rows)) == 4
