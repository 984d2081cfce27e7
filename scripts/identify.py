#!/usr/bin/env python3
"""Identify the arm from a trial: inertias, armature, friction, a refined URDF. ``--help``."""

import sys

from ilc_ros.runner.identify import main

if __name__ == "__main__":
    sys.exit(main())
