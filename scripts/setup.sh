#!/usr/bin/env bash
# Create .venv/ at the repository root with Python 3.12 and install ilc_ros and every
# dependency into it. Safe to re-run. Usage: scripts/setup.sh
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

find_python312() {
  local c
  for c in "${PYTHON:-}" python3.12 "$HOME"/.pyenv/versions/3.12*/bin/python3.12 \
           /root/.pyenv/versions/3.12*/bin/python3.12 /usr/local/bin/python3.12 \
           /usr/bin/python3.12; do
    [ -n "$c" ] || continue
    if command -v "$c" >/dev/null 2>&1 && \
       "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' 2>/dev/null; then
      command -v "$c"; return 0
    fi
  done
  return 1
}

if ! py="$(find_python312)"; then
  cat >&2 <<'MSG'
setup.sh: Python 3.12 not found.
  The ROS 2 Jazzy wheels (ros-jazzy-rclpy) are built for CPython 3.12 only.
  Install it and re-run, or point PYTHON at it:
    pyenv install 3.12            # then: scripts/setup.sh
    apt-get install python3.12 python3.12-venv
    PYTHON=/path/to/python3.12 scripts/setup.sh
MSG
  exit 1
fi
echo "setup.sh: using $py ($("$py" --version))"

if [ ! -x .venv/bin/python ] || \
   ! .venv/bin/python -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))'; then
  rm -rf .venv
  "$py" -m venv .venv
fi
pip=(.venv/bin/python -m pip --disable-pip-version-check -q)
"${pip[@]}" install --upgrade pip 2> >(grep -v "is ignored" >&2)
"${pip[@]}" install -r requirements.txt 2> >(grep -v "is ignored" >&2)
# pip builds in the tree: a stale ilc_ros/build/ would carry deleted modules into .venv.
rm -rf ilc_ros/build
# Non-editable on purpose: `pip install -e` fails with setuptools >= 80 because of
# setup.cfg's [develop] script_dir, which colcon needs (colcon-core#696).
"${pip[@]}" install --no-deps --force-reinstall ./ilc_ros 2> >(grep -v "is ignored" >&2)
.venv/bin/python - <<'PY'
import rclpy, pinocchio, scipy, rosbags, mcap, ilc_ros
from rclpy.executors import SingleThreadedExecutor  # noqa: F401  (RMW loads)
print(f"setup.sh: ok: ilc_ros {ilc_ros.__version__}, pinocchio {pinocchio.__version__}")
PY
