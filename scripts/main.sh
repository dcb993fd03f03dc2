#!/usr/bin/env bash
# The main job: set up (if needed), train the CPU preset on the default hand for a few
# minutes, evaluate it with the paper's protocol (seeds 42, 663, 9049) beside a random policy
# and the policy that ships with the package for that hand (pretrained:reorient/HAND), plot the
# curves and KDEs, write a video of the shipped policy, and say where the results are.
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
SHIPPED=reorient/$HAND
dexrl train reorient --hand "$HAND" --preset cpu --minutes "$MINUTES" --name "$NAME"
dexrl eval "$RUN" --policy random --episodes "$EPISODES"
dexrl eval "$RUN" --episodes "$EPISODES"
dexrl plot "$RUN"
if python -c "import sys, dexrl.pretrained as p; sys.exit('$SHIPPED' not in p.names())"; then
    OUT=runs/pretrained/${SHIPPED//\//-}
    dexrl eval "pretrained:$SHIPPED" --episodes "$EPISODES"
    dexrl play "pretrained:$SHIPPED" --steps 480 --out "$OUT/videos/policy.mp4"
    dexrl play "pretrained:$SHIPPED" --steps 480 --policy random --out "$OUT/videos/random.mp4"
    echo
    echo "shipped policy $SHIPPED: $OUT (eval/trained.md, videos/policy.mp4, videos/random.mp4)"
else
    echo
    echo "no policy ships for $HAND yet (python -c 'import dexrl.pretrained as p; print(p.names())')"
fi
echo "this run: $RUN (eval/*.md, eval/*.csv, plots/*.png, metrics.csv, tb/)"
