"""The trajectory protocol against the stand-in JTC arm in simulated time (no ROS).

``run_offline(cfg, Variant(...))`` runs trials 0..N of a trajectory-interface
configuration through the core's :class:`~ilc_ros.core.protocol.jtc_trial.TrajectoryTrials`
and returns their results: the tests' and ``scripts/bench_trajectory.py``'s driver.

The core's :class:`TrajectoryTrials` and the stand-in's :class:`JtcArm` exchange what the
node and the controller would (trajectories, samples), on a bus clock that advances by a
period per sample: fast and deterministic, for tests and for tuning.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from ilc_ros.core.config import Config
from ilc_ros.core.laws.learning import MemoryBook
from ilc_ros.core.protocol.actions import Finish
from ilc_ros.core.protocol.jtc_plan import make_learner
from ilc_ros.core.protocol.jtc_trial import (
    BuildTrial,
    SendPoints,
    SendTrial,
    TrajectoryTrials,
    TrialDone,
)
from ilc_ros.core.sim.experiment import Experiment
from ilc_ros.testing.standin_jtc import JOINTS, JtcArm, Variant


def run_offline(cfg: Config, variant: Variant, max_s: float = 2000.0,
                silence: tuple[float, float] | None = None,
                wall_offset_s: float = 0.0) -> tuple[list[Any], JtcArm, list[Any]]:
    """Trials 0..N; returns the trial results, the arm and every trajectory sent.

    ``silence = (t0, t1)``: no /joint_states between these bus times [s] (a dead bus).
    ``wall_offset_s``: ilc_ros's wall clock minus the arm's (another clock base).
    """
    exp = Experiment(cfg)
    learner = make_learner(exp)
    book = MemoryBook(exp.make_monitor(), exp.zero_memory())
    t_ns = 1_000_000_000
    seq = TrajectoryTrials(exp, learner, book, int(cfg.trial.iterations),
                           clock=lambda: t_ns + round(wall_offset_s * 1e9))
    arm = JtcArm(variant)
    results, sent = [], []
    built = None
    step = arm.bus_ns
    done = None
    while done is None and t_ns < max_s * 1e9:
        q, v, _ = arm.update(t_ns)
        now = t_ns * 1e-9
        quiet = silence is not None and silence[0] <= now < silence[1]
        actions = [] if quiet else seq.on_sample(now, t_ns, q, v)
        actions += seq.on_tick(now)
        for a in actions:
            if isinstance(a, BuildTrial):
                built = a.points
            points = replace(built, start_ns=a.stamp_ns) if isinstance(a, SendTrial) and \
                built is not None else a.points if isinstance(a, SendPoints) else None
            if points is not None:
                sent.append(points)
                arm.receive(points, JOINTS, t_ns)
            elif isinstance(a, TrialDone):
                results.append(a.result)
            elif isinstance(a, Finish):
                done = (a.code, a.reason)
        t_ns += step
    assert done is not None and done[0] == 0, done
    return results, arm, sent
