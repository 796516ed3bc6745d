#!/usr/bin/env python3
"""`h3d import` through the real program: generator outputs -> a HumanML3D root.

Checks, with inputs written by numpy from the reference corpus's joints and features where
$H3D_REFERENCE_DIR/humanml3d is there (else from `h3d synth`'s motions, said so):
1. an MDM-like results.npy (np.save of a dict: motion (N,22,3,T) float32 padded to 196 frames,
   text, lengths, num_samples 2, num_repetitions 3; entries repetition-major as MDM's
   sample/generate.py writes them) becomes STEM_sampleSS_repRR clips: joints equal to the input's
   first `length` frames exactly (float32), features equal bit for bit to `h3d convert --to
   features` of those joints, captions `text##0.0#0.0`, all.txt in order;
2. a normalised batched (N,196,263) float32 array (the reference's Mean/Std) with --denorm and
   --lengths imports to joints equal to `h3d convert --to joints` of the unnormalised features
   within 1e-5;
3. joint arrays (N,T,22,3) with --lengths and one --text per clip, and (T,22,3) with one --text,
   imported into the same root: all.txt keeps the earlier ids and adds these;
4. a batch with a results.npy whose pickle calls os.system, a truncated results.npy, a truncated
   array and garbage among good inputs: exit 1, each bad one named with its problem, no file of
   theirs, the good ones written, the marker file the pickle would create never created, no
   temporary file left;
5. two results.npy of the same name: the second one's ids get the stem results-2 (said);
6. usage errors exit 2; --summary lists each input's clips;
7. `h3d corpus check` finds no error in the result, and `h3d pipeline` (where built) maps it.
Debian's python3 with numpy (exit 77 = skipped without it). Exit 0 = pass, 1 = failure.
"""

import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import h3dtest  # noqa: E402
from h3dtest import H3D, check, finish, h3d  # noqa: E402

try:
    import numpy as np
except ImportError:
    print("numpy is not installed for this python3 (Debian's python3-numpy): test skipped")
    sys.exit(77)

h3dtest.require_h3d()
TMP = h3dtest.scratch("e2e_import")
REF = os.path.join(os.environ.get("H3D_REFERENCE_DIR", ""), "humanml3d")
HAVE_REF = all(os.path.isdir(os.path.join(REF, d)) for d in ("new_joints", "new_joint_vecs")) and \
    os.path.isfile(os.path.join(REF, "Mean.npy"))
PAD = 196


def run_in(cwd, *args):
    return subprocess.run([H3D, *args], capture_output=True, text=True, errors="replace", cwd=cwd)


def ids_of(root):
    with open(os.path.join(root, "all.txt")) as f:
        return [line.strip() for line in f if line.strip()]


def read_bytes(path):
    with open(path, "rb") as f:
        return f.read()


def object_npy(payload):
    """A .npy of dtype object (shape ()) followed by `payload`, written by hand."""
    header = "{'descr': '|O', 'fortran_order': False, 'shape': (), }"
    header += " " * ((64 - (10 + len(header) + 1) % 64) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + payload


# --- Source motions ------------------------------------------------------------------------------

if HAVE_REF:
    print("sources: the reference corpus", REF)
    names = sorted(n[:-4] for n in os.listdir(os.path.join(REF, "new_joints")) if n.endswith(".npy"))
    joints_src = [np.load(os.path.join(REF, "new_joints", n + ".npy")).astype(np.float32) for n in names]
    feats_src = [np.load(os.path.join(REF, "new_joint_vecs", n + ".npy")) for n in names]
    mean = np.load(os.path.join(REF, "Mean.npy"))
    std = np.load(os.path.join(REF, "Std.npy"))
    mean_path, std_path = os.path.join(REF, "Mean.npy"), os.path.join(REF, "Std.npy")
else:
    print("sources: h3d synth's motions ($H3D_REFERENCE_DIR/humanml3d is absent: the reference "
          "corpus part is skipped)")
    syn = os.path.join(TMP, "synth")
    r = h3d("synth", "-o", syn)
    check(r.returncode == 0, f"h3d synth: {r.stderr}")
    conv = os.path.join(TMP, "synth_features")
    r = h3d("convert", "--to", "features", "-q", syn, "-o", conv)
    check(r.returncode == 0, f"h3d convert of the synth motions: {r.stderr}")
    names = ["h3d_walk_and_turn", "h3d_boxing", "h3d_squat", "h3d_wave_right_hand"]
    joints_src = [np.load(os.path.join(syn, "new_joints", n + ".npy")) for n in names]
    feats_src = [np.load(os.path.join(conv, "new_joint_vecs", n + ".npy")) for n in names]
    allf = np.concatenate(feats_src).astype(np.float64)
    mean, std = allf.mean(0), allf.std(0) + 0.05
    mean_path, std_path = os.path.join(TMP, "Mean.npy"), os.path.join(TMP, "Std.npy")
    np.save(mean_path, mean)
    np.save(std_path, std)
K = len(joints_src)


def padded(clip, length):
    """clip[:length] padded to PAD frames by repeating its last kept frame (as a generator would
    fill them with motion of its own)."""
    c = clip[:length]
    return np.concatenate([c, np.repeat(c[-1:], PAD - length, axis=0)])


# --- 1. MDM's results.npy -------------------------------------------------------------------------

S, R = 2, 3
N = S * R
motion = np.zeros((N, 22, 3, PAD), np.float32)
lengths, texts, expected = [], [], {}
for rep in range(R):
    for s in range(S):
        i = rep * S + s
        src = joints_src[(s + 2 * rep) % K] + np.float32([0.01 * i, 0, 0.02 * i])
        length = min(len(src), PAD) - 7 * rep - s
        motion[i] = padded(src, length).transpose(1, 2, 0)
        lengths.append(length)
        texts.append(f"a person does motion {s}")  # MDM repeats a sample's text in every repetition
        expected[f"results_sample{s:02d}_rep{rep:02d}"] = (src[:length], texts[-1])
mdm_dir = os.path.join(TMP, "mdm_run")
os.makedirs(mdm_dir)
results = os.path.join(mdm_dir, "results.npy")
np.save(results, {"motion": motion, "text": texts, "lengths": np.array(lengths),
                  "num_samples": S, "num_repetitions": R})

OUT = os.path.join(TMP, "out")
summary_path = os.path.join(TMP, "summary.json")
r = h3d("import", results, "-o", OUT, "--summary", summary_path)
check(r.returncode == 0, f"import of results.npy exits 0 (got {r.returncode}): {r.stderr}")
order = [f"results_sample{s:02d}_rep{rep:02d}" for s in range(S) for rep in range(R)]
check(ids_of(OUT) == order, f"all.txt lists the clips samples major: {ids_of(OUT)}")
for cid, (want, caption) in expected.items():
    p = os.path.join(OUT, "new_joints", cid + ".npy")
    if not check(os.path.isfile(p), f"{cid}: joints written"):
        continue
    got = np.load(p)
    check(got.dtype == np.float32 and got.shape == want.shape,
          f"{cid}: joints {got.dtype} {got.shape}, want float32 {want.shape} (cut to its length)")
    check(got.shape == want.shape and np.array_equal(got, want),
          f"{cid}: joints equal the input's (entry rep * num_samples + sample)")
    f = np.load(os.path.join(OUT, "new_joint_vecs", cid + ".npy"))
    check(f.dtype == np.float32 and f.shape == (len(want) - 1, 263), f"{cid}: features {f.shape}")
    with open(os.path.join(OUT, "texts", cid + ".txt")) as fh:
        cap = fh.read()
    check(cap == f"{caption}##0.0#0.0\n", f"{cid}: caption line {cap!r}")
conv = os.path.join(TMP, "conv_mdm")
r = h3d("convert", "--to", "features", "-q", os.path.join(OUT, "new_joints"), "-o", conv)
check(r.returncode == 0, f"convert --to features of the imported joints: {r.stderr}")
for cid in order:
    a, b = os.path.join(OUT, "new_joint_vecs", cid + ".npy"), os.path.join(conv, cid + ".npy")
    check(os.path.isfile(b) and read_bytes(a) == read_bytes(b),
          f"{cid}: features are `h3d convert --to features` of the joints, bit for bit")
with open(summary_path) as fh:
    summ = json.load(fh)
check(summ["command"] == "import" and summ["ok"] == 1 and summ["results"][0]["clips"] == order,
      f"--summary lists the input and its clips: {summ}")

# The same results written with every pickle protocol MDM's numpy may use (2-5; np.save's own is 3
# or 4): the header by hand, then pickle.dumps of the 0-d object array.
import pickle
obj = np.empty((), dtype=object)
obj[()] = {"motion": motion, "text": texts, "lengths": np.array(lengths), "num_samples": S,
           "num_repetitions": R}
for proto in (2, 3, 4, 5):
    pdir = os.path.join(TMP, f"proto{proto}")
    os.makedirs(pdir)
    pres = os.path.join(pdir, "results.npy")
    with open(pres, "wb") as fh:
        fh.write(object_npy(pickle.dumps(obj, protocol=proto)))
    check(np.load(pres, allow_pickle=True)[()]["num_samples"] == S, f"protocol {proto}: numpy reads the file")
    pout = os.path.join(TMP, f"proto{proto}_out")
    r = h3d("import", pres, "-o", pout, "-q")
    check(r.returncode == 0, f"protocol {proto}: import exits 0 ({r.stderr})")
    same = all(os.path.isfile(os.path.join(pout, "new_joints", cid + ".npy")) and
               read_bytes(os.path.join(pout, "new_joints", cid + ".npy")) ==
               read_bytes(os.path.join(OUT, "new_joints", cid + ".npy")) for cid in order)
    check(same, f"protocol {proto}: the same joints, bit for bit, as np.save's file")

# --- 2. Normalised batched features ---------------------------------------------------------------

flen = [min(len(f), PAD) for f in feats_src]
batch = np.zeros((K, PAD, 263), np.float32)
unnorm = []
for k, f in enumerate(feats_src):
    x = f[:flen[k]].astype(np.float32)
    unnorm.append(x)
    batch[k, :flen[k]] = ((x - mean) / std).astype(np.float32)
gen = os.path.join(TMP, "gen", "gen.npy")
os.makedirs(os.path.dirname(gen))
np.save(gen, batch)
np.save(os.path.join(TMP, "gen_len.npy"), np.array(flen, np.int64))
OUT2 = os.path.join(TMP, "out_feats")
r = h3d("import", gen, "-o", OUT2, "--denorm", mean_path, std_path, "--lengths",
        os.path.join(TMP, "gen_len.npy"), "--text", "a generated motion")
check(r.returncode == 0, f"import of normalised features exits 0 (got {r.returncode}): {r.stderr}")
check(ids_of(OUT2) == [f"gen_{k:02d}" for k in range(K)], f"ids gen_00..: {ids_of(OUT2)}")
un_dir = os.path.join(TMP, "unnorm")
os.makedirs(un_dir)
for k in range(K):
    np.save(os.path.join(un_dir, f"gen_{k:02d}.npy"), unnorm[k])
dec = os.path.join(TMP, "dec")
r = h3d("convert", "--to", "joints", "-q", un_dir, "-o", dec)
check(r.returncode == 0, f"convert --to joints of the unnormalised features: {r.stderr}")
worst = 0.0
for k in range(K):
    got = np.load(os.path.join(OUT2, "new_joints", f"gen_{k:02d}.npy"))
    want = np.load(os.path.join(dec, f"gen_{k:02d}.npy"))
    if check(got.shape == want.shape == (flen[k], 22, 3), f"gen_{k:02d}: shape {got.shape}"):
        worst = max(worst, float(np.abs(got.astype(np.float64) - want).max()))
check(worst <= 1e-5, f"denormalised, decoded joints within 1e-5 of convert's (max {worst:.3g})")
print(f"normalised features: joints within {worst:.2g} of h3d convert's")
# The same with a comma list and a single (T,263) clip: its id is the stem.
single = os.path.join(TMP, "single_feats.npy")
np.save(single, batch[0])
r = h3d("import", single, "-o", OUT2, "--denorm", mean_path, std_path, "--lengths", str(flen[0]),
        "--text", "one clip")
check(r.returncode == 0, f"import of one (T,263) clip: {r.stderr}")
got = np.load(os.path.join(OUT2, "new_joints", "single_feats.npy"))
check(np.array_equal(got, np.load(os.path.join(OUT2, "new_joints", "gen_00.npy"))),
      "a single clip imports as the same clip of a batch")

# --- 3. Joint arrays, into the first root ---------------------------------------------------------

jl = [min(len(j), PAD) - 3 * k for k, j in enumerate(joints_src)]
jarr = np.stack([padded(j, jl[k]) for k, j in enumerate(joints_src)])  # (K, 196, 22, 3)
jpath = os.path.join(TMP, "momask", "joints.npy")
os.makedirs(os.path.dirname(jpath))
np.save(jpath, jarr)
args = ["import", jpath, "-o", OUT, "--lengths", ",".join(map(str, jl))]
for k in range(K):
    args += ["--text", f"caption number {k}"]
r = h3d(*args)
check(r.returncode == 0, f"import of (N,T,22,3) joints: {r.stderr}")
for k in range(K):
    cid = f"joints_{k:02d}"
    got = np.load(os.path.join(OUT, "new_joints", cid + ".npy"))
    check(np.array_equal(got, joints_src[k][:jl[k]]), f"{cid}: joints as given, cut to {jl[k]}")
    with open(os.path.join(OUT, "texts", cid + ".txt")) as fh:
        check(fh.read() == f"caption number {k}##0.0#0.0\n", f"{cid}: its own caption")
one = os.path.join(TMP, "t2mgpt_clip.npy")
np.save(one, joints_src[1])
r = h3d("import", one, "-o", OUT, "--text", "a single clip")
check(r.returncode == 0, f"import of (T,22,3) joints: {r.stderr}")
check(np.array_equal(np.load(os.path.join(OUT, "new_joints", "t2mgpt_clip.npy")), joints_src[1]),
      "(T,22,3): joints as given")
check(ids_of(OUT) == order + [f"joints_{k:02d}" for k in range(K)] + ["t2mgpt_clip"],
      f"all.txt keeps the earlier ids and adds the new ones: {ids_of(OUT)}")
r = h3d("import", one, "-o", os.path.join(TMP, "nocap"))
check(r.returncode == 1 and "--text" in r.stderr and
      not os.path.exists(os.path.join(TMP, "nocap", "new_joints")),
      f"joints without a caption fail, asking for --text: {r.returncode} {r.stderr}")

# --- 4. Damaged inputs among good ones ------------------------------------------------------------

bad_dir = os.path.join(TMP, "batch")
os.makedirs(bad_dir)
marker = os.path.join(TMP, "MARKER")
payload = b"cos\nsystem\n(S'touch " + marker.encode() + b"'\ntR."
with open(os.path.join(bad_dir, "evil.npy"), "wb") as fh:
    fh.write(object_npy(payload))
with open(os.path.join(bad_dir, "evil_relative.npy"), "wb") as fh:
    fh.write(object_npy(b"cos\nsystem\n(S'touch MARKER'\ntR."))
raw = read_bytes(results)
with open(os.path.join(bad_dir, "cut_results.npy"), "wb") as fh:
    fh.write(raw[:len(raw) // 2])
rawj = read_bytes(one)
with open(os.path.join(bad_dir, "cut_joints.npy"), "wb") as fh:
    fh.write(rawj[:len(rawj) - 100])
with open(os.path.join(bad_dir, "garbage.npy"), "wb") as fh:
    fh.write(bytes((i * 7919) % 251 for i in range(3000)))
with open(os.path.join(bad_dir, "good_results.npy"), "wb") as fh:
    fh.write(raw)
np.save(os.path.join(bad_dir, "good_joints.npy"), joints_src[0])
OUT3 = os.path.join(TMP, "out_batch")
r = run_in(TMP, "import", bad_dir, "-o", OUT3, "--text", "x", "-j", "2")
check(r.returncode == 1, f"a batch with damaged inputs exits 1 (got {r.returncode})")
err = r.stderr
for name, why in [("evil.npy", "os.system"), ("evil_relative.npy", "os.system"),
                  ("cut_results.npy", "cut_results.npy: "), ("cut_joints.npy", "truncated"),
                  ("garbage.npy", "garbage.npy: ")]:
    line = next((ln for ln in err.splitlines() if ln.startswith("failed:") and name in ln), "")
    check(why in line, f"{name} is named with its problem ({why!r}): {line!r}")
check(not os.path.exists(marker) and not os.path.exists(os.path.join(TMP, "MARKER")),
      "the pickle's os.system never ran")
good = [f"good_results_sample{s:02d}_rep{rep:02d}" for s in range(S) for rep in range(R)]
check(ids_of(OUT3) == ["good_joints"] + good,  # a folder's files in sorted order
      f"all.txt lists only the good clips: {ids_of(OUT3)}")
for sub in ("new_joints", "new_joint_vecs", "texts"):
    listed = sorted(os.listdir(os.path.join(OUT3, sub)))
    ext = ".txt" if sub == "texts" else ".npy"
    check(listed == sorted(c + ext for c in good + ["good_joints"]),
          f"{sub}/ holds the good clips only (no partial or temporary file): {listed}")

# --- 5. Two results.npy of the same name ----------------------------------------------------------

other = os.path.join(TMP, "mdm_run2")
os.makedirs(other)
with open(os.path.join(other, "results.npy"), "wb") as fh:
    fh.write(raw)
OUT4 = os.path.join(TMP, "out_twice")
r = h3d("import", mdm_dir, other, "-o", OUT4, "-q")
check(r.returncode == 0, f"two results.npy import: {r.stderr}")
check(ids_of(OUT4) == order + [c.replace("results_", "results-2_") for c in order],
      f"the second one's ids get the stem results-2: {ids_of(OUT4)}")
r = h3d("import", mdm_dir, other, "-o", OUT4)
check("results-2" in r.stderr, f"the renaming is said: {r.stderr}")

# --- 6. Usage errors ------------------------------------------------------------------------------

empty = os.path.join(TMP, "empty_folder")
os.makedirs(empty)
for args, what in [(["import", os.path.join(TMP, "missing.npy"), "-o", OUT4], "a missing input"),
                   (["import", results, "-o", OUT4, "--lengths", "a,b"], "bad --lengths"),
                   (["import", empty, "-o", OUT4], "a folder without .npy files"),
                   (["import", results, "-o", OUT4, "--denorm", results, std_path], "bad --denorm"),
                   (["import", results], "no -o")]:
    r = h3d(*args)
    check(r.returncode == 2, f"{what}: exit 2 (got {r.returncode}: {r.stderr.strip()[:200]})")

# --- 7. The result is a corpus the other commands take --------------------------------------------

r = h3d("corpus", "check", OUT)
check(r.returncode == 0, f"h3d corpus check of the imported root finds no error: {r.stdout[-400:]}")
if "pipeline" in h3d("--help").stdout:
    P = os.path.join(TMP, "pipeline")
    r = h3d("pipeline", OUT, "-o", P, "--no-figures", "-q")
    check(r.returncode == 0, f"h3d pipeline of the imported root exits 0: {r.stderr[-600:]}")
    for cid in ids_of(OUT):
        check(os.path.isfile(os.path.join(P, "nao_angles", cid + ".npy")), f"pipeline mapped {cid}")
else:
    print("h3d pipeline is not built here (core-only build): that part is skipped")

finish("test_import")
