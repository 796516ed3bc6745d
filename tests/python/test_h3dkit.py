"""The h3dkit Python module against the h3d program and the NumPy reference (tests/peer).

Every function is compared with the command that runs the same library code, on the same files:
bit for bit where the command writes float32 (decode, encode, mirror, smooth, limb_spec, fk, map,
export) or equal figures (npr vs h3d report's metrics.json). decode / encode also against the
NumPy reference decoder and encoder (1e-5 / 1e-4, the issue's tolerances) on float32, float64,
Fortran-order, sliced and byte-swapped inputs. Then the failures: wrong shapes, NaN, infinity,
wrong dtypes, bad options, damaged files (exceptions, never a crash; this script also runs in
the sanitizer build), batches, and a threaded caller.

Run by CTest with PYTHONPATH at the build's python/ folder. Uses the bundled motions (h3d synth);
the reference clips of ../shared/reference where present.
"""

import concurrent.futures
import json
import os
import subprocess
import sys
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "peer"))
sys.path.insert(0, os.path.join(HERE, "..", "e2e"))
import humanml3d_ref as ref  # noqa: E402
from h3dtest import check, finish, h3d, require_h3d, scratch  # noqa: E402

import h3dkit  # noqa: E402

require_h3d()
TMP = scratch("python_module")
REF = os.path.join(os.environ.get("H3D_REFERENCE_DIR", ""), "humanml3d")


def run_ok(*args):
    r = h3d(*args)
    if r.returncode != 0:
        print(" ".join(args), "->", r.returncode, r.stderr[-2000:])
    return r.returncode == 0


def raises(exc, fn, *args, **kw):
    """True when fn raises exc (a message is printed); a different exception is a failure."""
    try:
        fn(*args, **kw)
    except exc as e:
        return str(e) or True
    except Exception as e:  # noqa: BLE001
        print(f"  expected {exc.__name__}, got {type(e).__name__}: {e}")
        return False
    print(f"  expected {exc.__name__}, nothing raised")
    return False


def same(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)


# --- Inputs: the bundled motions as joints and features (h3d synth + h3d convert) ----------------

synth = os.path.join(TMP, "synth")
check(run_ok("synth", "-o", synth), "h3d synth writes the bundled motions")
ids = sorted(os.path.splitext(f)[0] for f in os.listdir(os.path.join(synth, "new_joints")))[:6]
check(len(ids) >= 3, f"bundled motions found ({len(ids)})")
check(run_ok("convert", os.path.join(synth, "new_joints"), "--to", "features", "-q",
             "-o", os.path.join(TMP, "feat")), "h3d convert --to features")
joints = {i: np.load(os.path.join(synth, "new_joints", i + ".npy")) for i in ids}
features = {i: np.load(os.path.join(TMP, "feat", i + ".npy")) for i in ids}
if os.path.isdir(REF):
    for f in sorted(os.listdir(os.path.join(REF, "new_joint_vecs"))):
        i = "ref_" + os.path.splitext(f)[0]
        features[i] = np.load(os.path.join(REF, "new_joint_vecs", f))
        joints[i] = np.load(os.path.join(REF, "new_joints", f))
else:
    print("note: ../shared/reference absent, the bundled motions only")

# --- decode / encode against the NumPy reference, any dtype and layout ---------------------------


def layouts(x):
    yield "float32", np.ascontiguousarray(x, np.float32)
    yield "float64", x.astype(np.float64)
    yield "fortran", np.asfortranarray(x.astype(np.float64))
    big = np.zeros((x.shape[0] * 2,) + x.shape[1:], np.float32)
    big[::2] = x
    yield "slice", big[::2]
    yield "big-endian", x.astype(">f8")
    for dt in (np.float32, np.float64):  # values at an odd address (numpy's unaligned arrays)
        yield f"unaligned {np.dtype(dt).name}", unaligned(x.astype(dt))


def unaligned(a):
    buf = np.zeros(a.nbytes + 1, np.uint8)
    u = np.frombuffer(buf.data, a.dtype, a.size, offset=1).reshape(a.shape)
    u[...] = a
    assert not u.flags.aligned
    return u


worst_dec = worst_enc = 0.0
for i, f in features.items():
    want = ref.decode(f.astype(np.float64))
    for name, x in layouts(f):
        got = h3dkit.decode(x)
        worst_dec = max(worst_dec, float(np.abs(got - want).max()))
        check(got.dtype == np.float32 and got.shape == want.shape, f"decode {i} {name}: float32 {want.shape}")
for i, j in joints.items():
    want = ref.encode(j.astype(np.float64))
    for name, x in layouts(j):
        got = h3dkit.encode(x)
        worst_enc = max(worst_enc, float(np.abs(got - want).max()))
print(f"largest difference to the NumPy reference: decode {worst_dec:.3g} m, encode {worst_enc:.3g}")
check(worst_dec <= 1e-5, f"decode within 1e-5 of the reference decoder ({worst_dec:.3g})")
check(worst_enc <= 1e-4, f"encode within 1e-4 of the reference encoder ({worst_enc:.3g})")

# --- Bit for bit against the commands -----------------------------------------------------------

one = ids[0]
jfile = os.path.join(synth, "new_joints", one + ".npy")
ffile = os.path.join(TMP, "feat", one + ".npy")


def cli_out(folder, name=None):
    return np.load(os.path.join(TMP, folder, (name or one) + ".npy"))


check(run_ok("convert", ffile, "--to", "joints", "-q", "-o", os.path.join(TMP, "dec")), "h3d convert --to joints")
check(same(h3dkit.decode(features[one]), cli_out("dec")), "decode == h3d convert --to joints, bit for bit")
check(same(h3dkit.encode(joints[one]), features[one]), "encode == h3d convert --to features, bit for bit")
check(run_ok("convert", jfile, "--to", "features", "--fix", "ik-hips", "first-root", "-q", "-o",
             os.path.join(TMP, "fixj")), "h3d convert --fix")
check(same(h3dkit.encode(joints[one], fix=["ik-hips", "first-root"]), cli_out("fixj")),
      "encode(fix=...) == h3d convert --fix ik-hips first-root")
check(run_ok("convert", jfile, "--to", "joints", "--mirror", "-q", "-o", os.path.join(TMP, "mir")), "h3d convert --mirror")
check(same(h3dkit.mirror(joints[one]), cli_out("mir", "M" + one)), "mirror(joints) == h3d convert --mirror")
check(run_ok("convert", ffile, "--to", "features", "--mirror", "-q", "-o", os.path.join(TMP, "mirf")), "")
check(same(h3dkit.mirror(features[one]), cli_out("mirf", "M" + one)),
      "mirror(features) == h3d convert --to features --mirror")
check(run_ok("convert", jfile, "--to", "joints", "--smooth", "2.5", "-q", "-o", os.path.join(TMP, "smo")), "")
check(same(h3dkit.smooth(joints[one], 2.5), cli_out("smo")), "smooth(joints, 2.5) == h3d convert --smooth 2.5")
check(np.abs(h3dkit.smooth(joints[one], 2.5) - ref.smooth(joints[one].astype(np.float64), 2.5)).max() < 1e-6,
      "smooth agrees with scipy's gaussian_filter1d (the NumPy peer)")
mean = np.linspace(-0.1, 0.1, 263)
std = np.linspace(0.5, 1.5, 263)
np.save(os.path.join(TMP, "mean.npy"), mean)
np.save(os.path.join(TMP, "std.npy"), std)
normed = ((features[one] - mean) / std).astype(np.float32)
np.save(os.path.join(TMP, "normed.npy"), normed)
check(run_ok("convert", os.path.join(TMP, "normed.npy"), "--to", "joints", "--denorm", os.path.join(TMP, "mean.npy"),
             os.path.join(TMP, "std.npy"), "-q", "-o", os.path.join(TMP, "den")), "h3d convert --denorm")
check(same(h3dkit.decode(normed, denorm=(mean, std)), cli_out("den", "normed")), "decode(denorm=) == h3d convert --denorm")

# read_npy and Corpus
for dt in (np.float32, np.float64, np.int16, np.uint8, np.bool_, ">f4", np.float16):
    p = os.path.join(TMP, "arr.npy")
    a = (np.arange(24).reshape(2, 3, 4) % 3).astype(dt)
    np.save(p, np.asfortranarray(a))
    got = h3dkit.read_npy(p)
    check(got.shape == a.shape and np.array_equal(got, a.astype(got.dtype)),
          f"read_npy of a Fortran-order {np.dtype(dt).str} array")
corpus = h3dkit.Corpus(synth)
check(len(corpus) == len(os.listdir(os.path.join(synth, "new_joints"))), "Corpus lists every clip of all.txt")
c0 = corpus[0]
check(c0["id"] == corpus.ids[0] and same(c0["joints"], np.load(os.path.join(synth, "new_joints", c0["id"] + ".npy"))),
      "Corpus[0] holds the clip's joints")
check(len(c0["captions"]) >= 1 and isinstance(c0["captions"][0]["text"], str), "Corpus[0] holds its captions")
check(sum(1 for _ in corpus) == len(corpus), "iterating a Corpus yields every clip")
empty = os.path.join(TMP, "empty_root")
os.makedirs(os.path.join(empty, "new_joints"))
ec = h3dkit.Corpus(empty)
check(len(ec) == 0 and list(ec) == [] and ec.ids == [], "Corpus of a root with an empty new_joints/: no clips")
rep = corpus.check()
check(rep["errors"] == 0 and rep["joint_files"] == len(corpus), "Corpus.check() of a sound tree: no errors, every file")

# --- The mapper's functions against h3d spec, fk, map, report, export -----------------------------

if h3dkit.has_mapper:
    # NAO's joint limits, in docs/nao.md's order, from the bundled URDF through h3d's own reader:
    # fk() of the limits must not warn, fk() just outside them must.
    import xml.etree.ElementTree as ET
    urdf = ET.parse(os.path.join(os.environ.get("H3D_DATA", ""), "nao", "nao.urdf")).getroot()
    jm = json.load(open(os.path.join(os.environ.get("H3D_DATA", ""), "nao", "joint_map.json")))
    names = [n if isinstance(n, str) else n["name"] for n in jm["joints"]]
    lim = {j.get("name"): j.find("limit") for j in urdf.iter("joint")}
    LOWER = np.array([float(lim[n].get("lower")) for n in names])
    UPPER = np.array([float(lim[n].get("upper")) for n in names])
    check(len(names) == 21, "21 controlled joints in joint_map.json")
    check(run_ok("spec", jfile, "-q", "-o", os.path.join(TMP, "spec")), "h3d spec")
    check(same(h3dkit.limb_spec(joints[one]), cli_out("spec")), "limb_spec == h3d spec")
    check(run_ok("spec", jfile, "--mode", "paper", "-q", "-o", os.path.join(TMP, "specp")), "")
    check(same(h3dkit.limb_spec(joints[one], mode="paper"), cli_out("specp")), "limb_spec(mode='paper') == h3d spec --mode paper")
    for method in ("net", "nlopt"):
        out = os.path.join(TMP, "map_" + method)
        check(run_ok("map", jfile, "--method", method, "-q", "-o", out), f"h3d map --method {method}")
        q = h3dkit.map(joints[one], method=method)
        check(same(q, np.load(os.path.join(out, one + ".npy"))), f"map(joints, method={method!r}) == h3d map, bit for bit")
        check(np.isfinite(q).all() and (q >= LOWER).all() and (q <= UPPER).all(),
              f"map {method}: every angle within NAO's limits")
        outf = os.path.join(TMP, "mapf_" + method)
        check(run_ok("map", ffile, "--method", method, "-q", "-o", outf), f"h3d map --method {method} of features")
        check(same(h3dkit.map(features[one], method=method), np.load(os.path.join(outf, one + ".npy"))),
              f"map(features, method={method!r}) == h3d map of the feature file")
    q, summ = h3dkit.map(joints[one], method="nlopt", summary=True)
    side = json.load(open(os.path.join(TMP, "map_nlopt", one + ".npy.ik.json")))
    check(summ == side, "map(summary=True) returns the .ik.json h3d map writes")
    qfast = h3dkit.map(joints[one], model="fast")
    check(run_ok("map", jfile, "--method", "net", "--model", "fast", "-q", "-o", os.path.join(TMP, "map_fast")), "")
    check(same(qfast, np.load(os.path.join(TMP, "map_fast", one + ".npy"))), "map(model='fast') == h3d map --model fast")
    qc = h3dkit.map(joints[one][:20], method="ceres")
    np.save(os.path.join(TMP, "short.npy"), joints[one][:20])
    check(run_ok("map", os.path.join(TMP, "short.npy"), "--method", "ceres", "-q", "-o", os.path.join(TMP, "map_ceres")),
          "h3d map --method ceres")
    check(same(qc, np.load(os.path.join(TMP, "map_ceres", "short.npy"))), "map(method='ceres') == h3d map --method ceres")
    # fk
    qfile = os.path.join(TMP, "map_net", one + ".npy")
    check(run_ok("fk", qfile, "-q", "-o", os.path.join(TMP, "fk")), "h3d fk")
    qn = np.load(qfile)
    check(same(h3dkit.fk(qn), np.load(os.path.join(TMP, "fk", one + ".npy"))), "fk == h3d fk")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        h3dkit.fk(np.stack([LOWER, UPPER]))
        check(not w, "fk() of angles at the limits does not warn")
        h3dkit.fk(np.stack([UPPER + 0.01]))
        check(len(w) == 1 and "outside the joint limits" in str(w[0].message),
              "fk() of angles outside the limits warns (UserWarning, the library's message)")
    # npr against h3d report's per-clip summary
    rep = os.path.join(TMP, "report")
    check(run_ok("report", qfile, "--human", jfile, "--no-figures", "-q", "-o", rep), "h3d report")
    metrics = json.load(open(os.path.join(rep, "metrics.json")))
    clip = metrics["clips"][0]
    got = h3dkit.npr(joints[one], qn)
    check(got["npr"] == clip["npr"], f"npr()['npr'] == h3d report's ({got['npr'].get('total')})")
    check(got.get("self_collision") == clip.get("self_collision"), "npr()['self_collision'] == h3d report's")
    check(got.get("joints") == clip.get("joints"), "npr()['joints'] == h3d report's")
    # export
    check(run_ok("export", qfile, "-q", "-o", os.path.join(TMP, "exp")), "h3d export")
    check(same(h3dkit.export(qn), np.load(os.path.join(TMP, "exp", one + ".npy"))), "export() == h3d export (npy)")
    check(run_ok("export", qfile, "--format", "csv", "--rate-ms", "10", "--blend-s", "1", "-q", "-o", os.path.join(TMP, "expc")), "")
    check(h3dkit.export(qn, format="csv", rate_ms=10, blend_s=1) == open(os.path.join(TMP, "expc", one + ".csv")).read(),
          "export(format='csv', rate_ms=10, blend_s=1) == h3d export --format csv")
else:
    print("note: a build without the mapper (the sanitizer build): limb_spec, fk, map, npr, export absent")
    check(not hasattr(h3dkit, "map"), "no map in a build without the mapper")

# --- Batches ------------------------------------------------------------------------------------

fl = [features[i] for i in ids]
dl = h3dkit.decode(fl)
check(isinstance(dl, list) and all(same(a, h3dkit.decode(f)) for a, f in zip(dl, fl)), "decode(list) == each clip's")
T = max(f.shape[0] for f in fl)
pad = np.zeros((len(fl), T, 263), np.float32)
for k, f in enumerate(fl):
    pad[k, :f.shape[0]] = f
lens = [f.shape[0] for f in fl]
dp = h3dkit.decode(pad, lengths=lens)
check(dp.shape == (len(fl), T, 22, 3), f"decode((N, T, 263), lengths) -> (N, T, 22, 3) ({dp.shape})")
check(all(same(dp[k, :lens[k]], dl[k]) and not dp[k, lens[k]:].any() for k in range(len(fl))),
      "padded decode: each clip's frames, zeros after")
jp = h3dkit.decode(pad, lengths=lens, threads=1)
check(same(jp, dp), "decode of a batch on 1 thread == on all cores")
ep = h3dkit.encode(dp, lengths=lens)
check(ep.shape == (len(fl), T - 1, 263) and all(same(ep[k, :lens[k] - 1], h3dkit.encode(dl[k])) for k in range(len(fl))),
      "encode((N, T, 22, 3), lengths) == each clip's")
if h3dkit.has_mapper:
    ml = h3dkit.map(pad, lengths=lens)
    check(all(same(ml[k, :lens[k]], h3dkit.map(fl[k])) for k in range(len(fl))), "map((N, T, 263), lengths) == each clip's")
    sl = h3dkit.limb_spec(dl)
    check(all(same(s, h3dkit.limb_spec(d)) for s, d in zip(sl, dl)), "limb_spec(list) == each clip's")

# --- Threaded callers ---------------------------------------------------------------------------

work = [features[i] for i in ids] * 4
serial = [h3dkit.decode(f) for f in work]
with concurrent.futures.ThreadPoolExecutor(4) as ex:
    par = list(ex.map(h3dkit.decode, work))
check(all(same(a, b) for a, b in zip(serial, par)), "decode from 4 Python threads == serial")
check(h3dkit.decode([]) == [], "decode of an empty list: []")
check(same(h3dkit.decode(features[one][::-1]), h3dkit.decode(features[one][::-1].copy())),
      "decode of a reversed view (negative strides) == of its copy")
if h3dkit.has_mapper:
    serial = [h3dkit.map(f) for f in work[:8]]
    with concurrent.futures.ThreadPoolExecutor(4) as ex:
        par = list(ex.map(h3dkit.map, work[:8]))
    check(all(same(a, b) for a, b in zip(serial, par)), "map from 4 Python threads == serial")

# --- Bad input: exceptions with the library's messages, never a crash -----------------------------

f = features[one]
j = joints[one]
nan_f = f.copy()
nan_f[3, 5] = np.nan
inf_j = j.copy()
inf_j[2, 1, 0] = np.inf
cases = [
    ("decode (T, 262)", ValueError, h3dkit.decode, (f[:, :262],), {}),
    ("decode (263,)", ValueError, h3dkit.decode, (f[0],), {}),
    ("decode joints", ValueError, h3dkit.decode, (j,), {}),
    ("decode NaN", ValueError, h3dkit.decode, (nan_f,), {}),
    ("decode NaN, unaligned float32", ValueError, h3dkit.decode, (unaligned(nan_f.astype(np.float32)),), {}),
    ("decode NaN, unaligned float64", ValueError, h3dkit.decode, (unaligned(nan_f.astype(np.float64)),), {}),
    ("decode int64", TypeError, h3dkit.decode, (f.astype(np.int64),), {}),
    ("decode complex", TypeError, h3dkit.decode, (f.astype(np.complex64),), {}),
    ("decode strings", TypeError, h3dkit.decode, (np.array([["a"] * 263]),), {}),
    ("decode None", TypeError, h3dkit.decode, (None,), {}),
    ("decode 0 frames", ValueError, h3dkit.decode, (np.zeros((0, 263), np.float32),), {}),
    ("decode an empty batch", ValueError, h3dkit.decode, (np.zeros((0, 5, 263), np.float32),), {}),
    ("decode a 0-d array", ValueError, h3dkit.decode, (np.zeros(()),), {}),
    ("decode bytes", TypeError, h3dkit.decode, (memoryview(b"abc"),), {}),
    ("decode denorm wrong size", ValueError, h3dkit.decode, (f,), {"denorm": (mean[:10], std[:10])}),
    ("decode denorm std 0", ValueError, h3dkit.decode, (f,), {"denorm": (mean, np.zeros(263))}),
    ("decode lengths too long", ValueError, h3dkit.decode, (pad,), {"lengths": [T + 1] * len(fl)}),
    ("decode lengths count", ValueError, h3dkit.decode, (pad,), {"lengths": [1]}),
    ("decode lengths strings", TypeError, h3dkit.decode, (pad,), {"lengths": ["x"] * len(fl)}),
    ("decode batch with a NaN clip", ValueError, h3dkit.decode, ([f, nan_f],), {}),
    ("encode 1 frame", ValueError, h3dkit.encode, (j[:1],), {}),
    ("encode infinity", ValueError, h3dkit.encode, (inf_j,), {}),
    ("encode (T, 21, 3)", ValueError, h3dkit.encode, (j[:, :21],), {}),
    ("encode unknown fix", ValueError, h3dkit.encode, (j,), {"fix": ["nope"]}),
    ("encode zeros", ValueError, h3dkit.encode, (np.zeros((10, 22, 3)),), {}),
    ("smooth negative sigma", ValueError, h3dkit.smooth, (j, -1.0), {}),
    ("smooth NaN sigma", ValueError, h3dkit.smooth, (j, float("nan")), {}),
    ("mirror (T, 5)", ValueError, h3dkit.mirror, (np.zeros((4, 5)),), {}),
    ("read_npy missing", OSError, h3dkit.read_npy, (os.path.join(TMP, "nope.npy"),), {}),
    ("Corpus of a plain folder", OSError, h3dkit.Corpus, (TMP,), {}),
]
damaged = os.path.join(TMP, "damaged.npy")
with open(damaged, "wb") as fh:
    fh.write(open(ffile, "rb").read()[:200])
cases.append(("read_npy truncated", OSError, h3dkit.read_npy, (damaged,), {}))
if h3dkit.has_mapper:
    cases += [
        ("map NaN", ValueError, h3dkit.map, (nan_f,), {}),
        ("map (T, 5)", ValueError, h3dkit.map, (np.zeros((4, 5)),), {}),
        ("map unknown method", ValueError, h3dkit.map, (j,), {"method": "magic"}),
        ("map missing model", OSError, h3dkit.map, (j,), {"model": os.path.join(TMP, "nope.npz")}),
        ("map damaged model", OSError, h3dkit.map, (j,), {"model": damaged}),
        ("map spec NaN", ValueError, h3dkit.map, (np.full((3, 4, 7), np.nan),), {}),
        ("map bad mode", ValueError, h3dkit.map, (j,), {"mode": "sideways"}),
        ("limb_spec NaN", ValueError, h3dkit.limb_spec, (inf_j,), {}),
        ("fk (T, 20)", ValueError, h3dkit.fk, (np.zeros((3, 20)),), {}),
        ("fk NaN", ValueError, h3dkit.fk, (np.full((3, 21), np.nan),), {}),
        ("npr frame counts", ValueError, h3dkit.npr, (j, np.zeros((3, 21))), {}),
        ("export NaN", ValueError, h3dkit.export, (np.full((3, 21), np.nan),), {}),
        ("export bad format", ValueError, h3dkit.export, (np.zeros((3, 21)),), {"format": "xml"}),
        ("export rate 0", ValueError, h3dkit.export, (np.zeros((3, 21)),), {"rate_ms": 0.0}),
        ("map bad hand", ValueError, h3dkit.map, (j,), {"hand": "left"}),
        ("map missing urdf", OSError, h3dkit.map, (j,), {"urdf": os.path.join(TMP, "nope.urdf")}),
    ]
for name, exc, fn, args, kw in cases:
    msg = raises(exc, fn, *args, **kw)
    check(bool(msg), f"{name}: {exc.__name__}")
    if isinstance(msg, str):
        print(f"  {name}: {exc.__name__}: {msg[:140]}")
msg = raises(ValueError, h3dkit.decode, nan_f)
check(isinstance(msg, str) and "NaN" in msg and "frame 3" in msg, "the NaN error names the frame (the library's message)")
msg = raises(ValueError, h3dkit.decode, [f, nan_f])
check(isinstance(msg, str) and msg.startswith("clip 1:"), "a batch's error names the clip")
msg = raises(OSError, h3dkit.read_npy, damaged)
check(isinstance(msg, str) and damaged in msg, "a damaged file's error names the file")
# The module is still usable after all of that.
check(same(h3dkit.decode(f), dl[0]), "the module works after the errors")

finish("python module")
