#!/usr/bin/env bash
# Set up (if needed) and run the tests: ruff format + lint, then pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
ruff format --check src tests bench
ruff check src tests bench
set +e
python -m pytest "$@"
rc=$?
set -e
# pytest exits 5 when it collects no tests; that is not a failure of the code
if [ "$rc" -eq 5 ]; then rc=0; fi
exit "$rc"
