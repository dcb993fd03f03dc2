#!/usr/bin/env bash
# The main job: set up (if needed), train the CPU preset on the default hand for a few
# minutes, evaluate it with the paper's protocol (seeds 42, 663, 9049) beside a random policy,
# plot the curves and KDEs, and say where the results are.
#   MINUTES=10 HAND=svh-like bash scripts/main.sh
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
HAND=${HAND:-shadow-like}
MINUTES=${MINUTES:-5}
EPISODES=${EPISODES:-100}
NAME=${NAME:-main-$(date +%Y%m%d-%H%M%S)}
RUN=runs/reorient/$NAME
dexrl train reorient --hand "$HAND" --preset cpu --minutes "$MINUTES" --name "$NAME"
dexrl eval "$RUN" --policy random --episodes "$EPISODES"
dexrl eval "$RUN" --episodes "$EPISODES"
dexrl plot "$RUN"
echo
echo "results: $RUN (eval/*.md, eval/*.csv, plots/*.png, metrics.csv, tb/)"
