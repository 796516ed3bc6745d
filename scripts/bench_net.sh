#!/usr/bin/env bash
# The angle network against the IK in one run of the benchmark binary (one thread, the 7 reference
# HumanML3D clips): frames/s, speed relative to `map --method nlopt`, NPR and NPR relative to
# NLopt's, for the bundled models (default, fast), the seed's weights and NAME=PATH models given
# as arguments.
#
#   bash scripts/bench_net.sh [NAME=PATH ...]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh --target h3d_bench_ik >/dev/null
models="fast=data/nao/angle_net_fast.npz"
for m in "$@"; do models="$models,$m"; done
H3D_BENCH_MODELS="$models" build/release/tests/bench/h3d_bench_ik \
  --benchmark_filter='BM_Map/reference/nlopt/|BM_Net/reference/' --benchmark_format=csv 2>/dev/null |
  awk -F, '
    NR == 1 { for (i = 1; i <= NF; ++i) { gsub(/"/, "", $i); col[$i] = i }; next }
    {
      name = $1; gsub(/"|\/min_time:.*/, "", name)
      fps[NR] = $col["frames/s"]; npr[NR] = $col["NPR"]; names[NR] = name; last = NR
      if (name == "BM_Map/reference/nlopt") { base_fps = fps[NR]; base_npr = npr[NR] }
    }
    END {
      if (base_fps == "") { print "no NLopt row: is ../shared/reference there?" > "/dev/stderr"; exit 1 }
      printf "%-32s %14s %10s %8s %10s\n", "mapper", "frames/s", "x nlopt", "NPR", "/ nlopt"
      for (r = 2; r <= last; ++r)
        printf "%-32s %14.0f %10.1f %8.3f %10.3f\n", names[r], fps[r], fps[r] / base_fps, npr[r], npr[r] / base_npr
    }'
