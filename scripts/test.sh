#!/usr/bin/env bash
# Run the whole test suite with .venv (lint, types, then pytest). Extra arguments go to
# pytest, e.g. scripts/test.sh -k offline -x
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
py=.venv/bin/python
[ -x "$py" ] || { echo "test.sh: no .venv; run scripts/setup.sh first" >&2; exit 1; }
# Tests run the installed package: reinstall it so they see this checkout's code.
"$py" -m pip --disable-pip-version-check -q install --no-deps --force-reinstall ./ilc_ros \
  2> >(grep -v "is ignored" >&2)
echo "== ruff"
.venv/bin/ruff check .
echo "== mypy (core)"
.venv/bin/mypy ilc_ros/ilc_ros/core
echo "== pytest"
exec "$py" -m pytest -ra "$@"
