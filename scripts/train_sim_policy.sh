#!/usr/bin/env bash
# The bundled whole-body tracking policy, data/sim/policy.{npz,onnx} with its train.csv and train.png:
# `h3d sim train` on the bundled clips (data/sim/clips, made by scripts/make_sim_clips.sh from the
# bundled motions), then `h3d sim eval` of the result on them (10 episodes per clip, randomisation
# on), written to data/sim/policy_eval.json, and, where ../shared/reference is present, of the 7
# reference HumanML3D clips mapped by the default `h3d map` (clips the policy has not seen),
# written to data/sim/policy_eval_unseen.json. Re-run when the clips, the model or the environment
# change, and re-measure the README's figures (docs/sim.md#the-bundled-policy).
#
#   bash scripts/train_sim_policy.sh            # ITERATIONS=100 ENVS=256, about 4 minutes on 2 cores
#
# The recipe (docs/sim.md): residual actions around the balanced target (--action-base balanced:
# zero actions play the target with symmetric legs and the centre of mass over the feet; the policy
# learns the corrections), the dof_target reward against that pose (--reward-on-base), targets
# blended in from the crouch over 1 s, initial action std 0.1, a fixed learning rate of 5e-5 (the
# KL-adaptive rule holds it at its floor of 1e-5 with this batch size), 256 environments in two
# shards (the update on both cores), seed 1.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${H3D_BUILD_DIR:-build/release}
ITERATIONS=${ITERATIONS:-100}
ENVS=${ENVS:-256}
JOBS=${JOBS:-$(nproc)}
H3D_BUILD_DIR="$BUILD" bash scripts/build.sh --target h3d >/dev/null
H3D=$BUILD/cli/h3d
RUN=${RUN:-out/sim_policy}
rm -rf "$RUN"
start=$(date +%s)
"$H3D" sim train --clips data/sim/clips -o "$RUN" --envs "$ENVS" --iterations "$ITERATIONS" -j"$JOBS" \
  --seed 1 --action-base balanced --reward-on-base --target-blend-s 1 --init-std 0.1 --fixed-lr \
  --lr 5e-5 --shards 2 --checkpoint-every 50
end=$(date +%s)
echo "train_sim_policy: $ITERATIONS iterations in $((end - start)) s" >&2
cp "$RUN/policy.npz" "$RUN/policy.onnx" "$RUN/train.csv" "$RUN/train.png" data/sim/
"$H3D" sim eval --policy data/sim/policy.npz --clips data/sim/clips -o "$RUN/eval" --episodes 10 -q
cp "$RUN/eval/eval.json" data/sim/policy_eval.json
/usr/bin/python3 -c "
import json; s = json.load(open('data/sim/policy_eval.json'))['summary']
print('bundled clips, randomisation on: %d episodes, %.1f%% without a fall, mean joint error %.4f rad'
      % (s['episodes'], 100 * s['no_fall_fraction'], s['mean_joint_error_rad']))"
REF=${H3D_REFERENCE_DIR:-../shared/reference}/humanml3d/new_joints
if [ -d "$REF" ]; then
  "$H3D" map -q "$REF" -o "$RUN/unseen" >/dev/null
  "$H3D" sim eval --policy data/sim/policy.npz --clips "$RUN/unseen" -o "$RUN/eval_unseen" --episodes 10 -q
  cp "$RUN/eval_unseen/eval.json" data/sim/policy_eval_unseen.json
  /usr/bin/python3 -c "
import json; s = json.load(open('data/sim/policy_eval_unseen.json'))['summary']
print('reference clips (unseen), randomisation on: %d episodes, %.1f%% without a fall, mean joint error %.4f rad'
      % (s['episodes'], 100 * s['no_fall_fraction'], s['mean_joint_error_rad']))"
fi
