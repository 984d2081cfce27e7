#!/usr/bin/env python3
"""Export a trajectory-interface run's learned trial as JointTrajectory YAML and CSV.

    scripts/export_trajectory.py RUN_DIR [--trial K] [--out DIR]

Default trial: the best one (smallest worst-joint RMSE, not aborted). Writes
``RUN_DIR/export/trial_XXXX.yaml`` (``ros2 topic pub`` takes it) and ``.csv``.
Exit codes: 0 written, 1 no such trial or no trajectory in its bag, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="export_trajectory.py", description=__doc__.split("\n")[0])
    ap.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    ap.add_argument("--trial", type=int, default=None, metavar="K",
                    help="trial index (default: the best trial)")
    ap.add_argument("--out", type=Path, default=None, metavar="DIR",
                    help="output directory (default RUN_DIR/export)")
    ap.add_argument("--lead-in", type=float, default=3.0, metavar="S",
                    help="YAML: delay every point this long; the JTC moves the arm from "
                         "where it is to the first point meanwhile (default 3 s)")
    a = ap.parse_args(argv)
    if not a.run_dir.is_dir():
        print(f"error: RUN_DIR {a.run_dir} is not a directory", file=sys.stderr)
        return 2
    if not a.lead_in >= 0:
        print(f"error: --lead-in must be >= 0 s, got {a.lead_in}", file=sys.stderr)
        return 2
    if a.trial is not None and a.trial < 0:
        print(f"error: --trial must be >= 0, got {a.trial}", file=sys.stderr)
        return 2
    from ilc_ros.recording.export import export_trial
    from ilc_ros.recording.layout import BagError

    try:
        y, c, topic = export_trial(a.run_dir, a.trial, a.out, a.lead_in)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {y} and {c}\nreplay it without ilc_ros:\n  ros2 topic pub --once {topic} "
          f"trajectory_msgs/msg/JointTrajectory \"$(cat {y})\"")
    return 0


if __name__ == "__main__":
    sys.exit(main())
