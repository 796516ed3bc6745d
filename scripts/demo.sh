#!/usr/bin/env bash
# The main job on the bundled defaults: install, build, synthesise the bundled motions, encode them to
# HumanML3D features and decode those back to joints, and say where everything is.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh --target h3d >/dev/null
H3D=build/release/cli/h3d
OUT=${1:-out/demo}
rm -rf "$OUT"
$H3D synth -o "$OUT/motions"
$H3D convert --to features "$OUT/motions" -o "$OUT/features" --summary "$OUT/encode-summary.json"
$H3D convert --to joints "$OUT/features" -o "$OUT/decoded" --summary "$OUT/decode-summary.json"
$H3D corpus check "$OUT/features" >/dev/null
echo
echo "bundled motions (joints):  $OUT/motions/new_joints/"
echo "encoded features:          $OUT/features/new_joint_vecs/"
echo "decoded joints:            $OUT/decoded/new_joints/"
echo "summaries:                 $OUT/encode-summary.json $OUT/decode-summary.json"
