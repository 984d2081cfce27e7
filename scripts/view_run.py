#!/usr/bin/env python3
"""Serve a finished (or interrupted) run's bags to Foxglove, with playback control.

Usage: ``.venv/bin/python scripts/view_run.py RUN_DIR [--address 127.0.0.1:8765]
[--speed 1] [--play]``

Open Foxglove, connect to ``ws://127.0.0.1:8765`` and import the layout
``foxglove/ilc_ros.json``. The player's controls (play, pause, seek, speed) drive the
playback; trials follow each other on the run's clock. Needs no ROS graph: the bags are
read, q_d, the tracking error and the arm's transforms are derived as the live view
(``run_experiment.py --live``) derives them. Ctrl-C stops it.
"""

from __future__ import annotations

import sys

from ilc_ros.live.view_run import main

if __name__ == "__main__":
    sys.exit(main())
