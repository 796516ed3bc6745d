#!/usr/bin/env python3
"""`h3d bvh import` and `h3d bvh export` through the real program.

Without ../shared/reference: the bundled motions (`h3d synth`) exported to BVH and imported back
(within 1e-4 m), features import and `h3d corpus check` on the result, --show-map, the batch
behaviour (exit 1 with malformed files among good ones, each named with its reason and given no
output, no temporaries, --summary, --skip-existing, --shard, -j1 = -j2 byte for byte) and usage
errors (exit 2).

With ../shared/reference (H3D_REFERENCE_DIR): the real capture files of bvh/ (CMU cgspeed BVH in
both namings, the CMU FBX, Bandai with the built-in map and with the same map as a user FILE):
(T, 22, 3) float32 at 20 fps with T from the clip's duration, plausible bone lengths (each within
[0.5, 1.6] of HumanML3D's target length), feet on the floor and frame 0 facing +Z after `h3d convert
--to features` and decoding, decode(encode) equal to the encoder's global positions (the NumPy peer,
tests/peer/humanml3d_ref.py) within 1e-4 m, `h3d corpus check` clean on an imported root; and
export -> import round trips of humanml3d/new_joints/*.npy (and of decoded new_joint_vecs) within
1e-4 m.

Environment: H3D_BIN, H3D_TEST_TMP, H3D_REFERENCE_DIR. Exit 0 = pass, 1 = failure, 77 = nothing
could run (no numpy).
"""

import json
import os
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "peer"))

try:
    import numpy as np
    import humanml3d_ref as peer
except ImportError as e:  # pragma: no cover
    print("skip: %s" % e)
    sys.exit(77)

H3D = os.environ.get("H3D_BIN", "")
if not os.access(H3D, os.X_OK):
    print(f"h3d program not found: H3D_BIN={H3D!r}")
    sys.exit(1)
REF = os.environ.get("H3D_REFERENCE_DIR", "")
REF = REF if REF and os.path.isdir(os.path.join(REF, "bvh")) else ""
TMP = os.path.join(os.environ.get("H3D_TEST_TMP", "/tmp/h3d-tests"), "e2e_bvh_cli")
shutil.rmtree(TMP, ignore_errors=True)
os.makedirs(TMP)

ROUND_TRIP_TOL = 1e-4  # m
TARGET = np.array([0, 0.1030740, 0.1098834, 0.1315682, 0.3936232, 0.3901882, 0.1431902, 0.4324330,
                   0.4256434, 0.0573647, 0.1433818, 0.1494191, 0.2193600, 0.1374868, 0.1433828,
                   0.1030392, 0.1316140, 0.1229844, 0.2568399, 0.2630919, 0.2660118, 0.2698763])
PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]

failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print("FAIL:", what)
    return cond


def h3d(*args):
    return subprocess.run([H3D, *map(str, args)], capture_output=True, text=True, errors="replace")


def path(*p):
    return os.path.join(TMP, *p)


def npys(root):
    out = {}
    for d, _, fs in os.walk(root):
        for f in fs:
            if f.endswith(".npy"):
                out[os.path.relpath(os.path.join(d, f), root)] = os.path.join(d, f)
    return out


def temporaries(root):
    return [os.path.join(d, f) for d, _, fs in os.walk(root) for f in fs if f.startswith(".")]


def bone_ratios(j):
    lens = np.array([np.median(np.linalg.norm(j[:, c] - j[:, PARENTS[c]], axis=-1))
                     for c in range(1, 22)])
    return lens / TARGET[1:]


# --- Round trips of the bundled motions ------------------------------------------------------------

def bundled_round_trip():
    r = h3d("synth", "-o", path("synth"))
    if not check(r.returncode == 0, f"h3d synth failed: {r.stderr}"):
        return
    for units, order in (("cm", "ZXY"), ("m", "ZYX")):
        out = path(f"bvh_{units}")
        r = h3d("bvh", "export", path("synth"), "-o", out, "--units", units, "--order", order, "-q")
        check(r.returncode == 0, f"export --units {units}: rc {r.returncode} {r.stderr}")
        bvhs = sorted(f for f in os.listdir(out) if f.endswith(".bvh"))
        motions = sorted(f[:-4] for f in os.listdir(path("synth", "new_joints")) if f.endswith(".npy"))
        check(len(motions) >= 32 and [f[:-4] for f in bvhs] == motions,
              f"export wrote one BVH per bundled motion: {bvhs}")
        back = path(f"back_{units}")
        r = h3d("bvh", "import", out, "-o", back, "-q")
        check(r.returncode == 0, f"import of exported BVH: rc {r.returncode} {r.stderr}")
        for f in bvhs:
            a = np.load(path("synth", "new_joints", f[:-4] + ".npy"))
            b = np.load(os.path.join(back, "new_joints", f[:-4] + ".npy"))
            if check(a.shape == b.shape and b.dtype == np.float32,
                     f"{f}: {a.shape} -> {b.shape} {b.dtype}"):
                err = np.abs(a.astype(np.float64) - b).max()
                check(err < ROUND_TRIP_TOL, f"{f} ({units}, {order}): round trip error {err:.3g} m")
                print(f"round trip {f} {units} {order}: {err:.2e} m")


def features_and_corpus_check():
    out = path("feat")
    r = h3d("bvh", "import", path("bvh_cm"), "-o", out, "--to", "features", "-q")
    check(r.returncode == 0, f"import --to features: {r.stderr}")
    v, j = npys(os.path.join(out, "new_joint_vecs")), npys(os.path.join(out, "new_joints"))
    n = len([f for f in os.listdir(path("bvh_cm")) if f.endswith(".bvh")])
    check(len(v) == n and sorted(v) == sorted(j), f"features and joints pairs: {sorted(v)} {sorted(j)}")
    for k in v:
        f, g = np.load(v[k]), np.load(j[k])
        check(f.shape[1] == 263 and g.shape == (f.shape[0], 22, 3), f"{k}: {f.shape} {g.shape}")
        d = peer.decode(f.astype(np.float64))
        check(np.abs(d - g).max() < 1e-5, f"{k}: new_joints is not the decoding of new_joint_vecs")
    r = h3d("corpus", "check", out)
    check(r.returncode == 0 and " 0 errors" in r.stdout + r.stderr,
          f"corpus check of an imported root: rc {r.returncode} {r.stdout} {r.stderr}")


def show_map():
    r = h3d("bvh", "import", "--show-map", os.path.join(path("bvh_cm"), "h3d_squat.bvh"))
    check(r.returncode == 0 and "map smpl" in r.stdout and "left_wrist" in r.stdout,
          f"--show-map: {r.stdout} {r.stderr}")


# --- Batch behaviour and errors --------------------------------------------------------------------

def batch_behaviour():
    src = path("bvh_cm")
    mixed = path("mixed")
    shutil.copytree(src, mixed)
    good = sorted(f for f in os.listdir(mixed) if f.endswith(".bvh"))
    text = open(os.path.join(mixed, good[0])).read()
    head, motion = text.split("MOTION")
    lines = motion.strip().split("\n")
    data = lines[2:]
    bad = {
        "zero_frames.bvh": (head + "MOTION\nFrames: 0\nFrame Time: 0.05\n", "no frames"),
        "nan.bvh": (head + "MOTION\n" + lines[0] + "\n" + lines[1] + "\n" +
                    "\n".join([data[0].replace(data[0].split()[4], "nan", 1)] + data[1:]) + "\n",
                    "is NaN"),
        "short_line.bvh": (head + "MOTION\n" + lines[0] + "\n" + lines[1] + "\n" +
                           "\n".join([" ".join(data[0].split()[:-1])] + data[1:]) + "\n",
                           "values, the hierarchy has"),
        "channel.bvh": (text.replace("Xrotation", "Wrotation", 1), "unknown channel 'Wrotation'"),
        "no_wrist.bvh": (text.replace("left_wrist", "left_palm"), "cannot place left_wrist"),
        "garbage.fbx": ("not a motion file\n", "cannot import"),
    }
    for name, (t, _) in bad.items():
        with open(os.path.join(mixed, name), "w") as f:
            f.write(t)
    out = path("mixed_out")
    r = h3d("bvh", "import", mixed, "-o", out, "--summary", path("s.json"), "-q")
    check(r.returncode == 1, f"mixed folder: exit {r.returncode}, expected 1")
    for name, (_, why) in bad.items():
        lines_ = [l for l in r.stderr.splitlines() if l.startswith("failed:") and name in l]
        check(lines_ and why in lines_[0], f"{name}: expected a failure with '{why}', got {lines_}")
        check(not os.path.exists(os.path.join(out, "new_joints", name[:-4] + ".npy")),
              f"{name}: an output was written for a failed file")
    check(sorted(npys(out)) == sorted("new_joints/" + g[:-4] + ".npy" for g in good),
          f"outputs: {sorted(npys(out))}")
    check(not temporaries(out), f"temporaries left: {temporaries(out)}")
    s = json.load(open(path("s.json")))
    check(s["ok"] == len(good) and s["failed"] == len(bad) and s["command"].startswith("h3d bvh import"),
          f"summary: ok {s['ok']} failed {s['failed']} command {s['command']}")
    # --skip-existing: everything done is skipped, outputs untouched.
    before = {k: open(v, "rb").read() for k, v in npys(out).items()}
    r = h3d("bvh", "import", src, "-o", out, "--skip-existing", "--summary", path("s2.json"), "-q")
    s2 = json.load(open(path("s2.json")))
    check(r.returncode == 0 and s2["skipped"] == len(good), f"--skip-existing: {r.returncode} {s2['skipped']}")
    check(before == {k: open(v, "rb").read() for k, v in npys(out).items()}, "--skip-existing changed outputs")
    # -j1 and -j2 give the same bytes; two shards cover everything once.
    h3d("bvh", "import", src, "-o", path("j1"), "-j", "1", "-q")
    h3d("bvh", "import", src, "-o", path("j2"), "-j", "2", "-q")
    a, b = npys(path("j1")), npys(path("j2"))
    check(sorted(a) == sorted(b) and all(open(a[k], "rb").read() == open(b[k], "rb").read() for k in a),
          "-j1 and -j2 outputs differ")
    seen = []
    for k in range(2):
        h3d("bvh", "import", src, "-o", path("shards"), "--shard", f"{k}/2", "--summary",
            path(f"sh{k}.json"), "-q")
        seen += [x["input"] for x in json.load(open(path(f"sh{k}.json")))["results"]]
    check(sorted(seen) == sorted(os.path.join(src, g) for g in good), f"shards: {seen}")
    # export: a bad clip among good ones.
    np.save(os.path.join(path("synth"), "bad_shape.npy"), np.zeros((10, 5), np.float32))
    nanclip = np.load(path("synth", "new_joints", good[0][:-4] + ".npy"))
    nanclip[3, 4, 1] = np.nan
    np.save(os.path.join(path("synth"), "nan_clip.npy"), nanclip)
    r = h3d("bvh", "export", os.path.join(path("synth"), "bad_shape.npy"),
            os.path.join(path("synth"), "nan_clip.npy"),
            path("synth", "new_joints", good[0][:-4] + ".npy"), "-o", path("ex_mixed"), "-q")
    check(r.returncode == 1, f"export with bad clips: exit {r.returncode}")
    check("bad_shape.npy: expected (T, 263) features or (T, 22, 3) joints" in r.stderr, r.stderr)
    check("nan_clip.npy: contains NaN (first at frame 3)" in r.stderr, r.stderr)
    check(sorted(os.listdir(path("ex_mixed"))) == [good[0]], f"export outputs {os.listdir(path('ex_mixed'))}")


def usage_errors():
    cases = [
        ("bvh",),
        ("bvh", "import"),
        ("bvh", "import", path("bvh_cm"), "-o", path("u"), "--map", "no-such-map"),
        ("bvh", "import", path("bvh_cm"), "-o", path("u"), "--units", "furlong"),
        ("bvh", "import", path("bvh_cm"), "-o", path("u"), "--to", "angles"),
        ("bvh", "import", path("bvh_cm"), "-o", path("u"), "--shard", "2/2"),
        ("bvh", "import", path("does-not-exist"), "-o", path("u")),
        ("bvh", "import", path("bvh_cm")),
        ("bvh", "export", path("synth"), "-o", path("u"), "--order", "XXY"),
        ("bvh", "export", path("synth")),
    ]
    for c in cases:
        r = h3d(*c)
        check(r.returncode == 2, f"{' '.join(c[:3])} ...: exit {r.returncode}, expected 2 ({r.stderr.strip()[:200]})")
    r = h3d("bvh", "import", "--help")
    check(r.returncode == 0 and "--map" in r.stdout and "--resample" in r.stdout, "import --help")
    r = h3d("bvh", "export", "--help")
    check(r.returncode == 0 and "--units" in r.stdout, "export --help")


# --- The real capture files ------------------------------------------------------------------------

def import_reference():
    bvh = os.path.join(REF, "bvh")
    # name: (input, options, source frames after a dropped frame 0, source fps, map)
    cases = {
        "01_01": (os.path.join(bvh, "cmu-motionbuilder", "01_01.bvh"), [], 2751, 120, "cmu"),
        "131_01": (os.path.join(bvh, "cmu-3dsmax", "131_01.bvh"), [], 994, 120, "cmu"),
        "131_03": (os.path.join(bvh, "cmu-3dsmax", "131_03.bvh"), [], 1102, 120, "cmu"),
        "07_01_cmu": (os.path.join(bvh, "cmu-fbx", "07_01_cmu.fbx"), [], 316, 120, "cmu"),
        "dataset-1_kick_normal_001": (os.path.join(bvh, "bandai", "dataset-1_kick_normal_001.bvh"),
                                      [], 358, 30, "bandai"),
    }
    root = path("ref_import")
    for name, (src, opts, frames, fps, mp) in cases.items():
        r = h3d("bvh", "import", src, "-o", root, "-q", "--summary", path(name + ".json"), *opts)
        if not check(r.returncode == 0, f"import {name}: rc {r.returncode} {r.stderr}"):
            continue
        w = " ".join(json.load(open(path(name + ".json")))["results"][0].get("warnings", []))
        check(f"joint map auto: '{mp}'" in w, f"{name}: auto did not report map {mp}: {w}")
        j = np.load(os.path.join(root, "new_joints", name + ".npy"))
        want_t = int(np.floor((frames - 1) / fps * 20 + 1e-6)) + 1
        check(j.dtype == np.float32 and j.shape == (want_t, 22, 3),
              f"{name}: {j.shape} {j.dtype}, expected ({want_t}, 22, 3) float32")
        ratios = bone_ratios(j.astype(np.float64))
        check(ratios.min() > 0.5 and ratios.max() < 1.6,
              f"{name}: bone length / target in [{ratios.min():.2f}, {ratios.max():.2f}]")
        print(f"{name}: {j.shape}, bone/target {ratios.min():.2f}..{ratios.max():.2f} "
              f"(median {np.median(ratios):.2f})")
    # Encoded with h3d convert, then decoded: floor, facing, and the encoder's global positions.
    r = h3d("convert", "--to", "features", root, "-o", path("ref_feat"), "-q")
    check(r.returncode == 0, f"convert --to features of the imports: {r.stderr}")
    r = h3d("convert", "--to", "joints", path("ref_feat"), "-o", path("ref_dec"), "-q")
    check(r.returncode == 0, f"convert --to joints: {r.stderr}")
    for name in cases:
        raw = np.load(os.path.join(root, "new_joints", name + ".npy")).astype(np.float64)
        dec = np.load(os.path.join(path("ref_dec"), "new_joints", name + ".npy")).astype(np.float64)
        g = peer.global_positions(raw)
        err = np.abs(dec - g[:-1]).max()
        check(err < 1e-4, f"{name}: decode(encode) vs the encoder's global positions: {err:.3g} m")
        feet = dec[:, [7, 8, 10, 11], 1]
        check(abs(feet.min()) < 1e-3, f"{name}: lowest foot at {feet.min():.4f} m, not on the floor")
        toes = dec[0, 10] - dec[0, 7] + dec[0, 11] - dec[0, 8]
        across = dec[0, 1] - dec[0, 2]
        check(toes[2] > 2 * abs(toes[0]) and across[0] > 0,
              f"{name}: frame 0 does not face +Z (toes {toes}, left-right hip {across})")
        print(f"{name}: decode(encode) - global {err:.2e} m, lowest foot {feet.min():.1e} m, "
              f"toes {np.round(toes / np.linalg.norm(toes), 2)}")
    # corpus check on an imported root with features.
    r = h3d("bvh", "import", os.path.join(bvh, "cmu-motionbuilder"), os.path.join(bvh, "cmu-3dsmax"),
            "-o", path("ref_root"), "--to", "features", "-q")
    check(r.returncode == 0, f"import --to features: {r.stderr}")
    r = h3d("corpus", "check", path("ref_root"))
    check(r.returncode == 0 and " 0 errors" in r.stdout + r.stderr, f"corpus check: {r.stdout} {r.stderr}")
    # The Bandai map as a user FILE gives the same joints as the built-in one.
    mp = os.path.join(os.environ.get("H3D_SOURCE_DIR", os.path.join(HERE, "..", "..")), "data",
                      "joint_maps", "bandai.map")
    user = path("my_bandai.map")
    shutil.copy(mp, user)
    src = os.path.join(bvh, "bandai", "dataset-2_raise-up-both-hands_normal_001.bvh")
    r1 = h3d("bvh", "import", src, "-o", path("bandai_builtin"), "--map", "bandai", "-q")
    r2 = h3d("bvh", "import", src, "-o", path("bandai_file"), "--map", user, "-q")
    check(r1.returncode == 0 and r2.returncode == 0, f"bandai maps: {r1.stderr} {r2.stderr}")
    f = "new_joints/dataset-2_raise-up-both-hands_normal_001.npy"
    check(open(path("bandai_builtin", f), "rb").read() == open(path("bandai_file", f), "rb").read(),
          "the map file and the built-in map differ")


def export_reference():
    nj = os.path.join(REF, "humanml3d", "new_joints")
    if not os.path.isdir(nj):
        print("skip: no humanml3d/new_joints in the reference")
        return
    r = h3d("bvh", "export", nj, "-o", path("ref_bvh"), "-q")
    check(r.returncode == 0, f"export of the reference clips: {r.stderr}")
    r = h3d("bvh", "import", path("ref_bvh"), "-o", path("ref_back"), "-q")
    check(r.returncode == 0, f"import of the exported reference clips: {r.stderr}")
    worst = 0.0
    for f in sorted(os.listdir(nj)):
        a = np.load(os.path.join(nj, f)).astype(np.float64)
        b = np.load(os.path.join(path("ref_back"), "new_joints", f)).astype(np.float64)
        if check(a.shape == b.shape, f"{f}: {a.shape} -> {b.shape}"):
            err = np.abs(a - b).max()
            worst = max(worst, err)
            check(err < ROUND_TRIP_TOL, f"{f}: export -> import error {err:.3g} m")
    print(f"reference export -> import: worst {worst:.2e} m")
    vecs = os.path.join(REF, "humanml3d", "new_joint_vecs", "012314.npy")
    if os.path.exists(vecs):  # features are decoded before export
        r = h3d("bvh", "export", vecs, "-o", path("ref_vec_bvh"), "-q")
        r2 = h3d("bvh", "import", path("ref_vec_bvh", "012314.bvh"), "-o", path("ref_vec_back"), "-q")
        check(r.returncode == 0 and r2.returncode == 0, f"export of features: {r.stderr} {r2.stderr}")
        a = np.load(os.path.join(nj, "012314.npy")).astype(np.float64)
        b = np.load(path("ref_vec_back", "new_joints", "012314.npy")).astype(np.float64)
        check(a.shape == b.shape and np.abs(a - b).max() < ROUND_TRIP_TOL, "features export round trip")


bundled_round_trip()
features_and_corpus_check()
show_map()
batch_behaviour()
usage_errors()
if REF:
    import_reference()
    export_reference()
else:
    print("note: ../shared/reference/bvh is absent (H3D_REFERENCE_DIR): real capture files not tested")

if failures:
    print(f"{len(failures)} failure(s)")
    sys.exit(1)
print("all bvh CLI checks passed")
