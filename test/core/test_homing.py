"""core.homing: homing a real arm to q_d(0) within a few encoder counts, on the core's plant."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from ilc_ros.core.config.schema import load_config, validate_config
from ilc_ros.core.control.controllers import inverse_dynamics_table, mix
from ilc_ros.core.protocol.homing import HardwarePhase
from ilc_ros.core.sim.experiment import Experiment, build_model, build_plant
from ilc_ros.core.sim.plant import Plant
from ilc_ros.core.trajectory import ReferenceTable

CONFIGS = Path(__file__).resolve().parents[2] / "config"

#: An arm heavier than the model with a payload, XM430 encoder and velocity steps.
ARM = {"mass_scale": 1.15, "inertia_scale": 1.25, "viscous": [0.2, 0.35, 0.25, 0.2],
       "coulomb": [0.08, 0.08, 0.06, 0.06], "payload_mass": 0.05,
       "payload_com": [0.02, 0.0, 0.0], "armature": [0.004, 0.004, 0.004, 0.003],
       "substeps": 4, "sensor_resolution": 1.5339808e-3, "velocity_resolution": 0.02398}


def _setup() -> tuple[Experiment, dict[str, Any], Plant]:
    cfg = load_config(CONFIGS / "hardware.yaml", ["trial.duration=1.0"])
    exp = Experiment(cfg)
    pc = validate_config({"plant": ARM})
    return exp, cfg, build_plant(pc, build_model(pc), exp.period)


def _home(exp: Experiment, hw: HardwarePhase, plant: Plant) -> str:
    """One homing move as the graph runs it (ID + PD + the homing feedforward): verdict."""
    q, v = plant.measure()
    hw.latest = (0, q, v)
    plan = hw.plan_homing()
    assert plan is not None
    ref = ReferenceTable.from_knots(plan[0], plan[1], exp.period_ns)
    tau_id, ff, pd = inverse_dynamics_table(exp.model, ref), hw.homing_feedforward(), \
        exp.make_pd()
    pd.reset(ref.qd[0])
    for i in range(plan[1] + 1):
        q, v = plant.measure()
        t = i * exp.period + 1e-6  # the arm's stamps are not on the grid
        verdict = hw.homing_sample(t, q, v)
        if verdict != "moving":
            hw.end_homing(verdict == "settled")
            return verdict
        j = min(i, plan[1] - 1)  # after the phase: its last row (the mixer's hold)
        plant.step(mix(ff[j], tau_id[j], pd.command(ref.q[j], ref.qd[j], q, v, t),
                       exp.effort_limit))
    raise AssertionError("no verdict after the window")


def test_homing_holds_the_static_correction_not_the_learned_start() -> None:
    exp, cfg, plant = _setup()
    hw = HardwarePhase(exp, cfg)
    plant.reset(np.array([0.3, -0.6, 0.5, 0.2]), np.zeros(4))
    assert cfg.hardware.settle_position <= 4 * 1.5339808e-3  # a few encoder counts
    # The first move rests off q_d(0) by the payload's sag; the correction it leaves makes
    # the next one settle.
    hw.next_trial()
    assert _home(exp, hw, plant) == "failed" and np.all(np.abs(hw.offset[1:]) > 0.05)
    assert _home(exp, hw, plant) == "settled"
    correction = hw.offset.copy()
    # The next trial's homing starts elsewhere, after a trial whose learned memory begins
    # with a push (eq. 33 starts at speed); the move holds the correction, kept from the
    # trial before, and settles at once. (Holding the memory's first sample, as homing
    # did, left this arm 40 mrad off and hunting: three failed moves.)
    plant.reset(exp.ref.q[-1], np.zeros(4))
    hw.next_trial()
    ff = hw.homing_feedforward()
    np.testing.assert_allclose(ff[-1], correction)
    np.testing.assert_allclose(ff[0], 0.0, atol=1e-12)  # blended in along the move
    assert _home(exp, hw, plant) == "settled" and hw.attempts == 1
    q, _ = plant.measure()
    assert np.abs(q - exp.ref.q[0]).max() <= cfg.hardware.settle_position
    np.testing.assert_array_equal(hw.offset, correction)
