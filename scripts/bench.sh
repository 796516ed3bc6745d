#!/usr/bin/env bash
# Benchmarks `h3d convert` on a synthetic corpus, side by side with the copy floor, the published
# single-core figures of the reference Python implementation and the NumPy peer (tests/peer), and runs
# the in-memory Google Benchmark binary. Prints a table and writes it to $OUT/results.md.
#
#   bash scripts/bench.sh
#
# The corpus: $CLIPS clips x 200 frames of joints (the `h3d synth` motions and, where ../shared/reference
# is present, its new_joints, played back and forth from random start frames, turned about Y and moved at
# random: tests/peer/make_bench_corpus.py) and their features (`h3d convert --to features` of the same
# clips one frame longer, so that they have 200 rows too). Timings are wall clock, best of $REPS runs,
# caches warm, outputs removed and the disk synced before every run. Peak RSS comes from
# /usr/bin/time -v, for $CLIPS clips and for $BIG clips (hard links cycling over the same files: the
# program sees $BIG distinct files; the page cache holds one copy).
#
# Environment: H3D_BUILD_DIR (default build/release), H3D_BENCH_OUT (out/bench), H3D_BENCH_CLIPS (2000),
# H3D_BENCH_BIG (20000; 0 skips), H3D_BENCH_PEER_CLIPS (100), H3D_BENCH_REPS (3), H3D_REFERENCE_DIR,
# H3D_BENCH_KEEP=1 (keep the corpus in $OUT/work).
set -euo pipefail
cd "$(dirname "$0")/.."

BUILD=${H3D_BUILD_DIR:-build/release}
OUT=${H3D_BENCH_OUT:-out/bench}
CLIPS=${H3D_BENCH_CLIPS:-2000}
BIG=${H3D_BENCH_BIG:-20000}
PEER_CLIPS=${H3D_BENCH_PEER_CLIPS:-100}
REPS=${H3D_BENCH_REPS:-3}
REF_DIR=${H3D_REFERENCE_DIR:-../shared/reference}
FRAMES=200
NPROC=$(nproc)
PY=/usr/bin/python3
REF_DECODE_FPS=190000   # the reference Python implementation, one core of this machine (the issue)
REF_ENCODE_FPS=10700

die() { echo "bench: $*" >&2; exit 1; }
[ -x /usr/bin/time ] || die "/usr/bin/time is missing: add the Debian package 'time' to scripts/setup.sh"
"$PY" -c 'import numpy' 2>/dev/null || die "$PY with numpy is needed (package python3-numpy)"

echo "bench: building $BUILD (h3d, h3d_bench_convert)" >&2
H3D_BUILD_DIR="$BUILD" bash scripts/build.sh --target h3d h3d_bench_convert >/dev/null
H3D=$BUILD/cli/h3d
GBENCH=$BUILD/tests/bench/h3d_bench_convert
[ -x "$H3D" ] || die "$H3D was not built"
[ -x "$GBENCH" ] || die "$GBENCH was not built (configure with -DH3D_BUILD_BENCH=ON)"

mkdir -p "$OUT"
W=$OUT/work
rm -rf "$W"
mkdir -p "$W"
RES=$W/results.tsv
: >"$RES"

# --- Corpus ------------------------------------------------------------------------------------------
echo "bench: making the corpus ($CLIPS clips x $FRAMES frames)" >&2
"$H3D" synth -o "$W/synth" >/dev/null
SOURCES=("$W/synth/new_joints")
[ -d "$REF_DIR/humanml3d/new_joints" ] && SOURCES+=("$REF_DIR/humanml3d/new_joints")
# The same seed gives the same clips: joints201 are the joints with one more frame.
"$PY" tests/peer/make_bench_corpus.py --out "$W/joints" --clips "$CLIPS" --frames "$FRAMES" "${SOURCES[@]}"
"$PY" tests/peer/make_bench_corpus.py --out "$W/joints201" --clips "$CLIPS" --frames $((FRAMES + 1)) "${SOURCES[@]}"
"$H3D" convert --to features -q "$W/joints201" -o "$W/features" >/dev/null
rm -rf "$W/joints201"
cat "$W"/features/*.npy "$W"/joints/*.npy >/dev/null  # warm the page cache

# --- Timed runs ----------------------------------------------------------------------------------------
# timed NAME CLIPS THREADS OUTDIR REPS CMD...: best wall time of REPS runs, and the largest peak RSS.
timed() {
  local name=$1 clips=$2 threads=$3 out=$4 reps=$5
  shift 5
  local best="" rss=0 r t0 t1 s m
  for ((r = 0; r < reps; r++)); do
    rm -rf "$out"
    sync
    t0=$(date +%s.%N)
    /usr/bin/time -v -o "$W/time.log" "$@" >/dev/null 2>"$W/err.log" || { cat "$W/err.log" >&2; die "$name failed"; }
    t1=$(date +%s.%N)
    s=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.4f", b - a }')
    m=$(awk -F: '/Maximum resident set size/ { gsub(/ /, "", $2); print $2 }' "$W/time.log")
    if [ -z "$best" ] || awk -v a="$s" -v b="$best" 'BEGIN { exit !(a < b) }'; then best=$s; fi
    [ "$m" -gt "$rss" ] && rss=$m
  done
  rm -rf "$out"
  printf '%s\t%s\t%s\t%s\t%s\n' "$name" "$clips" "$threads" "$best" "$rss" >>"$RES"
  echo "bench: $name: $best s, peak RSS $rss kB" >&2
}

timed copy_features "$CLIPS" 1 "$W/copy" "$REPS" cp -r "$W/features" "$W/copy"
timed copy_joints "$CLIPS" 1 "$W/copy" "$REPS" cp -r "$W/joints" "$W/copy"
for j in 1 "$NPROC"; do
  timed decode "$CLIPS" "$j" "$W/dec" "$REPS" "$H3D" convert --to joints -q -j"$j" "$W/features" -o "$W/dec"
  timed encode "$CLIPS" "$j" "$W/enc" "$REPS" "$H3D" convert --to features -q -j"$j" "$W/joints" -o "$W/enc"
done

if [ "$BIG" -gt 0 ]; then
  echo "bench: $BIG-clip corpus (hard links) for peak RSS" >&2
  "$PY" tests/peer/make_bench_corpus.py --link-from "$W/features" --out "$W/features_big" --clips "$BIG"
  "$PY" tests/peer/make_bench_corpus.py --link-from "$W/joints" --out "$W/joints_big" --clips "$BIG"
  timed decode "$BIG" "$NPROC" "$W/dec" 1 "$H3D" convert --to joints -q -j"$NPROC" "$W/features_big" -o "$W/dec"
  timed encode "$BIG" "$NPROC" "$W/enc" 1 "$H3D" convert --to features -q -j"$NPROC" "$W/joints_big" -o "$W/enc"
  rm -rf "$W/features_big" "$W/joints_big"
fi

# --- In memory (Google Benchmark) and the peer ---------------------------------------------------------
echo "bench: in-memory benchmarks ($GBENCH)" >&2
"$GBENCH" --benchmark_min_time=0.5 --benchmark_repetitions=3 --benchmark_report_aggregates_only=false \
  --benchmark_out="$W/gbench.json" --benchmark_out_format=json >/dev/null
echo "bench: the NumPy peer on $PEER_CLIPS clips" >&2
"$PY" tests/peer/bench_peer.py --features "$W/features" --joints "$W/joints" --clips "$PEER_CLIPS" \
  --tmp "$W/peer_out" >"$W/peer.json"
rm -rf "$W/peer_out"

# --- Table ---------------------------------------------------------------------------------------------
GIT_REV=$(git describe --always --dirty 2>/dev/null || echo unknown)
CPU=$(awk -F: '/model name/ { sub(/^ /, "", $2); print $2; exit }' /proc/cpuinfo)
"$PY" - "$W" "$OUT/results.md" "$FRAMES" "$NPROC" "$REF_DECODE_FPS" "$REF_ENCODE_FPS" "$GIT_REV" "$CPU" <<'EOF'
import json, sys
W, md, FRAMES, NPROC, REFD, REFE, REV, CPU = sys.argv[1:9]
FRAMES, NPROC, REFD, REFE = int(FRAMES), int(NPROC), float(REFD), float(REFE)
rows = [l.rstrip("\n").split("\t") for l in open(W + "/results.tsv") if l.strip()]
peer = json.load(open(W + "/peer.json"))
gb = json.load(open(W + "/gbench.json"))["benchmarks"]
ref = {"decode": REFD, "encode": REFE}
peer_fps = {"decode": peer["decode_fps"], "encode": peer["encode_fps"]}            # in memory
peer_file = {"decode": peer["decode_file_fps"], "encode": peer["encode_file_fps"]}  # file to file
copy = {}
for name, clips, thr, s, rss in rows:
    if name.startswith("copy_"):
        copy[(name, int(clips))] = float(s)

def mb(kb): return "%.1f" % (int(kb) / 1024.0)
def fmt(x): return "%.3gM" % (x / 1e6) if x >= 1e6 else "%.3gk" % (x / 1e3)

L = []
L.append("# h3d convert benchmark")
L.append("")
L.append("Command: `bash scripts/bench.sh` (revision %s; %d x %s; frames of 200-frame clips)." % (REV, NPROC, CPU))
L.append("")
L.append("Whole corpus, wall clock (best of the runs; caches warm; outputs written as float32 .npy):")
L.append("")
L.append("| run | clips | threads | wall s | frames/s | x reference | x peer (file to file) | / copy | peak RSS MB |")
L.append("|---|---|---|---|---|---|---|---|---|")
res = {}
for name, clips, thr, s, rss in rows:
    clips, thr, s = int(clips), int(thr), float(s)
    fps = clips * FRAMES / s
    res[(name, clips, thr)] = (s, fps, int(rss))
    if name.startswith("copy_"):
        L.append("| `cp -r` %s (floor) | %d | 1 | %.3f | %s | | | 1 | %s |" % (name[5:], clips, s, fmt(fps), mb(rss)))
        continue
    kind = name
    c = copy.get(("copy_features" if kind == "decode" else "copy_joints", clips))
    L.append("| h3d convert --to %s | %d | %d | %.3f | %s | %.1f | %.1f | %s | %s |" % (
        "joints" if kind == "decode" else "features", clips, thr, s, fmt(fps), fps / ref[kind], fps / peer_file[kind],
        "%.2f" % (s / c) if c else "", mb(rss)))
L.append("")
L.append("In memory (Google Benchmark `h3d_bench_convert`, 200-frame clips, best of 3 repetitions):")
L.append("")
L.append("| benchmark | threads | frames/s total | frames/s/thread | x reference (1 core) | x peer (in memory) |")
L.append("|---|---|---|---|---|---|")
mem = {}
best = {}  # the best of the repetitions (the machine may be shared)
for b in gb:
    if b.get("run_type") == "aggregate":
        continue
    n = b.get("run_name", b["name"])
    if n not in best or b.get("frames/s", 0.0) > best[n].get("frames/s", 0.0):
        best[n] = b
for n, b in best.items():
    thr = b.get("threads", 1)
    tot, per = b.get("frames/s", 0.0), b.get("frames/s/thread", 0.0)
    kind = "decode" if ("Decode" in n or "to_joints" in n or "Copy" in n) else "encode"
    mem[(n.split("/")[0] + ("/" + n.split("/")[1] if "ConvertFile" in n else ""), thr)] = per
    if "Copy" in n:  # the floor: no reference figure to compare with
        L.append("| %s (floor) | %d | %s | %s | | |" % (n.split("/real_time")[0], thr, fmt(tot), fmt(per)))
        continue
    L.append("| %s | %d | %s | %s | %.1f | %.1f |" % (n.split("/real_time")[0], thr, fmt(tot), fmt(per),
                                                   per / ref[kind], per / peer_fps[kind]))
L.append("")
L.append("Reference figures (the issue): %s frames/s decoding, %s frames/s encoding, one core. "
         "NumPy peer (tests/peer/humanml3d_ref.py, float64, one core, %d clips): decode %s frames/s in memory "
         "(%s file to file), encode %s frames/s in memory (%s file to file)." % (
             fmt(REFD), fmt(REFE), peer["clips"], fmt(peer["decode_fps"]), fmt(peer["decode_file_fps"]),
             fmt(peer["encode_fps"]), fmt(peer["encode_file_fps"])))
L.append("")
L.append("Targets:")
L.append("")
def verdict(ok): return "met" if ok else "**MISSED**"
dm, em = mem.get(("BM_Decode", 1), 0), mem.get(("BM_Encode", 1), 0)
clips0 = min(int(r[1]) for r in rows)
dN, eN = res.get(("decode", clips0, NPROC)), res.get(("encode", clips0, NPROC))
d1, e1 = res.get(("decode", clips0, 1)), res.get(("encode", clips0, 1))
L.append("| target | figure | value | |")
L.append("|---|---|---|---|")
L.append("| decode >= 30 x %s = %s frames/s | in memory, 1 thread | %s (x%.0f) | %s |" % (fmt(REFD), fmt(30 * REFD), fmt(dm), dm / REFD, verdict(dm >= 30 * REFD)))
L.append("| encode >= 100 x %s = %s frames/s | in memory, 1 thread | %s (x%.0f) | %s |" % (fmt(REFE), fmt(100 * REFE), fmt(em), em / REFE, verdict(em >= 100 * REFE)))
cf = copy.get(("copy_features", clips0))
if dN and cf: L.append("| whole-corpus decode <= 2 x copy | -j%d vs `cp -r` of the input | %.2f x | %s |" % (NPROC, dN[0] / cf, verdict(dN[0] <= 2 * cf)))
if d1 and cf: L.append("| | -j1 vs `cp -r` | %.2f x | %s |" % (d1[0] / cf, verdict(d1[0] <= 2 * cf)))
big = sorted({int(r[1]) for r in rows})
if len(big) > 1:
    for kind in ("decode", "encode"):
        a, b = res.get((kind, big[0], NPROC)), res.get((kind, big[-1], NPROC))
        if a and b:
            # Streamed, not gathered: the clips' data (about 210 KB a file) must not stay in memory; what
            # may grow is the list of file names and their outcomes (well under 1 KB a file).
            per_file = (b[2] - a[2]) * 1024.0 / (big[-1] - big[0])
            L.append("| peak RSS flat (%s): data streamed | %d vs %d clips, -j%d | %s MB vs %s MB (+%.0f bytes a file) | %s |" % (
                kind, big[0], big[-1], NPROC, mb(a[2]), mb(b[2]), per_file, verdict(per_file < 1024)))
L.append("")
L.append("File to file, `h3d convert` is bound by reading and writing: `cp -r` of the same input alone runs at "
         "%s frames/s, below 30 x the reference's in-memory decoding, so the speed-up targets are measured in "
         "memory and the whole-corpus figure against the copy." % fmt(clips0 * FRAMES / cf if cf else 0))
text = "\n".join(L) + "\n"
open(md, "w").write(text)
print(text)
EOF
[ "${H3D_BENCH_KEEP:-0}" = 1 ] || rm -rf "$W/features" "$W/joints" "$W/synth"  # the corpus (~0.5 GB)
echo "bench: table written to $OUT/results.md" >&2
