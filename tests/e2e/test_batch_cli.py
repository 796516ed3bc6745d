#!/usr/bin/env python3
"""`h3d convert` on a folder with damaged files among good ones, through the real program.

Checks: exit status 1 with damaged files, 0 with only good ones, 2 for usage errors; every good
file converted (a standard .npy of shape (T, 22, 3) float32), every bad one named with its reason
and given no output, no temporary left; the --summary JSON; --skip-existing (a second run skips
everything and leaves the outputs byte for byte); -j1 and -j2 give identical bytes; --shard K/3
gives a disjoint cover whose summaries `h3d merge-summaries` merges into one holding every file.
Needs only the standard library (numpy, when present, also loads the outputs).
Exit 0 = pass, 1 = failure (each failure printed).
"""

import ast
import json
import math
import os
import shutil
import struct
import subprocess
import sys

H3D = os.environ.get("H3D_BIN", "")
if not os.access(H3D, os.X_OK):
    print(f"h3d program not found: H3D_BIN={H3D!r}")
    sys.exit(1)

TMP = os.path.join(os.environ.get("H3D_TEST_TMP", "/tmp/h3d-tests"), "e2e_batch_cli")
shutil.rmtree(TMP, ignore_errors=True)
os.makedirs(TMP)

try:
    import numpy as np
except ImportError:
    np = None

failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print("FAIL:", what)
    return cond


def h3d(*args):
    return subprocess.run([H3D, *args], capture_output=True, text=True, errors="replace")


# --- .npy files written by hand (no numpy needed) -------------------------------------------------

def npy_bytes(descr, shape, data, fortran=False, version=1):
    header = f"{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {tuple(shape)!r}, }}"
    len_size = 2 if version == 1 else 4
    total = 8 + len_size + len(header) + 1
    header += " " * ((64 - total % 64) % 64) + "\n"
    fmt = "<H" if version == 1 else "<I"
    prefix = b"\x93NUMPY" + bytes([version, 0]) + struct.pack(fmt, len(header))
    return prefix + header.encode() + data


def clip_values(n, seed):
    return [0.3 * math.sin(0.01 * i + seed) + 0.01 * ((i * 7919 + seed) % 13) for i in range(n)]


def floats(values, code="<f"):
    return struct.pack(f"{code[0]}{len(values)}{code[1]}", *values)


def read_npy_header(path):
    """(version, descr, fortran_order, shape, data_offset, file_size), as numpy would read them."""
    with open(path, "rb") as f:
        raw = f.read()
    if raw[:6] != b"\x93NUMPY":
        raise ValueError("bad magic")
    major = raw[6]
    n = 2 if major == 1 else 4
    hlen = struct.unpack("<H" if n == 2 else "<I", raw[8:8 + n])[0]
    d = ast.literal_eval(raw[8 + n:8 + n + hlen].decode("latin1"))
    return (major, raw[7]), d["descr"], d["fortran_order"], d["shape"], 8 + n + hlen, len(raw)


def write(path, data):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb") as f:
        f.write(data)


def make_good(folder):
    """Good inputs: {relative path: frames}."""
    good = {
        "feat_f32.npy": (npy_bytes("<f4", (30, 263), floats(clip_values(30 * 263, 1))), 30),
        "feat_f64.npy": (npy_bytes("<f8", (12, 263), floats(clip_values(12 * 263, 2), "<d")), 12),
        "feat_be.npy": (npy_bytes(">f4", (9, 263), floats(clip_values(9 * 263, 3), ">f")), 9),
        "joints_f32.npy": (npy_bytes("<f4", (20, 22, 3), floats(clip_values(20 * 66, 4))), 20),
        "joints_fortran.npy": (npy_bytes("<f8", (7, 22, 3), floats(clip_values(7 * 66, 5), "<d"),
                                         fortran=True), 7),
        "sub/deep/feat_v2.npy": (npy_bytes("<f4", (5, 263), floats(clip_values(5 * 263, 6)),
                                           version=2), 5),
        "sub/joints_v3.npy": (npy_bytes("<f4", (6, 22, 3), floats(clip_values(6 * 66, 7)),
                                        version=3), 6),
    }
    for rel, (data, _) in good.items():
        write(os.path.join(folder, rel), data)
    return {rel: frames for rel, (_, frames) in good.items()}


def make_bad(folder):
    """Damaged inputs: {relative path: a part of the expected reason}."""
    base = npy_bytes("<f4", (20, 263), floats(clip_values(20 * 263, 8)))
    nan_values = clip_values(10 * 263, 9)
    nan_values[3 * 263 + 5] = float("nan")
    cut_dict = b"{'descr': '<f4', 'fortran_order': False, 'shape': (2,\n"  # no closing ')' and '}'
    bad = {
        "bad_truncated.npy": (base[:-10], "truncated data"),
        "bad_header_cut.npy": (base[:30], "truncated header"),
        "bad_empty.npy": (b"", "empty file"),
        "bad_magic.npy": (b"GIF89a" + bytes(200), "bad magic"),
        "bad_pickle.npy": (npy_bytes("|O", (2,), bytes(16)), "saved with allow_pickle"),
        "bad_header.npy": (b"\x93NUMPY\x01\x00" + struct.pack("<H", len(cut_dict)) + cut_dict +
                           bytes(8), "header does not parse"),
        "bad_extra.npy": (base + b"\0" * 4, "4 bytes follow the array data"),
        "bad_nan.npy": (npy_bytes("<f4", (10, 263), floats(nan_values)),
                        "contains NaN (first at frame 3)"),
        "bad_shape.npy": (npy_bytes("<f4", (4, 5), floats([0.0] * 20)),
                          "expected (T, 263) features or (T, 22, 3) joints"),
        "bad_zero_frames.npy": (npy_bytes("<f4", (0, 263), b""), "empty clip (0 frames)"),
        "sub/bad_dtype.npy": (npy_bytes("<c8", (2, 263), bytes(2 * 263 * 8)), "complex numbers"),
    }
    for rel, (data, _) in bad.items():
        write(os.path.join(folder, rel), data)
    return {rel: reason for rel, (_, reason) in bad.items()}


def files_below(folder):
    out = {}
    for d, _, names in os.walk(folder):
        for n in names:
            p = os.path.join(d, n)
            with open(p, "rb") as f:
                out[os.path.relpath(p, folder)] = f.read()
    return out


def hidden_below(folder):
    return [os.path.join(d, n) for d, dirs, names in os.walk(folder) for n in names + dirs
            if n.startswith(".")]


def load_summary(path):
    """The summary at `path`; a failure and an empty summary when it is missing or not JSON."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError) as e:
        check(False, f"summary {path}: {e}")
        keys = ("total", "ok", "failed", "skipped", "not_run", "frames")
        return {"command": None, "shard": None, "results": [], **{k: -1 for k in keys}}


# --- A folder with damaged files among good ones --------------------------------------------------

mixed = os.path.join(TMP, "mixed")
good = make_good(mixed)
bad = make_bad(mixed)
all_inputs = {os.path.join(mixed, rel) for rel in list(good) + list(bad)}

out1 = os.path.join(TMP, "out1")
s1 = os.path.join(TMP, "s1.json")
r = h3d("convert", "--to", "joints", mixed, "-o", out1, "-q", "-j", "2", "--summary", s1)
check(r.returncode == 1, f"mixed folder: exit {r.returncode}, expected 1; {r.stderr[-2000:]}")
for rel, frames in good.items():
    p = os.path.join(out1, rel)
    if not check(os.path.isfile(p), f"good {rel}: no output {p}"):
        continue
    version, descr, fortran, shape, offset, size = read_npy_header(p)
    check(version == (1, 0) and descr == "<f4" and not fortran and shape == (frames, 22, 3),
          f"good {rel}: output header {version} {descr} {fortran} {shape}")
    check(offset % 64 == 0 and size == offset + frames * 66 * 4,
          f"good {rel}: data offset {offset}, size {size}")
    if np is not None:
        a = np.load(p)
        check(a.dtype == np.float32 and a.shape == (frames, 22, 3) and np.isfinite(a).all(),
              f"good {rel}: numpy loads {a.dtype} {a.shape}")
for rel, reason in bad.items():
    path = os.path.join(mixed, rel)
    check(not os.path.exists(os.path.join(out1, rel)), f"bad {rel}: an output was written")
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith(f"failed: {path}: ")]
    check(len(lines) == 1 and reason in lines[0],
          f"bad {rel}: expected one line 'failed: {path}: ...{reason}...', got {lines}")
check(not hidden_below(out1), f"temporaries left in the output: {hidden_below(out1)}")
check(f"{len(good)} ok, {len(bad)} failed, 0 skipped" in r.stderr,
      f"summary line missing from stderr: {r.stderr[-500:]}")

# The --summary JSON.
if check(os.path.isfile(s1), "no summary written"):
    js = load_summary(s1)
    check(js["command"] == "convert --to joints" and js["shard"] == "",
          f"summary command/shard: {js['command']!r} {js['shard']!r}")
    check((js["total"], js["ok"], js["failed"], js["skipped"], js["not_run"]) ==
          (len(good) + len(bad), len(good), len(bad), 0, 0),
          f"summary counts: {[js[k] for k in ('total', 'ok', 'failed', 'skipped', 'not_run')]}")
    check(js["frames"] == sum(good.values()), f"summary frames {js['frames']}")
    check({e["input"] for e in js["results"]} == all_inputs, "summary inputs are not the inputs")
    for e in js["results"]:
        rel = os.path.relpath(e["input"], mixed)
        if rel in good:
            check(e["status"] == "ok" and e["output"] == os.path.join(out1, rel) and
                  e["frames"] == good[rel], f"summary entry of good {rel}: {e}")
        else:
            check(e["status"] == "failed" and e["output"] == "" and
                  e.get("error", "").startswith(e["input"] + ": ") and bad[rel] in e["error"],
                  f"summary entry of bad {rel}: {e}")

# --- Only good files: exit 0 ----------------------------------------------------------------------

clean = os.path.join(TMP, "clean")
make_good(clean)
out_clean = os.path.join(TMP, "out_clean")
r = h3d("convert", "--to", "joints", clean, "-o", out_clean, "-q")
check(r.returncode == 0, f"good files only: exit {r.returncode}, expected 0; {r.stderr[-1000:]}")
check(set(files_below(out_clean)) == set(good),
      f"good files only: outputs {sorted(files_below(out_clean))}")

# --- Usage errors: exit 2 -------------------------------------------------------------------------

usage = {
    "missing input": ["convert", "--to", "joints", os.path.join(TMP, "absent"), "-o", TMP + "/u"],
    "bad --shard 3/3": ["convert", "--to", "joints", clean, "-o", TMP + "/u", "--shard", "3/3"],
    "bad --shard x": ["convert", "--to", "joints", clean, "-o", TMP + "/u", "--shard", "x"],
    "bad --shard 1/0": ["convert", "--to", "joints", clean, "-o", TMP + "/u", "--shard", "1/0"],
    "no --to": ["convert", clean, "-o", TMP + "/u"],
    "bad --to": ["convert", "--to", "bones", clean, "-o", TMP + "/u"],
    "no -o": ["convert", "--to", "joints", clean],
    "no inputs": ["convert", "--to", "joints", "-o", TMP + "/u"],
}
for name, args in usage.items():
    r = h3d(*args)
    check(r.returncode == 2,
          f"usage error '{name}': exit {r.returncode}, expected 2; {r.stderr.strip()}")
check(not os.path.exists(TMP + "/u"), "a usage error still wrote outputs")
os.makedirs(os.path.join(TMP, "no_npy"))
r = h3d("convert", "--to", "joints", os.path.join(TMP, "no_npy"), "-o", TMP + "/u")
check(r.returncode == 2 and "no .npy files" in r.stderr, f"empty folder: exit {r.returncode}")

# --- --skip-existing ------------------------------------------------------------------------------

before = files_below(out_clean)
mtimes = {rel: os.stat(os.path.join(out_clean, rel)).st_mtime_ns for rel in before}
s_skip = os.path.join(TMP, "skip.json")
r = h3d("convert", "--to", "joints", clean, "-o", out_clean, "-q", "--skip-existing",
        "--summary", s_skip)
check(r.returncode == 0, f"--skip-existing: exit {r.returncode}")
js = load_summary(s_skip)
check((js["skipped"], js["ok"], js["failed"]) == (len(good), 0, 0),
      f"--skip-existing: skipped {js['skipped']}, ok {js['ok']}, failed {js['failed']}")
check(files_below(out_clean) == before, "--skip-existing changed the outputs")
check({rel: os.stat(os.path.join(out_clean, rel)).st_mtime_ns for rel in before} == mtimes,
      "--skip-existing rewrote outputs")

# --- Determinism: -j1 and -j2 give the same bytes -------------------------------------------------

runs = {}
for j in ("1", "2"):
    out = os.path.join(TMP, f"out_j{j}")
    summ = os.path.join(TMP, f"j{j}.json")
    r = h3d("convert", "--to", "joints", mixed, "-o", out, "-q", "-j", j, "--summary", summ)
    check(r.returncode == 1, f"-j{j}: exit {r.returncode}")
    js = load_summary(summ)
    for e in js["results"]:
        e["output"] = e["output"].replace(out, "OUT")
    runs[j] = (files_below(out), js["results"])
check(set(runs["1"][0]) == set(good), f"-j1 outputs: {sorted(runs['1'][0])}")
check(runs["1"][0] == runs["2"][0], "-j1 and -j2 outputs differ: " +
      str([k for k in runs["1"][0] if runs["1"][0][k] != runs["2"][0].get(k)]))
check(runs["1"][1] == runs["2"][1], "-j1 and -j2 summaries differ (apart from time and folder)")
check(runs["1"][0] == {k: v for k, v in files_below(out1).items()}, "-j1 and the first run differ")

# --- --shard K/3: a disjoint cover, merged back into one summary ----------------------------------

out_sh = os.path.join(TMP, "out_shards")
parts = []
seen = {}
for k in range(3):
    summ = os.path.join(TMP, f"shard{k}.json")
    r = h3d("convert", "--to", "joints", mixed, "-o", out_sh, "-q", "--shard", f"{k}/3",
            "--summary", summ)
    js = load_summary(summ)
    check(js["shard"] == f"{k}/3", f"shard {k}: summary shard {js['shard']!r}")
    expect_rc = 1 if js["failed"] else 0
    check(r.returncode == expect_rc, f"shard {k}: exit {r.returncode} with {js['failed']} failures")
    for e in js["results"]:
        check(e["input"] not in seen, f"{e['input']} is in shards {seen.get(e['input'])} and {k}")
        seen[e["input"]] = k
    parts.append(summ)
check(set(seen) == all_inputs, f"shards miss {sorted(all_inputs - set(seen))}")
check(len(set(seen.values())) > 1, "all files fell into one shard")
check(files_below(out_sh) == files_below(out1), "sharded outputs differ from the unsharded run")
merged = os.path.join(TMP, "merged.json")
r = h3d("merge-summaries", *parts, "-o", merged)
check(r.returncode == 1, f"merge-summaries with failures: exit {r.returncode}")
if check(os.path.isfile(merged), "merge-summaries wrote nothing"):
    js = load_summary(merged)
    check({e["input"] for e in js["results"]} == all_inputs, "merged summary lacks files")
    check((js["total"], js["ok"], js["failed"]) == (len(all_inputs), len(good), len(bad)),
          f"merged counts {js['total']} {js['ok']} {js['failed']}")
    check([e["input"] for e in js["results"]] == sorted(all_inputs), "merged results not sorted")
    first = {e["input"]: e for e in load_summary(s1)["results"]}
    for e in js["results"]:
        f = first[e["input"]]
        check(e["status"] == f["status"] and e.get("error") == f.get("error") and
              e["frames"] == f["frames"], f"merged entry differs from the unsharded run: {e}")

print(f"{len(failures)} failures")
sys.exit(1 if failures else 0)
