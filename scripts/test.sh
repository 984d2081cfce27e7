#!/usr/bin/env bash
# Lint, type-check and test with .venv. Creates .venv first (scripts/setup.sh) when it is
# missing, so on a fresh clone this is the one command.
#   scripts/test.sh             everything (ruff, mypy: the package, strict on the core; pytest)
#   scripts/test.sh --fast      the fast tier: pytest -m "not slow" (a few minutes)
#   scripts/test.sh ARGS        other arguments go to pytest, e.g. -k offline -x
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
py=.venv/bin/python
if [ ! -x "$py" ]; then
  echo "test.sh: no .venv yet; running scripts/setup.sh first" >&2
  bash scripts/setup.sh
fi
args=()
for a in "$@"; do
  if [ "$a" = "--fast" ]; then args+=(-m "not slow"); else args+=("$a"); fi
done
# pip builds in the tree: a stale ilc_ros/build/ would carry deleted modules into .venv.
rm -rf ilc_ros/build
# Tests run the installed package: reinstall it so they see this checkout's code.
"$py" -m pip --disable-pip-version-check -q install --no-deps --force-reinstall ./ilc_ros \
  2> >(grep -v "is ignored" >&2)
echo "== ruff"
.venv/bin/ruff check .
echo "== mypy (the package; strict on the core)"
.venv/bin/mypy ilc_ros/ilc_ros
.venv/bin/mypy --strict ilc_ros/ilc_ros/core
echo "== pytest"
exec "$py" -m pytest -ra ${args[@]+"${args[@]}"}
