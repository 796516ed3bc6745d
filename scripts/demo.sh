#!/usr/bin/env bash
# The main job on the bundled defaults: install, build, synthesise the bundled motions as a HumanML3D
# root of features, and run `h3d pipeline` on it (decode -> limb spec -> angle signal network ->
# report -> controller clips). Prints the path of the report.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh --target h3d >/dev/null
H3D=build/release/cli/h3d
OUT=${1:-out/demo}
rm -rf "$OUT"
$H3D synth -o "$OUT/motions" >/dev/null
$H3D convert --to features "$OUT/motions" -o "$OUT/corpus" -q
cp "$OUT/motions/all.txt" "$OUT/corpus/"
$H3D pipeline "$OUT/corpus" -o "$OUT/pipeline" --format npy,csv,naoqi,ros2 | tail -n 1 >"$OUT/.report"
echo
echo "HumanML3D features:    $OUT/corpus/new_joint_vecs/"
echo "NAO joint angles:      $OUT/pipeline/nao_angles/"
echo "controller clips:      $OUT/pipeline/clips/  (12 ms, npy + sidecar, csv, naoqi, ros2)"
echo "summary:               $OUT/pipeline/summary.json"
cat "$OUT/.report"
rm -f "$OUT/.report"
