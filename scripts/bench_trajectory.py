#!/usr/bin/env python3
"""Learning through a JointTrajectoryController, in simulated time: the stand-in variants.

    scripts/bench_trajectory.py [--duration S] [--iterations N] [--no-ruw]
                                [--set SECTION.KEY=VALUE]

Runs config/hardware_trajectory.yaml's trials against the stand-in JTC arms of
``ilc_ros.testing.standin_jtc`` through the core's sequencer (``ilc_ros.testing.jtc_offline``,
no ROS), and prints each trial's RMSE and the worst joint's ratio of trial 0 to the best
later trial and to the last, beside the encoder's floor (1.534 mrad / sqrt(12)). The arms
model the controller manager's read-update-write cycle (``--no-ruw``: commands act at
once); with ``--set hardware.command_interfaces=[position,effort]`` they take effort too.
"""

from __future__ import annotations

import argparse
import sys

import _bench
from _bench import ROOT, Clocks

VARIANTS = {
    "A (defaults)": {},
    "B (stiffer, heavier, no profile)": dict(kp=40, ki=80, kd=0.8, profile_ms=0, payload=0.12,
                                             viscous=0.35, coulomb=0.1, armature=0.02,
                                             mass_scale=1.3),
    "C (soft PD, no integral, 150 g, 40 ms profile)": dict(kp=12, ki=0, kd=0.3, payload=0.15,
                                                           coulomb=0.1, profile_ms=40),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--no-ruw", dest="ruw", action="store_false")
    a = ap.parse_args()
    import numpy as np
    from ilc_ros.core.config.schema import load_config
    from ilc_ros.testing.jtc_offline import run_offline
    from ilc_ros.testing.standin_jtc import Variant

    cfg = load_config(ROOT / "config" / "hardware_trajectory.yaml", a.sets).replace(
        trial={"duration": a.duration, "iterations": a.iterations})
    print(_bench.machine_line())
    effort = "effort" in cfg.hardware.command_interfaces
    print(f"encoder floor {1.5339808 / np.sqrt(12):.3f} mrad per joint")
    for name, kw in VARIANTS.items():
        with Clocks() as c:
            res, arm, _ = run_offline(cfg, Variant(**kw, effort=effort, ruw=a.ruw))
        worst = np.array([r.rmse.max() for r in res])
        print(f"{name}: {c.wall:.1f} s, {len(arm.rejected)} rejected")
        for r in res:
            print(f"  trial {r.index}: {np.round(r.rmse * 1e3, 2)} mrad  {r.status}")
        print(f"  worst joint {worst[0] * 1e3:.2f} -> {worst[1:].min() * 1e3:.2f} mrad: "
              f"{worst[0] / worst[1:].min():.1f}x (last {worst[0] / worst[-1]:.1f}x); "
              f"design {res[0].extra.get('design', {})}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
