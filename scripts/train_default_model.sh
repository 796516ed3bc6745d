#!/usr/bin/env bash
# Trains the bundled models with h3dkit's own commands on data the project ships: the synth motions
# (data/motions, mirrors added, split by clip) and random human poses (train-net's default 30,000),
# in heading mode (the default limb specification) and with the self-collision term in the loss
# (train-net's default), the arm MLPs seeing both legs (--arm-sees-legs: where the thighs are).
#   data/nao/angle_net.npz       the default of h3d map: limbs architecture, arm and leg MLPs
#                                128 x 128, rich features (about 40 minutes on one core)
#   data/nao/angle_net_fast.npz  limbs, 48 x 48, rich features, clamp output: several times
#                                faster, less accurate (about 15 minutes)
# Both are trained at once (one core each). Writes data/nao/angle_net{,_fast}.{npz,csv,png}.
#
#   bash scripts/train_default_model.sh [EPOCHS_DEFAULT] [EPOCHS_FAST]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh --target h3d >/dev/null
H3D=build/release/cli/h3d
EPOCHS=${1:-500}
EPOCHS_FAST=${2:-600}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
$H3D synth -o "$WORK/motions" >/dev/null
$H3D dataset "$WORK/motions" -o "$WORK/dataset.npz"
$H3D train-net "$WORK/dataset.npz" -o data/nao/angle_net_fast.npz --arch limbs --hidden 48 48 \
  --features rich --arm-sees-legs --output-layer clamp --epochs "$EPOCHS_FAST" --schedule cosine -j1 -q \
  --log data/nao/angle_net_fast.csv --plot data/nao/angle_net_fast.png &
FAST=$!
$H3D train-net "$WORK/dataset.npz" -o data/nao/angle_net.npz --arch limbs --hidden 128 128 \
  --features rich --arm-sees-legs --epochs "$EPOCHS" --schedule cosine -j1 \
  --log data/nao/angle_net.csv --plot data/nao/angle_net.png
wait $FAST
