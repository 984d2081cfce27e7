"""The effort mixer's guard on hardware: the loop's timing, the joint limits and the brake.

:class:`Guard` holds what :class:`ilc_ros.core.control.mixer.Mixer` checks on a real arm (see
that module's notes); :func:`hardware_guard` builds it from a configuration, with the
latency budget and the brake's gains of :func:`ilc_ros.core.laws.design.latency_budget`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.config import Config
from ilc_ros.core.control.safety import LoopMonitor
from ilc_ros.core.laws.design import latency_budget
from ilc_ros.core.model.robot import RobotModel
from ilc_ros.core.trajectory import ReferenceTable

__all__ = ["Guard", "hardware_guard"]


@dataclass(frozen=True)
class Guard:
    """What the mixer guards on hardware (see the module's notes).

    Parameters
    ----------
    monitor : LoopMonitor
        Times every sample and command.
    lower, upper : (n,) ndarray [rad]
        Joint limits: a position at or beyond one brakes the arm.
    brake_kp : (n,) ndarray [N·m/rad]
    brake_kd : (n,) ndarray [N·m·s/rad]
        The brake's soft PD.
    brake_ramp, engage_ramp : float [s]
        The brake ramps in from the last command over ``brake_ramp``; the first commands
        from zero over ``engage_ramp``.
    joints : sequence of str
        Names for the messages.
    """

    monitor: LoopMonitor
    lower: FloatArray
    upper: FloatArray
    brake_kp: FloatArray
    brake_kd: FloatArray
    brake_ramp: float
    engage_ramp: float
    joints: Sequence[str]



def hardware_guard(cfg: Config, model: RobotModel, ref: ReferenceTable
                   ) -> tuple[Guard, list[str]]:
    """The :class:`Guard` of a hardware run of ``cfg`` along ``ref``, and the lines that
    state its latency budget and brake (:func:`ilc_ros.core.laws.design.latency_budget`)."""
    s = cfg.safety
    budget = latency_budget(cfg, model, ref)
    # The median over a second: instability needs the delay sustained over several of the
    # loop's oscillations (130 ms at these gains), and a sudden, lasting slowdown still
    # flips it within half a second; the nodes' work between phases (a learning update, a
    # homing plan) delays up to 250 ms of samples once (measured on the composed graph at
    # 200 Hz: 150-250 ms, by 8-90 ms), which a half-second median took for a slow loop.
    window = max(8, round(1.0 * cfg.trial.rate))
    return Guard(LoopMonitor(budget.bound, s.stall, window), model.lower, model.upper,
                 budget.brake_kp, budget.brake_kd, s.brake_ramp, s.engage_ramp,
                 list(cfg.robot.joints)), budget.lines
