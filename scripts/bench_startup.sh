#!/usr/bin/env bash
# Start-up time of the h3d program: median whole-process wall time of small commands, with
# /usr/bin/python3 -c pass and /bin/true as yardsticks, run interleaved (each round runs every
# command once) so that load on the machine affects them alike. Also counts the shared objects h3d
# loads at start (ldd). Usage: scripts/bench_startup.sh [RUNS] (default 30); H3D_BIN=path/to/h3d.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-30}
H3D=${H3D_BIN:-build/release/cli/h3d}
PY=/usr/bin/python3
[ -x "$H3D" ] || { echo "bench_startup: $H3D missing; build first (scripts/build.sh)" >&2; exit 1; }
[ -x "$PY" ] || { echo "bench_startup: $PY missing" >&2; exit 1; }
H3D=$(readlink -f "$H3D")
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT

# Inputs: one short synthetic clip (joints, then features), its angles and a URDF-free export.
"$H3D" synth -o "$W/root" >/dev/null
clip=$(find "$W/root/new_joints" -name '*.npy' | head -1)
"$H3D" convert "$clip" --to features -o "$W/feat" -q >/dev/null
feat=$(find "$W/feat" -name '*.npy' | head -1)
"$H3D" map "$clip" --method net -o "$W/map" -q >/dev/null 2>&1
angles=$(find "$W/map" -name '*.npy' -path '*angles*' | head -1)
[ -n "$angles" ] || angles=$(find "$W/map" -name '*.npy' | head -1)

echo "h3d: $H3D"
echo "shared objects loaded at start (ldd | wc -l): $(ldd "$H3D" | wc -l)"
echo "NEEDED entries: $(readelf -d "$H3D" | grep -c NEEDED)"
echo

"$PY" - "$RUNS" "$H3D" "$W" "$clip" "$feat" "$angles" <<'PYEOF'
import os, statistics, subprocess, sys, time
runs, h3d, w, clip, feat, angles = int(sys.argv[1]), *sys.argv[2:]
cmds = [
    ("h3d --help", [h3d, "--help"]),
    ("h3d convert --to joints (1 file)", [h3d, "convert", feat, "--to", "joints", "-o", w + "/o_conv", "-q"]),
    ("h3d spec (1 clip)", [h3d, "spec", clip, "-o", w + "/o_spec", "-q"]),
    ("h3d fk (1 clip)", [h3d, "fk", angles, "-o", w + "/o_fk", "-q"]),
    ("h3d map --method net (1 clip)", [h3d, "map", clip, "--method", "net", "-o", w + "/o_map", "-q"]),
    ("h3d export (1 clip)", [h3d, "export", angles, "-o", w + "/o_exp", "-q"]),
    ("/usr/bin/python3 -c pass", ["/usr/bin/python3", "-c", "pass"]),
    ("/bin/true", ["/bin/true"]),
]
times = {name: [] for name, _ in cmds}
for name, c in cmds:  # warm the page cache, check that every command works
    r = subprocess.run(c, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if r.returncode != 0:
        sys.exit("bench_startup: %s failed: %s" % (name, r.stderr.decode()[-500:]))
for _ in range(runs):
    for name, c in cmds:
        t0 = time.perf_counter_ns()
        subprocess.run(c, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times[name].append((time.perf_counter_ns() - t0) / 1e6)
py = statistics.median(times["/usr/bin/python3 -c pass"])
print("%-34s %9s %9s %9s %8s" % ("command (%d runs each)" % runs, "median", "min", "max", "/python"))
for name, _ in cmds:
    t = times[name]
    print("%-34s %6.1f ms %6.1f ms %6.1f ms %7.2fx" % (name, statistics.median(t), min(t), max(t),
                                                     statistics.median(t) / py))
PYEOF
