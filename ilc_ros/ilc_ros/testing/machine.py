"""This machine's speed: the control that every timing figure and floor is read against.

:func:`offline_steps_per_second` is the offline core's CPU-time rate on a trial of a
configuration (the paper's, in the tests and benchmarks): docs/benchmarks.md gives each
machine's figures beside it, and test/conftest.py leaves the wall-clock floors out on a
machine slower than the one they were set on.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path

__all__ = ["offline_steps_per_second"]


@functools.cache
def offline_steps_per_second(config: Path, duration: float = 1.0, trials: int = 3) -> float:
    """The offline core's CPU-time rate [steps/s] on a ``duration`` s trial of ``config``,
    the best of ``trials`` (measured once per process and arguments)."""
    from ilc_ros.core.config.schema import load_config
    from ilc_ros.core.sim.experiment import Experiment

    exp = Experiment(load_config(config), duration=duration)
    rates = []
    for _ in range(trials):
        plant, pd, env = exp.make_plant(), exp.make_pd(), exp.make_envelope()
        t0 = time.process_time()
        exp.run_trial(exp.zero_memory(), 0, plant, pd, env)
        rates.append(exp.n_samples / (time.process_time() - t0))
    return max(rates)
