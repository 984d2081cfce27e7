#!/usr/bin/env python3
"""Run an ILC experiment. See ``--help`` and the README."""

import sys

from ilc_ros.runner.cli import main

if __name__ == "__main__":
    sys.exit(main())
