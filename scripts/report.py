#!/usr/bin/env python3
"""Report of a run: RMSE per trial from its bags, Table 2, Fig. 3 and 4. See ``--help``."""

import sys

from ilc_ros.report.run_report import main

if __name__ == "__main__":
    sys.exit(main())
