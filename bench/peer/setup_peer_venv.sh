#!/usr/bin/env bash
# Idempotent setup of the peer venv used to measure Gymnasium-Robotics'
# Shadow hand block env (needs mujoco 3.x; the project venv has mujoco 4).
# Creates <repo>/.venv-peer if missing or broken, installs pinned packages,
# and prints the venv's python path on the last line of stdout.
set -euo pipefail

REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
VENV="${PEER_VENV:-$REPO_ROOT/.venv-peer}"
PY="$VENV/bin/python"
PYTHON_BIN="${PYTHON:-python3}"

# Pins (tested together on CPython 3.11, linux x86_64).
PINS=(
  "mujoco==3.3.7"
  "gymnasium-robotics==1.4.2"
  "gymnasium==1.4.0"
)

check() {
  "$PY" - <<'PY' >/dev/null 2>&1
import importlib.metadata as md, sys
want = {"mujoco": "3.3.7", "gymnasium-robotics": "1.4.2", "gymnasium": "1.4.0"}
for k, v in want.items():
    if md.version(k) != v:
        sys.exit(1)
import mujoco, gymnasium, gymnasium_robotics  # noqa: F401
PY
}

if [ -x "$PY" ] && check; then
  echo "$PY"
  exit 0
fi

# Missing or broken: (re)create.
if [ ! -x "$PY" ] || ! "$PY" -c "import sys" >/dev/null 2>&1; then
  rm -rf "$VENV"
  "$PYTHON_BIN" -m venv "$VENV" >&2
fi

"$PY" -m pip install --disable-pip-version-check -q --no-input "${PINS[@]}" >&2

if ! check; then
  echo "setup_peer_venv.sh: peer venv at $VENV failed its import/version check" >&2
  exit 1
fi
echo "$PY"
