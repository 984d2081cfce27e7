#!/usr/bin/env python3
"""Run an ILC experiment. See ``--help`` and the README.

One command on a fresh machine: run by any Python 3 that cannot import ilc_ros, this
script first creates the repository's ``.venv`` (``scripts/setup.sh``) when it is
missing, then runs itself again with ``.venv/bin/python``.
"""

import os
import subprocess
import sys
from pathlib import Path


def _reexec_in_venv() -> None:
    root = Path(__file__).resolve().parents[1]
    venv_python = root / ".venv" / "bin" / "python"
    if Path(sys.executable).resolve() == venv_python.resolve() and venv_python.exists():
        return  # already the venv's interpreter, without ilc_ros: let the import say so
    if not venv_python.exists():
        print("run_experiment.py: no .venv yet; running scripts/setup.sh first",
              file=sys.stderr, flush=True)
        if subprocess.call(["bash", str(root / "scripts" / "setup.sh")]) != 0:
            sys.exit("run_experiment.py: scripts/setup.sh failed")
    os.execv(str(venv_python), [str(venv_python), str(Path(__file__).resolve()),
                                *sys.argv[1:]])


try:
    from ilc_ros.runner.cli import main
except ImportError:
    _reexec_in_venv()
    from ilc_ros.runner.cli import main

if __name__ == "__main__":
    sys.exit(main())
