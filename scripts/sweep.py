#!/usr/bin/env python3
"""Sweep or search configuration keys of offline ILC experiments on Dask. See ``--help``."""

import sys

from ilc_ros.sweep.cli import main

if __name__ == "__main__":
    sys.exit(main())
