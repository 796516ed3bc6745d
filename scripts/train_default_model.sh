#!/usr/bin/env bash
# Trains the bundled model data/nao/angle_net.npz with h3dkit's own commands on data the project
# ships: the synth motions (data/motions, mirrors added, split by clip) and random human poses
# (train-net's default 30,000). About 20 minutes on 2 cores. Writes data/nao/angle_net.{npz,csv,png}.
#
#   bash scripts/train_default_model.sh [EPOCHS]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh --target h3d >/dev/null
H3D=build/release/cli/h3d
EPOCHS=${1:-560}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
$H3D synth -o "$WORK/motions" >/dev/null
$H3D dataset "$WORK/motions" -o "$WORK/dataset.npz"
$H3D train-net "$WORK/dataset.npz" -o data/nao/angle_net.npz --hidden 256 256 256 --epochs "$EPOCHS" \
  --log data/nao/angle_net.csv --plot data/nao/angle_net.png
