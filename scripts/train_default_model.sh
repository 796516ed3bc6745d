#!/usr/bin/env bash
# Trains the bundled models with h3dkit's own commands on data the project ships: the synth motions
# (data/motions, mirrors added, split by clip) and random human poses (train-net's default 30,000).
#   data/nao/angle_net.npz       the default of h3d map: limbs architecture, arm and leg MLPs
#                                128 x 128 (about 12 minutes on one core)
#   data/nao/angle_net_fast.npz  limbs, 24 x 24 x 24, clamp output: about 8x faster, less
#                                accurate (about 2 minutes)
# Both are trained at once (one core each). Writes data/nao/angle_net{,_fast}.{npz,csv,png}.
#
#   bash scripts/train_default_model.sh [EPOCHS_DEFAULT] [EPOCHS_FAST]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh --target h3d >/dev/null
H3D=build/release/cli/h3d
EPOCHS=${1:-300}
EPOCHS_FAST=${2:-400}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
$H3D synth -o "$WORK/motions" >/dev/null
$H3D dataset "$WORK/motions" -o "$WORK/dataset.npz"
$H3D train-net "$WORK/dataset.npz" -o data/nao/angle_net_fast.npz --arch limbs --hidden 24 24 24 \
  --features frame --output-layer clamp --epochs "$EPOCHS_FAST" --schedule cosine -j1 -q \
  --log data/nao/angle_net_fast.csv --plot data/nao/angle_net_fast.png &
FAST=$!
$H3D train-net "$WORK/dataset.npz" -o data/nao/angle_net.npz --arch limbs --hidden 128 128 \
  --features frame --epochs "$EPOCHS" --schedule cosine -j1 \
  --log data/nao/angle_net.csv --plot data/nao/angle_net.png
wait $FAST
