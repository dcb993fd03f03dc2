#!/usr/bin/env bash
# Create .venv (if missing) and install dexrl with its pinned dependencies.
# torch is pinned to 2.13.0: its CPU build installs from local disk here; an unpinned torch
# would pull a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
. .venv/bin/activate
stamp=.venv/.dexrl-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  python -m pip install -q --upgrade pip 2>&1 | grep -v "is ignored" || true
  python -m pip install -q torch==2.13.0 2>&1 | grep -v "is ignored" || true
  python -m pip install -q -e ".[dev,warp]" 2>&1 | grep -v "is ignored" || true
  python -c "import dexrl, torch, mujoco, rsl_rl, stable_baselines3" 
  touch "$stamp"
fi
# Menagerie models: the shared checkout next to this repository, when there is one
if [ -z "${MENAGERIE_ROOT:-}" ] && [ -d ../shared/menagerie ]; then
  export MENAGERIE_ROOT="$(cd ../shared/menagerie && pwd)"
fi
