"""Identify the arm from a recorded trial (``ilc_identify``): a refined model to run with.

``ilc_identify RUN_DIR [--trial K]`` reads ``/joint_states`` and ``/ilc/effort/total``
from a trial's bag (a real arm's run, or a simulated one); ``ilc_identify --config C
[--set KEY=VALUE ...]`` runs trial 0 of ``C`` offline on its simulated plant instead. It
fits the bodies' inertial parameters, the armature and the friction
(:mod:`ilc_ros.core.model.identify`), prints them against the URDF's, and writes to ``--out``
(default ``RUN_DIR/identified``):

- ``identified.urdf``: the URDF with each moving link's identified inertial;
- ``config.yaml``: the run's configuration with ``robot.urdf`` set to it and
  ``robot.armature`` to the identified armature, so that the inverse dynamics, the model
  law and the design check all use the refined model;
- ``identification.json``: every parameter, nominal and identified, and the residuals;
- ``identification.png``: per joint, the measured effort against both models' torque.

Exit codes of :func:`main`: 0 success, 1 no usable data or no consistent fit, 2 bad
arguments.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml
from matplotlib.figure import Figure

from ilc_ros.core.config import Config
from ilc_ros.core.config.schema import load_config, validate_config
from ilc_ros.core.config.yaml_doc import config_to_yaml
from ilc_ros.core.errors import IlcError, error_line, exit_code
from ilc_ros.core.model.identify import PARAMETER_NAMES, Identification, identify
from ilc_ros.core.model.robot import resolve_package_uri
from ilc_ros.core.model.urdf_inertia import BodyParts, body_parts, write_urdf
from ilc_ros.core.sim.experiment import Experiment, build_model
from ilc_ros.recording import BagError, list_trial_bags, read_trial_bag, trial_index_of
from ilc_ros.recording.bag import OpenBag
from ilc_ros.recording.summary import atomic_write_bytes
from ilc_ros.transport import topics as tp

__all__ = ["main", "trial_data", "offline_data", "write_outputs", "table"]


def trial_data(run_dir: Path, trial: int) -> tuple[Config, np.ndarray, np.ndarray,
                                                    float]:
    """Config, measured q (N, n) [rad], applied effort (N, n) [N·m] and rate [Hz] of a bag.

    Raises
    ------
    BagError
        No such trial, or its bag holds no efforts.
    """
    bags = {trial_index_of(p): p for p in list_trial_bags(run_dir)}
    if trial not in bags:
        raise BagError(f"no bag of trial {trial} in {run_dir / 'bags'} "
                       f"(trials there: {sorted(k for k in bags if k is not None)})")
    rec = read_trial_bag(bags[trial], topics={tp.JOINT_STATES, tp.EFFORT_TOTAL, tp.EFFORT_ID,
                                             tp.EFFORT_FB, tp.EFFORT_ILC})
    cfg = validate_config(rec.config)  # (the record holds its config_dir)
    q, tau = rec.q_meas, rec.tau_total
    if tau is None:  # older bags: the mixer's sum, saturated as the mixer does
        lim = cfg.robot.effort_limit
        tau = np.clip(rec.tau_id + rec.tau_fb + rec.tau_ilc, -lim, lim)
    if np.isnan(q[:, 0]).mean() > 0.5:
        # a real arm's own stamps, off the grid: everything interpolated onto it
        parts = (tp.EFFORT_ID, tp.EFFORT_FB, tp.EFFORT_ILC)
        bag = OpenBag(bags[trial], {tp.JOINT_STATES, tp.EFFORT_TOTAL, *parts})
        q = bag.resampled(tp.JOINT_STATES)
        if rec.message_counts.get(tp.EFFORT_TOTAL, 0):
            tau = bag.resampled(tp.EFFORT_TOTAL, "effort")
        else:
            lim = cfg.robot.effort_limit
            tau = np.clip(sum(bag.resampled(t, "effort") for t in parts), -lim, lim)
    order = [rec.joints.index(j) for j in cfg.robot.joints]
    return cfg, q[:, order], tau[:, order], 1e9 / rec.period_ns


def offline_data(cfg: Config) -> tuple[np.ndarray, np.ndarray, float]:
    """Trial 0 of ``cfg`` run offline: measured q (N, n) [rad], effort (N, n), rate [Hz]."""
    exp = Experiment(cfg)
    data = exp.run_trial(exp.zero_memory(), 0, exp.make_plant(), exp.make_pd(),
                         exp.make_envelope())
    if data.aborted is not None:
        raise IlcError(f"trial 0 aborted: {data.aborted}")
    return data.q_meas, data.tau_cmd, cfg.trial.rate


def table(ident: Identification) -> str:
    """The identified parameters against the URDF's and the configured ones, as printed."""
    lines = [f"{'body of':8s} {'mass [kg]':>19s} {'x point mass':>13s} "
             f"{'x rot. inertia':>15s}   {'centre of mass [m]':>26s}"]
    for b, name in enumerate(ident.bodies):
        m0, m1 = ident.nominal[b, 0], ident.identified[b, 0]
        com = ident.identified[b, 1:4] / m1
        lines.append(f"{name:8s} {m0:9.4f} {m1:9.4f} {ident.mass_scale[b]:13.3f} "
                     f"{ident.inertia_scale[b]:15.3f}   "
                     + " ".join(f"{c:8.4f}" for c in com))
    m0, m1 = ident.total_mass()
    lines.append(f"{'total':8s} {m0:9.4f} {m1:9.4f}   (payload {ident.payload:.4f} kg)")
    lines.append(f"{'joint':8s} {'armature [kg·m²]':>23s} {'viscous':>9s} {'Coulomb':>9s} "
                 f"{'effort residual RMS [N·m]':>27s}")
    lines.append(f"{'':8s} {'config':>11s} {'fit':>11s} {'[N·m·s]':>9s} {'[N·m]':>9s} "
                 f"{'URDF':>13s} {'identified':>13s}")
    for j, name in enumerate(ident.joints):
        lines.append(f"{name:8s} {ident.armature_nominal[j]:11.5f} {ident.armature[j]:11.5f} "
                     f"{ident.viscous[j]:9.4f} {ident.coulomb[j]:9.4f} "
                     f"{ident.residual_nominal[j]:13.4f} {ident.residual[j]:13.4f}")
    total = ident.mass_scale.size * 2 + 1 + 3 * len(ident.joints)
    lines.append(f"{ident.samples} samples; {ident.rank} of {total} parameters excited "
                 "(the rest stay at the URDF's and the config's values)")
    return "\n".join(lines)


def _figure(ident: Identification) -> bytes:
    n = len(ident.joints)
    fig = Figure(figsize=(10, 2.2 * n), layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for j, ax in enumerate(axes):
        ax.plot(ident.t, ident.tau[:, j], "k", lw=1.2, label="applied (filtered)")
        ax.plot(ident.t, ident.tau_nominal[:, j], "C0", lw=0.9,
                label=f"URDF model ({ident.residual_nominal[j]:.3f} N·m RMS off)")
        ax.plot(ident.t, ident.tau_identified[:, j], "C3--", lw=0.9,
                label=f"identified ({ident.residual[j]:.3f} N·m RMS off)")
        ax.set_ylabel(f"{ident.joints[j]} [N·m]")
        ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def urdf_of(cfg: Config) -> Path:
    """The configuration's URDF file."""
    return resolve_package_uri(cfg.robot.urdf, Path(cfg.config_dir))


def write_outputs(out: Path, cfg: Config, ident: Identification,
                  parts: list[BodyParts], payload_link: str | None,
                  coulomb_velocity: float) -> Path:
    """Write the four files of the module's docstring; returns the new ``config.yaml``.

    The configuration written is ``cfg`` as resolved (every key), with the refined model.
    """
    out.mkdir(parents=True, exist_ok=True)
    src = urdf_of(cfg)
    write_urdf(src, out / "identified.urdf", parts, ident.mass_scale, ident.inertia_scale,
               ident.payload, payload_link)
    doc = config_to_yaml(cfg)
    doc["robot"].update(urdf="identified.urdf", armature=[float(x) for x in ident.armature],
                        viscous=[float(x) for x in ident.viscous],
                        coulomb=[float(x) for x in ident.coulomb],
                        coulomb_velocity=float(coulomb_velocity))
    # the friction identified is the gearbox's too: none is left for the law to assume
    doc["design"]["friction_min"] = [0.0] * len(ident.joints)
    if not doc["plant"]["urdf"]:  # a simulated arm stays the arm it was
        doc["plant"]["urdf"] = str(src)
    doc["name"] = f"{cfg.name}-identified"
    build_model(validate_config(doc, out))  # the file written must load
    config = out / "config.yaml"
    atomic_write_bytes(config, yaml.safe_dump(doc, sort_keys=False).encode())
    rows = {"joints": list(ident.joints), "bodies": list(ident.bodies),
            "parameters": list(PARAMETER_NAMES),
            "nominal": ident.nominal.tolist(), "identified": ident.identified.tolist(),
            "mass_scale": ident.mass_scale.tolist(),
            "inertia_scale": ident.inertia_scale.tolist(), "payload": ident.payload,
            "payload_link": payload_link,
            "armature_nominal": ident.armature_nominal.tolist(),
            "armature": ident.armature.tolist(), "viscous": ident.viscous.tolist(),
            "coulomb": ident.coulomb.tolist(),
            "residual_nominal": ident.residual_nominal.tolist(),
            "residual": ident.residual.tolist(), "rank": ident.rank,
            "samples": ident.samples,
            "units": "kg, kg·m, kg·m², kg·m², N·m·s/rad, N·m, N·m"}
    atomic_write_bytes(out / "identification.json", json.dumps(rows, indent=1).encode())
    atomic_write_bytes(out / "identification.png", _figure(ident))
    return config


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ilc_identify", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", nargs="?", type=Path, help="a run directory with bags/")
    p.add_argument("--trial", type=int, default=0, help="which trial's bag (default 0)")
    p.add_argument("--config", type=Path, help="instead of a run: trial 0 of this config, "
                   "offline, on its simulated plant")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="with --config: override a key")
    p.add_argument("--out", type=Path, help="output directory (default RUN_DIR/identified)")
    p.add_argument("--cutoff", type=float, default=5.0,
                   help="low-pass before differentiating [Hz] (default 5)")
    p.add_argument("--prior", type=float, default=1e-3,
                   help="weight of the URDF prior [N·m] (default 1e-3)")
    p.add_argument("--payload-link", default=None,
                   help="link whose origin may carry a payload (default: the config's "
                   "plant.payload_frame); 'none': no payload")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ilc_identify``; see the module docstring."""
    p = _parser()
    args = p.parse_args(argv)
    if (args.run_dir is None) == (args.config is None):
        p.print_usage(sys.stderr)
        print("ilc_identify: error: give a RUN_DIR or --config, not both", file=sys.stderr)
        return 2
    if args.config is not None and args.out is None:
        print("ilc_identify: error: --config needs --out", file=sys.stderr)
        return 2
    try:
        if args.config is not None:
            cfg = load_config(args.config, args.overrides)
            q, tau, rate = offline_data(cfg)
            source = f"trial 0 of {args.config}, offline"
        else:
            cfg, q, tau, rate = trial_data(args.run_dir, args.trial)
            source = f"trial {args.trial} of {args.run_dir}"
        link = args.payload_link or cfg.plant.payload_frame
        link = None if link == "none" else link
        parts = body_parts(urdf_of(cfg), cfg.robot.joints)
        vc = cfg.robot.coulomb_velocity
        ident = identify(build_model(cfg), q, tau, rate, cutoff_hz=args.cutoff,
                         prior=args.prior, coulomb_velocity=vc,
                         payload_frame=link,
                         parts={p.joint: (p.point, p.rotational) for p in parts})
        out = args.out or args.run_dir / "identified"
        config = write_outputs(out, cfg, ident, parts, link, vc)
    except (IlcError, OSError) as exc:  # (a BagError is an IlcError)
        print(f"ilc_identify: {error_line(exc)}", file=sys.stderr)
        return exit_code(exc)
    print(f"identified from {source} at {rate:g} Hz")
    print(table(ident))
    print(f"wrote {out}/identified.urdf, identification.json, identification.png")
    print(f"run with it: scripts/run_experiment.py --config {config}")
    return 0
