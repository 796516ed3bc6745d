#!/usr/bin/env bash
# The simulator stage's bundled target clips (data/sim/clips/NAME.npy, (T,21) float32 joint angles at
# 20 fps in the joint map's order): the bundled motions (data/motions, `h3d synth`) mapped to NAO by the
# default `h3d map` (heading mode, the bundled angle network, the collision guard). Re-run when the
# motions, the robot model or the default model change; then re-train the bundled policy
# (scripts/train_sim_policy.sh).
#
#   bash scripts/make_sim_clips.sh
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${H3D_BUILD_DIR:-build/release}
H3D_BUILD_DIR="$BUILD" bash scripts/build.sh --target h3d >/dev/null
H3D=$BUILD/cli/h3d
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
"$H3D" synth -o "$W/motions" >/dev/null
"$H3D" map -q "$W/motions/new_joints" -o "$W/angles" >/dev/null
rm -rf data/sim/clips
mkdir -p data/sim/clips
for f in "$W"/angles/*.npy; do
  cp "$f" "data/sim/clips/$(basename "$f")"
done
ls -l data/sim/clips
