#!/usr/bin/env bash
# The main job: set up (if needed), build a hand and run the reorientation env with a random
# policy, printing its throughput.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
dexrl models list
dexrl bench --hand "${HAND:-shadow-like}" --num-envs 256 --steps 200
