"""Experiment: building objects from a config, the offline trial loop, and a second arm."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ilc_ros.core.config.schema import validate_config
from ilc_ros.core.control.controllers import inverse_dynamics_table, mix
from ilc_ros.core.errors import IlcConfigError, IlcShapeError
from ilc_ros.core.laws.learning import PaperLaw, RobustLaw
from ilc_ros.core.metrics import rmse
from ilc_ros.core.sim.experiment import Experiment, TrialData
from ilc_ros.recording.summary import load_memory
from ilc_ros.runner.offline import run_offline

PaperConfig = Callable[..., dict[str, Any]]


def node_order_trial(exp: Experiment, tau_ilc: np.ndarray, trial: int) -> dict[str, np.ndarray]:
    """A trial driven through the public per-sample API, the way the nodes drive it."""
    plant, pd = exp.make_plant(), exp.make_pd()
    ref = exp.ref
    plant.reset(ref.q[0], ref.qd[0], trial)
    pd.reset(ref.qd[0])
    out: dict[str, list[np.ndarray]] = {"q": [], "q_meas": [], "fb": [], "cmd": []}
    for i in range(exp.n_samples):
        q_m, v_m = plant.measure()
        out["q"].append(plant.q.copy())
        out["q_meas"].append(q_m)
        tau_pd = pd.command(ref.q[i], ref.qd[i], q_m, v_m, exp.sample_time(i))
        tau = mix(tau_ilc[i], exp.tau_id[i], tau_pd, exp.effort_limit)
        out["fb"].append(tau_pd)
        out["cmd"].append(tau)
        plant.step(tau)
    return {k: np.array(v) for k, v in out.items()}


def run(exp: Experiment, tau_ilc: np.ndarray | None = None, trial: int = 0) -> TrialData:
    mem = exp.zero_memory() if tau_ilc is None else tau_ilc
    return exp.run_trial(mem, trial, exp.make_plant(), exp.make_pd())


# -- construction -----------------------------------------------------------------------------
def test_experiment_grid_and_tables(paper_config: PaperConfig) -> None:
    exp = Experiment(paper_config(), duration=0.5)
    assert exp.period_ns == 1_000_000 and exp.n_samples == 500 and exp.n == 4
    assert exp.ref.q.shape == (500, 4)
    for i in (0, 1, 250, 499):
        assert exp.ref.t[i] == exp.sample_time(i)
    np.testing.assert_array_equal(exp.tau_id, inverse_dynamics_table(exp.model, exp.ref))
    np.testing.assert_array_equal(exp.zero_memory(), np.zeros((500, 4)))


def test_factories_follow_the_config(paper_config: PaperConfig) -> None:
    exp = Experiment(paper_config("learning.law=robust", "learning.gamma=0.8",
                                  "plant.substeps=6", "plant.integrator=rk4",
                                  "controller.velocity=measured", "learning.monitor=stop"), 0.1)
    law = exp.make_law()
    assert isinstance(law, RobustLaw) and law.gamma == 0.8
    assert law.qfilter.rate_hz == 1000.0 and law.qfilter.cutoff_hz == 2.0
    plant = exp.make_plant()
    assert plant.substeps == 6 and plant.integrator == "rk4" and plant.period == 1e-3
    # The plant's model is 20 % heavier than the nominal one (paper.yaml's mismatch).
    assert plant.model.total_mass() == pytest.approx(1.2 * exp.model.total_mass(), rel=1e-12)
    assert exp.make_pd().velocity == "measured"
    assert exp.make_monitor().action == "stop"
    assert isinstance(Experiment(paper_config(), 0.1).make_law(), PaperLaw)


@pytest.mark.parametrize("duration", [0.0, -1.0, 0.0014])
def test_bad_duration_raises(paper_config: PaperConfig, duration: float) -> None:
    with pytest.raises(IlcConfigError, match=r"trial\.duration"):
        Experiment(paper_config(), duration)


def test_limits_check_does_not_depend_on_trial_length(paper_config: PaperConfig) -> None:
    cfg = paper_config("trajectory.amplitude=[0.5, 0.5, 0.5, 0.5]",
                       "trajectory.offset=[0.0, 0.0, 1.0, 0.0]")
    # joint3 reaches 1.5 > 1.4 only at t = π/3 s; a 0.1 s trial must still be refused.
    with pytest.raises(IlcConfigError, match="joint3 reaches") as info:
        Experiment(cfg, 0.1)
    assert info.value.key == "trajectory.amplitude"


def test_csv_trajectory_outside_limits_is_refused(tmp_path: Path, paper_config: PaperConfig
                                                  ) -> None:
    t = np.linspace(0.0, 2.0, 201)
    q2 = 1.8 * np.clip(t - 1.0, 0.0, None)  # joint2 leaves its ±1.5 rad after t = 1.83 s
    rows = [f"{a:.3f},0,{b:.6f},0,0" for a, b in zip(t, q2, strict=True)]
    (tmp_path / "t.csv").write_text("time,joint1,joint2,joint3,joint4\n" + "\n".join(rows))
    cfg = paper_config("trajectory.kind=csv", f"trajectory.file={tmp_path / 't.csv'}",
                       "trajectory.smoothing=0.0")
    with pytest.raises(IlcConfigError, match="joint2 reaches") as info:
        Experiment(cfg, 0.5)
    assert info.value.key == "trajectory.file"


# -- the trial loop -----------------------------------------------------------------------------
def test_run_trial_is_the_per_sample_api_bit_for_bit(paper_config: PaperConfig,
                                                     rng: np.random.Generator) -> None:
    # The nodes call PDController.command, mix and Plant.step per sample; the offline
    # loop must give exactly their numbers (here with a quantising sensor and noise).
    exp = Experiment(paper_config("plant.sensor_resolution=1.5339808e-3",
                                  "plant.noise_torque_std=0.01"), 0.3)
    mem = rng.normal(0.0, 0.05, (exp.n_samples, 4))
    data = run(exp, mem, trial=3)
    ref = node_order_trial(exp, mem, trial=3)
    np.testing.assert_array_equal(data.q, ref["q"])
    np.testing.assert_array_equal(data.q_meas, ref["q_meas"])
    np.testing.assert_array_equal(data.tau_fb, ref["fb"])
    np.testing.assert_array_equal(data.tau_cmd, ref["cmd"])
    np.testing.assert_array_equal(data.tau_ilc, mem)


def test_run_trial_checks_the_memory_shape(paper_config: PaperConfig) -> None:
    exp = Experiment(paper_config(), 0.1)
    for shape in ((99, 4), (100, 3), (100, 1), (100,)):
        with pytest.raises(IlcShapeError, match="tau_ilc"):
            exp.run_trial(np.zeros(shape), 0, exp.make_plant(), exp.make_pd())


@pytest.mark.parametrize("overrides", [(), ("controller.velocity=measured",),
                                       ("plant.integrator=rk4",)])
def test_run_trial_is_deterministic(paper_config: PaperConfig, overrides: tuple[str, ...]
                                    ) -> None:
    exp = Experiment(paper_config(*overrides), 0.3)
    a, b = run(exp), run(exp)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tau_cmd, b.tau_cmd)


def test_trial_data_is_consistent(paper_config: PaperConfig) -> None:
    exp = Experiment(paper_config(), 0.5)
    data = run(exp)
    np.testing.assert_array_equal(data.q[0], exp.ref.q[0])  # the reset: it starts on the reference
    np.testing.assert_array_equal(
        data.tau_cmd, np.clip(data.tau_ilc + data.tau_id + data.tau_fb, -4.1, 4.1))
    np.testing.assert_allclose(data.rmse, np.sqrt(np.mean((exp.ref.q - data.q) ** 2, axis=0)))
    np.testing.assert_allclose(data.max_error, np.max(np.abs(exp.ref.q - data.q), axis=0))
    np.testing.assert_array_equal(data.q_meas, data.q)  # ideal sensor


def test_exact_model_tracks_almost_perfectly(paper_config: PaperConfig) -> None:
    # Without mismatch or friction the inverse dynamics does nearly all the work: what is
    # left is the zero-order hold of the command (1 ms) and the velocity filter.
    ideal = ("plant.mass_scale=1.0", "plant.inertia_scale=1.0",
             "plant.viscous=0.0", "plant.coulomb=0.0")
    r_ideal = run(Experiment(paper_config(*ideal), 2.0)).rmse
    r_paper = run(Experiment(paper_config(), 2.0)).rmse
    assert np.all(r_ideal < 1e-4), r_ideal
    assert np.all(r_paper > 50 * r_ideal), (r_paper, r_ideal)


def test_learned_feedforward_is_used(paper_config: PaperConfig) -> None:
    # Feeding the first trial's feedback forward must reduce the error (eq. 8, gamma = 1).
    exp = Experiment(paper_config(), 2.0)
    first = run(exp)
    second = run(exp, PaperLaw(1.0).update(exp.zero_memory(), first.tau_fb), trial=1)
    assert np.all(second.rmse < 0.5 * first.rmse), (first.rmse, second.rmse)


# -- run_offline ---------------------------------------------------------------------------------
def test_run_offline_aborted_trial_never_updates_the_memory(paper_config: PaperConfig,
                                                          tmp_path: Path) -> None:
    # gamma = 20 over-corrects: trial 1's error leaves the envelope, the trial is cut there.
    cfg = paper_config("learning.gamma=20.0", "safety.max_tracking_error=[0.1,0.1,0.1,0.1]")
    res = run_offline(cfg, iterations=2, duration=0.5, out_dir=tmp_path)
    assert res.status == ["learning", "aborted", "aborted"], res.status
    doc = json.loads((tmp_path / "summary.json").read_text())
    t1 = doc["trials"][1]
    assert "tracking error" in t1["abort_reason"] and t1["samples"] < 500
    assert max(t1["max_error"]) > 0.1  # the sample that left the envelope is scored
    # the memory is untouched: trial 2 plays trial 1's and aborts at the same sample
    np.testing.assert_array_equal(load_memory(tmp_path, 2), load_memory(tmp_path, 1))
    assert doc["trials"][2]["samples"] == t1["samples"]
    assert np.any(load_memory(tmp_path, 1) != 0.0)


def test_envelope_trips_on_error_and_limit_margin() -> None:
    from ilc_ros.core.control.safety import Envelope
    env = Envelope(np.array([-1.0, -1.0]), np.array([1.0, 1.0]), 0.1, np.array([0.2, 0.2]))
    assert env.check(np.array([0.0, 0.0]), np.array([0.19, -0.19])) is None
    assert "joint 1" in (env.check(np.zeros(2), np.array([0.0, 0.21])) or "")
    assert "limit" in (env.check(np.array([0.85, 0.0]), np.array([0.95, 0.0])) or "")
    assert env.check(np.array([0.85, 0.0]), np.array([0.89, 0.0])) is None
    with pytest.raises(IlcConfigError):
        Envelope(np.zeros(2), np.ones(2), -0.1, np.ones(2))


def test_run_offline_writes_summary_and_memory(paper_config: PaperConfig,
                                               tmp_path: Path) -> None:
    cfg = paper_config()
    seen: list[tuple[int, int, str]] = []
    res = run_offline(cfg, iterations=2, duration=0.5, out_dir=tmp_path,
                      progress=lambda k, n, r, dt, s: seen.append((k, n, s)))
    assert seen == [(0, 2, "learning"), (1, 2, "learning"), (2, 2, "learning")]
    assert len(res.rmse) == 3 and res.first is not None and res.last is not None
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["mode"] == "offline" and doc["joints"] == list(cfg.robot.joints)
    assert [t["index"] for t in doc["trials"]] == [0, 1, 2]
    np.testing.assert_allclose(doc["trials"][2]["rmse"], res.rmse[2], rtol=1e-15)
    # Memory k+1 is eq. 8 applied to trial k.
    np.testing.assert_array_equal(load_memory(tmp_path, 0), 0.0)
    np.testing.assert_array_equal(load_memory(tmp_path, 1),
                                  PaperLaw(0.3, np.full(4, 4.1)).update(
                                      np.zeros((500, 4)), res.first.tau_fb))
    np.testing.assert_array_equal(load_memory(tmp_path, 2), res.last.tau_ilc)


def test_run_offline_rollback_restores_the_best_memory(paper_config: PaperConfig,
                                                       tmp_path: Path) -> None:
    # gamma = 20 over-corrects: RMSE grows after the first update, the monitor rolls back.
    cfg = paper_config("learning.gamma=20.0", "learning.monitor=rollback",
                       "safety.max_tracking_error=[9.0,9.0,9.0,9.0]", "safety.limit_margin=0.0")
    res = run_offline(cfg, iterations=3, duration=0.5, out_dir=tmp_path)
    assert res.status[:3] == ["learning", "rolled_back", "stopped"], res.status
    np.testing.assert_array_equal(load_memory(tmp_path, 2), load_memory(tmp_path, 0))
    np.testing.assert_array_equal(load_memory(tmp_path, 3), load_memory(tmp_path, 0))
    np.testing.assert_array_equal(res.rmse[2], res.rmse[0])  # same memory, same trial


# -- a second arm ---------------------------------------------------------------------------------
def test_second_arm_learns(two_link_config: dict[str, Any]) -> None:
    cfg = validate_config(two_link_config)
    exp = Experiment(cfg)
    assert exp.model.joints == ("shoulder", "elbow") and exp.n == 2
    assert exp.n_samples == 2000
    res = run_offline(cfg, iterations=4)
    r = np.array(res.rmse)
    assert r.shape == (5, 2)
    assert np.all(r[0] > 5e-3), r[0]  # the mismatch is felt ...
    assert np.all(r[4] < 0.3 * r[0]), r  # ... and learned away
    assert np.all(np.diff(r[:3], axis=0) < 0), r
    assert res.status == ["learning"] * 5


# -- the run-up ---------------------------------------------------------------------------------
def test_run_up_comes_before_the_trajectory_and_is_not_scored(paper_config: PaperConfig
                                                               ) -> None:
    plain = Experiment(paper_config(), 0.3)
    exp = Experiment(paper_config("trial.run_up=0.2"), 0.3)
    assert (exp.n_samples, exp.scored_from, exp.duration) == (500, 200, 0.3)
    assert exp.cfg.samples(0.3) == (500, 200)
    # it starts at rest, and from its end it is the trajectory of a trial without it
    np.testing.assert_array_equal(exp.ref.qd[0], 0.0)
    for a, b in ((exp.ref.q, plain.ref.q), (exp.ref.qd, plain.ref.qd)):
        np.testing.assert_allclose(a[200:], b, rtol=0, atol=1e-9)
    data = run(exp)
    np.testing.assert_array_equal(data.rmse, rmse(exp.ref.q[200:], data.q[200:]))
    assert data.samples == 500


def test_run_up_between_samples_is_refused(paper_config: PaperConfig) -> None:
    with pytest.raises(IlcConfigError, match=r"trial\.run_up.*whole number of control periods"):
        Experiment(paper_config("trial.run_up=0.0125", "trial.rate=200.0"), 0.1)


def test_run_up_starting_outside_the_limits_is_refused(paper_config: PaperConfig) -> None:
    # joint1 of eq. 33 starts at 0.84 rad/s: a 10 s run-up would begin 4.2 rad back
    with pytest.raises(IlcConfigError, match=r"trial\.run_up.*joint1 would start"):
        Experiment(paper_config("trial.run_up=10.0"), 0.1)
