#!/usr/bin/env bash
# Whole-process throughput of the mapping, side by side in one run: `h3d map --method nlopt` (the
# IK), `h3d map --method net` with the bundled default and fast models, and `h3d pipeline
# --no-figures`, each as a user runs it (start-up, reading, the spec, the mapping, the summaries and
# writing included), on all cores; beside them two floors of `map --method net` without h3d: the
# copy of its output files and its network alone in memory, both on all cores. Prints a table
# (frames/s, x NLopt) and writes it to $OUT/map.md.
#
#   bash scripts/bench_map.sh
#
# The corpus: $CLIPS clips x 200 frames of joints (the `h3d synth` motions and, where
# ../shared/reference is present, its new_joints, played from random frames, turned and moved at
# random: tests/peer/make_bench_corpus.py). NLopt maps the first $IK_CLIPS of them (it is ~100x
# slower); the networks map all. The pipeline runs on the same clips as HumanML3D features
# (h3d convert --to features). Each timing is the best of $REPS runs, outputs removed and the disk
# synced before every run.
#
# Environment: H3D_BUILD_DIR (build/release), H3D_BENCH_OUT (out/bench), H3D_BENCH_CLIPS (2000),
# H3D_BENCH_IK_CLIPS (60), H3D_BENCH_REPS (3), H3D_REFERENCE_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."

BUILD=${H3D_BUILD_DIR:-build/release}
OUT=${H3D_BENCH_OUT:-out/bench}
CLIPS=${H3D_BENCH_CLIPS:-2000}
IK_CLIPS=${H3D_BENCH_IK_CLIPS:-60}
REPS=${H3D_BENCH_REPS:-3}
REF_DIR=${H3D_REFERENCE_DIR:-../shared/reference}
PY=/usr/bin/python3
NPROC=$(nproc)
die() { echo "bench_map: $*" >&2; exit 1; }
"$PY" -c 'import numpy' 2>/dev/null || die "$PY with numpy is needed (package python3-numpy)"

echo "bench_map: building $BUILD (h3d)" >&2
H3D_BUILD_DIR="$BUILD" bash scripts/build.sh --target h3d >/dev/null
H3D=$BUILD/cli/h3d
W=$OUT/map_work
rm -rf "$W"
mkdir -p "$W"

echo "bench_map: making the corpus ($CLIPS clips x 200 frames)" >&2
"$H3D" synth -o "$W/synth" >/dev/null
SOURCES=("$W/synth/new_joints")
[ -d "$REF_DIR/humanml3d/new_joints" ] && SOURCES+=("$REF_DIR/humanml3d/new_joints")
"$PY" tests/peer/make_bench_corpus.py --out "$W/joints" --clips "$CLIPS" --frames 200 "${SOURCES[@]}"
mkdir -p "$W/ik"
for f in $(ls "$W/joints" | sort | head -n "$IK_CLIPS"); do ln "$W/joints/$f" "$W/ik/$f"; done
"$PY" tests/peer/make_bench_corpus.py --out "$W/joints201" --clips "$CLIPS" --frames 201 "${SOURCES[@]}"
"$H3D" convert --to features -q "$W/joints201" -o "$W/features/new_joint_vecs" >/dev/null
rm -rf "$W/joints201"
cat "$W"/joints/*.npy "$W"/features/new_joint_vecs/*.npy >/dev/null  # the page cache

RES=$W/results.tsv
: >"$RES"
# timed NAME FRAMES OUTDIR CMD...: the best wall time of REPS runs.
timed() {
  local name=$1 frames=$2 out=$3
  shift 3
  local best="" r t0 t1 s
  for ((r = 0; r < REPS; r++)); do
    rm -rf "$out"
    sync
    t0=$(date +%s.%N)
    "$@" >/dev/null 2>"$W/err.log" || { cat "$W/err.log" >&2; die "$name failed"; }
    t1=$(date +%s.%N)
    s=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.4f", b - a }')
    if [ -z "$best" ] || awk -v a="$s" -v b="$best" 'BEGIN { exit !(a < b) }'; then best=$s; fi
  done
  rm -rf "$out"
  printf '%s\t%s\t%s\n' "$name" "$frames" "$best" >>"$RES"
  echo "bench_map: $name: $frames frames in $best s" >&2
}
IKF=$((IK_CLIPS * 200))
ALLF=$((CLIPS * 200))
timed "map --method nlopt" "$IKF" "$W/o" "$H3D" map --method nlopt -q -j"$NPROC" "$W/ik" -o "$W/o"
timed "map --method net (default model)" "$ALLF" "$W/o" "$H3D" map --method net -q -j"$NPROC" "$W/joints" -o "$W/o"
timed "map --method net --model fast" "$ALLF" "$W/o" "$H3D" map --method net --model fast -q -j"$NPROC" "$W/joints" -o "$W/o"
# The floor of writing, no h3d: the default network's 4,000 outputs (angle files and .ik.json)
# copied into a new folder by $NPROC cp processes at once (one file creation and the same bytes
# each, as h3d writes them).
"$H3D" map --method net -q -j"$NPROC" "$W/joints" -o "$W/net_outputs" >/dev/null
copy_outputs() {
  mkdir -p "$1"
  find "$W/net_outputs" -maxdepth 1 -type f -print0 | xargs -0 -P"$NPROC" -n 500 cp -t "$1"
}
timed "cp of map --method net's outputs (no h3d; the floor of writing)" "$ALLF" "$W/o" copy_outputs "$W/o"
rm -rf "$W/net_outputs"
# The floor of the arithmetic, no h3d process: the default network alone in memory on every core
# (h3d_bench_ik's BM_Net/synth/default, one process per core at once; their frames/s summed).
H3D_BUILD_DIR="$BUILD" bash scripts/build.sh --target h3d_bench_ik >/dev/null
for ((c = 0; c < NPROC; c++)); do
  "$BUILD/tests/bench/h3d_bench_ik" --benchmark_filter='^BM_Net/synth/default/' \
    --benchmark_format=csv >"$W/net_alone.$c.csv" 2>/dev/null &
done
wait
awk -F, -v frames="$ALLF" '
  FNR == 1 { for (i = 1; i <= NF; ++i) { gsub(/"/, "", $i); col[$i] = i }; next }
  { fps += $col["frames/s"] }
  END { printf "the default network alone, in memory (h3d_bench_ik, one per core)\t%d\t%.4f\n", frames, frames / fps }
' "$W"/net_alone.*.csv >>"$RES"
timed "pipeline --no-figures (default model)" "$ALLF" "$W/o" "$H3D" pipeline --no-figures -q -j"$NPROC" "$W/features" -o "$W/o"
timed "pipeline --no-figures --model fast" "$ALLF" "$W/o" "$H3D" pipeline --no-figures --model fast -q -j"$NPROC" "$W/features" -o "$W/o"

REV=$(git describe --always --dirty 2>/dev/null || echo unknown)
CPU=$(awk -F: '/model name/ { sub(/^ /, "", $2); print $2; exit }' /proc/cpuinfo)
"$PY" - "$RES" "$OUT/map.md" "$REV" "$CPU" "$NPROC" "$REPS" <<'EOF'
import sys
res, md, rev, cpu, nproc, reps = sys.argv[1:7]
rows = [l.rstrip("\n").split("\t") for l in open(res) if l.strip()]
fps = {n: int(f) / float(s) for n, f, s in rows}
base = fps["map --method nlopt"]
L = ["# h3d map and pipeline, whole process", "",
     "Command: `bash scripts/bench_map.sh` (revision %s; %s x %s; -j%s; best of %s runs)." % (rev, nproc, cpu, nproc, reps), "",
     "| command | frames | wall s | frames/s | x NLopt |", "|---|---|---|---|---|"]
for n, f, s in rows:
    cmd = "`h3d %s`" % n if n.startswith(("map ", "pipeline ")) else n
    L.append("| %s | %s | %.3f | %s | %.0f |" % (cmd, f, float(s), format(round(fps[n]), ","), fps[n] / base))
text = "\n".join(L) + "\n"
open(md, "w").write(text)
print(text)
EOF
rm -rf "$W"
echo "bench_map: table written to $OUT/map.md" >&2
