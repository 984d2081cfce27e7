"""Build every core object from one resolved configuration, and run trials without ROS.

:class:`Experiment` is the single place that turns a configuration into objects. The
offline runner loops :meth:`Experiment.run_trial`; the nodes build the same
``Experiment`` and use its parts (reference table, ID table, PD, law, plant) sample by
sample, which is why both give the same numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.config import Config
from ilc_ros.core.control.controllers import PDController, inverse_dynamics_table, mix
from ilc_ros.core.control.guard import hardware_guard
from ilc_ros.core.control.mixer import SOURCES, Mixer
from ilc_ros.core.control.safety import Envelope, check_reference
from ilc_ros.core.errors import IlcConfigError, IlcModelError, IlcShapeError
from ilc_ros.core.filters import QFilter
from ilc_ros.core.laws.learning import LearningLaw, LearningMonitor, PaperLaw, RobustLaw
from ilc_ros.core.metrics import max_abs_error, rmse
from ilc_ros.core.model.robot import RobotModel, resolve_package_uri
from ilc_ros.core.sim.plant import Disturbance, Friction, Plant, SensorModel
from ilc_ros.core.trajectory import (
    Knots,
    ReferenceTable,
    RunUp,
    SampledTrajectory,
    SineTrajectory,
    Trajectory,
)

__all__ = [
    "Experiment", "TrialData", "build_model", "build_trajectory", "build_plant", "build_pd",
    "id_table",
    "build_law", "build_monitor", "build_mixer",
]


def build_model(cfg: Config) -> RobotModel:
    """Nominal model from ``cfg.robot``; raises :class:`IlcConfigError` on a bad URDF."""
    r = cfg.robot
    try:
        path = resolve_package_uri(r.urdf, Path(cfg.config_dir))
        model = RobotModel.from_urdf(path, r.joints, r.gravity)
        _set_armature(model, r.armature)
        return model
    except IlcModelError as exc:
        if exc.about_joints:
            raise IlcConfigError("robot.joints", r.joints, str(exc)) from exc
        raise IlcConfigError("robot.urdf", r.urdf, str(exc)) from exc


def _set_armature(model: RobotModel, armature: FloatArray) -> None:
    """Give ``model`` the reflected rotor inertia (n,) [kg·m²]; Pinocchio's RNEA and ABA
    include it."""
    arm = np.zeros(model.model.nv)
    arm[model._idx] = armature
    model.model.armature = arm


def build_reference(cfg: Config, trajectory: Trajectory, n_samples: int
                    ) -> ReferenceTable:
    """The control-grid table of ``n_samples`` built from the knots, as every node builds it."""
    knots = Knots.sample(trajectory, (n_samples - 1) * cfg.period_ns, cfg.knot_ns)
    return ReferenceTable.from_knots(knots, n_samples, cfg.period_ns)


def build_trajectory(cfg: Config) -> Trajectory:
    """Desired trajectory from ``cfg.trajectory``, after ``trial.run_up`` if any."""
    tr = cfg.trajectory
    traj: Trajectory
    if tr.kind == "sine":
        traj = SineTrajectory(tr.amplitude, tr.omega, tr.phase, tr.offset)
    else:
        path = Path(tr.file)
        if not path.is_absolute():
            path = Path(cfg.config_dir) / path
        lam = None if tr.smoothing < 0 else tr.smoothing
        traj = SampledTrajectory.from_csv(path, cfg.robot.joints, lam)
    run_up = cfg.trial.run_up
    return RunUp(traj, run_up) if run_up > 0 else traj


def id_table(cfg: Config, model: RobotModel, ref: ReferenceTable) -> FloatArray:
    """Eq. 4 on ``ref``'s grid with the friction ``robot.*`` assumes, (N, n) [N·m]."""
    r = cfg.robot
    return inverse_dynamics_table(model, ref, r.viscous,
                                  r.coulomb, r.coulomb_velocity)


def build_plant(cfg: Config, nominal: RobotModel, period: float) -> Plant:
    """The simulated arm of ``cfg.plant``, built on a copy of ``nominal`` (or of
    ``plant.urdf``'s model when that is set)."""
    p = cfg.plant
    if p.urdf:
        try:
            path = resolve_package_uri(p.urdf, Path(cfg.config_dir))
            nominal = RobotModel.from_urdf(path, cfg.robot.joints, cfg.robot.gravity)
        except IlcModelError as exc:
            raise IlcConfigError("plant.urdf", p.urdf, str(exc)) from exc
    true = nominal.scaled(p.mass_scale, p.inertia_scale)
    try:
        true = true.with_payload(p.payload_mass, p.payload_frame, p.payload_com)
    except IlcModelError as exc:
        raise IlcConfigError("plant.payload_frame", p.payload_frame, str(exc)) from exc
    # Pinocchio's ABA includes the armature: the gearbox's reflected rotor inertia. Always
    # the plant's own, never the copy of what the nominal model assumes (robot.armature).
    _set_armature(true, p.armature)
    return Plant(
        true,
        period,
        p.substeps,
        p.integrator,
        cfg.robot.effort_limit,
        Friction(p.viscous, p.coulomb, p.coulomb_velocity),
        SensorModel(p.sensor_resolution, p.sensor_noise, p.velocity_resolution,
                    p.velocity_noise),
        Disturbance(p.disturbance_amplitude, p.disturbance_omega,
                    p.noise_torque_std, p.noise_torque_cutoff),
        seed=cfg.seed,
    )


def build_pd(cfg: Config) -> PDController:
    """The PD feedback of ``cfg.controller``."""
    c = cfg.controller
    return PDController(c.kp, c.kd, c.velocity,
                        c.velocity_cutoff)


def build_law(cfg: Config) -> LearningLaw:
    """The learning law of ``cfg.learning`` at the rate ``cfg.trial.rate``.

    The model law needs the whole configuration (robot, controller, trajectory, design):
    it builds its reference for a trial's length exactly as the nodes do.
    """
    lc = cfg.learning
    limit = lc.feedforward_limit
    rate = cfg.trial.rate
    if lc.law == "paper":
        return PaperLaw(lc.gamma, limit)
    if lc.law == "robust":
        return RobustLaw(lc.gamma, QFilter(lc.q_cutoff, rate, lc.q_order), limit)
    from ilc_ros.core.laws.design import model_law

    traj = build_trajectory(cfg)
    return model_law(cfg, build_model(cfg), lambda n: build_reference(cfg, traj, n))


def build_envelope(cfg: Config, model: RobotModel) -> Envelope:
    """The trial's safety envelope from ``safety.*`` and the model's joint limits."""
    sc = cfg.safety
    return Envelope(model.lower, model.upper, sc.limit_margin,
                    np.asarray(sc.max_tracking_error, dtype=np.float64))


def build_monitor(cfg: Config) -> LearningMonitor:
    """The learning monitor of ``cfg.learning``."""
    lc = cfg.learning
    return LearningMonitor(lc.monitor, lc.monitor_tolerance, lc.monitor_patience)


@dataclass
class TrialData:
    """Everything one trial produced, on its time grid.

    Attributes
    ----------
    q : (N, n) ndarray [rad]
        True joint positions at the samples (the plant's state).
    q_meas : (N, n) ndarray [rad]
        What the sensor reported.
    tau_id, tau_fb, tau_ilc, tau_cmd : (N, n) ndarray [N·m]
        The three parts and the saturated sum actually commanded.
    rmse, max_error : (n,) ndarray [rad]
        Of ``q`` against the reference, over the samples run after the run-up.
    aborted : str or None
        Why the safety envelope aborted the trial; None when it ran to the end.
    samples : int
        Samples run: N, or the aborting sample's index + 1. Rows past it are NaN.
    """

    q: FloatArray
    q_meas: FloatArray
    tau_id: FloatArray
    tau_fb: FloatArray
    tau_ilc: FloatArray
    tau_cmd: FloatArray
    rmse: FloatArray
    max_error: FloatArray
    aborted: str | None = None
    samples: int = 0


class Experiment:
    """All core objects of one configuration.

    Parameters
    ----------
    cfg : dict
        Output of :func:`ilc_ros.core.config.schema.validate_config`.
    duration : float or None [s]
        Override of ``trial.duration``.
    model : RobotModel or None
        The nominal model of ``cfg.robot`` when the caller has it built already (a
        sweep worker's cache: the URDF is parsed once per worker, not per point); it is
        only read, never changed. None builds it.

    Attributes
    ----------
    model : RobotModel
        Nominal model (used by the inverse dynamics).
    period_ns : int
        Control period in integer nanoseconds; sample ``i`` is at ``i * period_ns``.
    n_samples : int
        Samples per trial, ``round((run_up + duration) * rate)`` (``trial.run_up``).
    scored_from : int
        First sample of the trial's figures, ``round(run_up * rate)``: the run-up is run
        and learned, and scored apart (0 without one).
    ref : ReferenceTable
    tau_id : (N, n) ndarray [N·m]
    """

    def __init__(self, cfg: Config, duration: float | None = None,
                 model: RobotModel | None = None) -> None:
        self.cfg = cfg
        tr = cfg.trial
        self.duration = float(tr.duration if duration is None else duration)
        if not self.duration > 0:
            raise IlcConfigError("trial.duration", self.duration, "must be > 0 s")
        self.rate = tr.rate
        self.period_ns, self.period = cfg.period_ns, cfg.period
        # The run-up (trial.run_up) comes before the trajectory's t = 0: it is run and learned,
        # and left out of the trial's figures, which are eq. 33's. It ends on a sample, so
        # that the figures begin exactly where the trajectory does.
        run_up = tr.run_up
        if abs(run_up * self.rate - round(run_up * self.rate)) > 1e-6:
            raise IlcConfigError("trial.run_up", run_up, "must be a whole number of control "
                                 f"periods (1 / trial.rate = {1 / self.rate:g} s)")
        self.n_samples, self.scored_from = cfg.samples(self.duration)
        if self.n_samples - self.scored_from < 2:
            raise IlcConfigError("trial.duration", self.duration, "gives fewer than 2 samples")
        self.model = build_model(cfg) if model is None else model
        self.joints = list(cfg.robot.joints)
        self.n = self.model.n
        self.effort_limit = cfg.robot.effort_limit
        self.trajectory = build_trajectory(cfg)
        # The reference travels as knots (see Knots); offline builds its table from the
        # same knots the nodes receive, so both hold the same numbers.
        self.knots = Knots.sample(self.trajectory, (self.n_samples - 1) * self.period_ns,
                                  cfg.knot_ns)
        self.ref = ReferenceTable.from_knots(self.knots, self.n_samples, self.period_ns)
        # whether a configuration is valid must not depend on the trial length
        check_reference(cfg, self.joints, self.model.lower, self.model.upper,
                        self.trajectory, self.ref.q, self.rate)
        self.tau_id = id_table(cfg, self.model, self.ref)

    # -- factories shared with the nodes ----------------------------------------------------
    def make_envelope(self) -> Envelope:
        """The safety envelope every trial is checked against."""
        return build_envelope(self.cfg, self.model)

    def make_pd(self) -> PDController:
        """The PD feedback of ``cfg.controller``."""
        return build_pd(self.cfg)

    def make_law(self) -> LearningLaw:
        """The learning law of ``cfg.learning``."""
        return build_law(self.cfg)

    def make_monitor(self) -> LearningMonitor:
        """The learning monitor of ``cfg.learning``."""
        return build_monitor(self.cfg)

    def make_plant(self) -> Plant:
        """The simulated arm of ``cfg.plant``."""
        return build_plant(self.cfg, self.model, self.period)

    def zero_memory(self) -> FloatArray:
        """``tau_ilc[-1] = 0`` on the trial grid, (N, n) [N·m]."""
        return np.zeros((self.n_samples, self.n))

    def sample_time(self, i: int) -> float:
        """Time of sample ``i`` [s], formed from integer nanoseconds as a node does."""
        return (i * self.period_ns) * 1e-9

    # -- the offline trial --------------------------------------------------------------------
    def run_trial(
        self, tau_ilc: FloatArray, trial: int, plant: Plant, pd: PDController,
        envelope: Envelope | None = None,
    ) -> TrialData:
        """Run one trial with learned feedforward ``tau_ilc`` (N, n) [N·m], no ROS.

        Per sample: measure, PD, mix (eq. 3 with saturation), step the plant with the
        command held over the period. This is the order the node graph runs in, through
        the same calls (:meth:`Plant.measure`, :meth:`PDController.command`, :func:`mix`,
        :meth:`Plant.step`), so both give bit-identical numbers. With ``envelope``, a
        measured sample outside it ends the trial there (no command for it), as the PD
        node's check ends a lockstep trial.

        Raises
        ------
        IlcShapeError
            If ``tau_ilc`` is not (N, n).
        """
        ref, n_s = self.ref, self.n_samples
        memory = np.asarray(tau_ilc, dtype=np.float64)
        if memory.shape != (n_s, self.n):
            raise IlcShapeError(f"tau_ilc: expected shape ({n_s}, {self.n}), got {memory.shape}")
        q_log = np.full((n_s, self.n), np.nan)
        qm_log = np.full((n_s, self.n), np.nan)
        fb_log = np.full((n_s, self.n), np.nan)
        cmd_log = np.full((n_s, self.n), np.nan)
        check = envelope.check if envelope is not None else None
        aborted: str | None = None
        done = n_s
        plant.reset(ref.q[0], ref.qd[0], trial)
        pd.reset(ref.qd[0])
        limit = self.effort_limit
        # Hot loop: bound methods and row iterators instead of attribute and index
        # look-ups; the time is formed exactly as sample_time() does.
        measure, command, step = plant.measure, pd.command, plant.step
        period_ns = self.period_ns
        rows = zip(ref.q, ref.qd, memory, self.tau_id, strict=True)
        for i, (q_des, v_des, ilc_i, id_i) in enumerate(rows):
            q_m, v_m = measure()
            q_log[i] = plant.q
            qm_log[i] = q_m
            if check is not None and (aborted := check(q_des, q_m)) is not None:
                aborted, done = f"sample {i}: {aborted}", i + 1
                break
            tau_pd = command(q_des, v_des, q_m, v_m, (i * period_ns) * 1e-9)
            tau = mix(ilc_i, id_i, tau_pd, limit)
            fb_log[i] = tau_pd
            cmd_log[i] = tau
            step(tau)
        s = self.scored_from if done > self.scored_from else 0  # (an abort in the run-up)
        return TrialData(q_log, qm_log, self.tau_id, fb_log, memory, cmd_log,
                         rmse(ref.q[s:done], q_log[s:done]),
                         max_abs_error(ref.q[s:done], q_log[s:done]), aborted, done)


def build_mixer(cfg: Config, model: RobotModel, hardware: bool,
                names: Sequence[str] = SOURCES) -> tuple[Mixer, list[str]]:
    """The mixer of ``cfg`` (``robot``, ``safety``; on ``hardware`` with its :class:`Guard`
    along the trial's reference), and the lines that state the guard's budget."""
    s = cfg.safety
    guard, lines = hardware_guard(cfg, model, Experiment(cfg, model=model).ref) \
        if hardware else (None, [])
    return Mixer(cfg.robot.effort_limit, s.hold_kp,
                 s.hold_kd, model.gravity, s.watchdog_timeout,
                 hold_off_trial=hardware, names=names, guard=guard), lines
