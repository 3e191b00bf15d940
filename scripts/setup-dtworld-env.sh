#!/usr/bin/env bash
# Builds the duckietown-world oracle environment (.venv-dtworld) used by
# bench/duckietown_world_agreement.py and tests/unit/test_lane_geometry.py.
# duckietown-world-daffy only installs on Python 3.8, so it lives apart from .venv.
# Usage: scripts/setup-dtworld-env.sh [python3.8]   (default: pyenv's 3.8, else python3.8 on PATH)
set -euo pipefail
cd "$(dirname "$0")/.."
PY38="${1:-}"
if [ -z "$PY38" ]; then
    if [ -x /root/.pyenv/versions/3.8.18/bin/python3.8 ]; then
        PY38=/root/.pyenv/versions/3.8.18/bin/python3.8
    elif command -v pyenv >/dev/null && pyenv prefix 3.8 >/dev/null 2>&1; then
        PY38="$(pyenv prefix 3.8)/bin/python3.8"
    else
        PY38="$(command -v python3.8 || true)"
    fi
fi
if [ -z "$PY38" ] || ! "$PY38" -c 'import sys; assert sys.version_info[:2] == (3, 8)' 2>/dev/null; then
    echo "setup-dtworld-env: needs a Python 3.8 interpreter (pass its path as the first argument)" >&2
    exit 2
fi
VENV=.venv-dtworld
[ -x "$VENV/bin/python" ] || "$PY38" -m venv "$VENV"
"$VENV/bin/python" -m pip install --quiet --upgrade 'pip<25' 'setuptools<70' wheel
"$VENV/bin/python" -m pip install 'duckietown-world-daffy>=6.2,<7'
"$VENV/bin/python" -c 'import duckietown_world; print("duckietown-world", duckietown_world.__version__)'
