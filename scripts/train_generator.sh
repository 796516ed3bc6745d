#!/usr/bin/env bash
# Trains the bundled text-to-motion generator, data/diffusion/generator.npz, with h3dkit's own
# commands on data the project ships: the keyframed motions of data/motions (`h3d synth`: 41
# motions, 4 captions each), their mirrors (left and right swapped in the captions) and each played
# at 0.9x and 1.1x speed (246 clips), half of the draws padded with standing still around the
# motion (up to 0.6x its length). Denoising score matching, then consistency distillation
# (4-step sampling). Writes data/diffusion/generator.{npz,csv,png} and prints what the model does
# on paraphrased captions (scripts/check_generator.py). About 30 minutes on 2 cores.
#
#   bash scripts/train_generator.sh [ITERATIONS] [DISTILL_ITERATIONS]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh --target h3d >/dev/null
H3D=build/release/cli/h3d
ITERS=${1:-16000}
DISTILL=${2:-2000}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
$H3D synth -o "$WORK/motions" >/dev/null
rm -rf data/diffusion/generator.npz.checkpoints
mkdir -p data/diffusion
$H3D train-gen "$WORK/motions" -o data/diffusion/generator.npz --checkpoints "$WORK/checkpoints" \
  --channels 64 --blocks 5 --heads 4 --word-dim 64 --text-pool mean --batch 16 --lr 5e-4 --distill-lr 1e-4 \
  --iterations "$ITERS" --distill-iterations "$DISTILL" --speeds 0.9,1,1.1 --still-pad 0.6 --validation 0 \
  --every 100 --checkpoint-every 1000 --seed 1 --summary "$WORK/summary.json"
cat "$WORK/summary.json"
if [ -x /usr/bin/python3 ]; then
  H3D_BIN=$H3D /usr/bin/python3 scripts/check_generator.py data/diffusion/generator.npz
fi
