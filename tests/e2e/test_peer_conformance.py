#!/usr/bin/env python3
"""End-to-end conformance of `h3d convert` with the NumPy peer implementation (tests/peer/humanml3d_ref.py,
written from ../shared/docs/humanml3d.md), on inputs the reference files do not cover:

  decode  random feature vectors (float32 and float64; N(0,1) x 0.1, x 1 on the ric/velocity columns, x 1
          everywhere), single-frame and two-frame clips, KIT-width (251) features, normalised
          generator-like outputs (--denorm), denormalised ones, --length and --smooth;
  encode  joint clips derived from the reference new_joints (or, without ../shared/reference, from
          `h3d synth` motions) rotated about Y by random angles, translated, uniformly rescaled (0.5..2),
          time-reversed, stored as float32 and float64; --mirror; --smooth; features -> features;
  errors  a one-frame joint clip must be reported as failed, with no output, and the batch must go on.

Tolerances: decode within 1e-5 m, encode within 1e-4 on columns 0..258 and at most 0.5% of the foot-contact
entries different. The peer computes in float64 like h3d, so the two agree to the float32 rounding of the
output (~1e-6). The real reference runs in float32 torch: the deviation to a float32 emulation of it is
printed (not asserted) so that the size of that gap is known.

Environment: H3D_BIN (the h3d program), H3D_TEST_TMP (scratch folder), H3D_REFERENCE_DIR (may be absent),
H3D_PEER_SEED (optional, default 20240611). Exit 0 = pass, 1 = fail, 77 = nothing could run.
"""

import os
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "peer"))

SKIP = 77

try:
    import numpy as np
    import humanml3d_ref as peer
except ImportError as e:  # pragma: no cover
    print("skip: %s" % e)
    sys.exit(SKIP)

DECODE_TOL = 1e-5
ENCODE_TOL = 1e-4
CONTACT_FRACTION = 0.005
CONTACTS = slice(259, 263)


def env_dir(name):
    v = os.environ.get(name)
    return v if v and os.path.isdir(v) else None


H3D = os.environ.get("H3D_BIN")
if not H3D or not os.access(H3D, os.X_OK):
    print("skip: H3D_BIN is not set to an executable h3d (got %r): nothing can run" % H3D)
    sys.exit(SKIP)

TMP_ROOT = os.environ.get("H3D_TEST_TMP") or tempfile.gettempdir()
WORK = os.path.join(TMP_ROOT, "peer_conformance")
shutil.rmtree(WORK, ignore_errors=True)
os.makedirs(WORK)

REF = env_dir("H3D_REFERENCE_DIR")
HML = os.path.join(REF, "humanml3d") if REF and os.path.isdir(os.path.join(REF, "humanml3d")) else None
NAO = os.path.join(REF, "text2motion-nao") if REF and os.path.isdir(os.path.join(REF, "text2motion-nao")) else None

SEED = int(os.environ.get("H3D_PEER_SEED", "20240611"))
rng = np.random.default_rng(SEED)

failures = []
rows = []  # (case, kind, frames, err, limit, note32, contacts, ok)


def run(args, expect_rc=0):
    cmd = [H3D] + args
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if p.returncode != expect_rc:
        failures.append("`%s` exited %d (expected %d):\n%s" % (" ".join(cmd), p.returncode, expect_rc,
                                                             p.stderr[-3000:]))
    return p


class Group:
    """One `h3d convert` call over a folder of cases."""

    def __init__(self, name, args):
        self.name, self.args = name, args
        self.indir = os.path.join(WORK, name, "in")
        self.outdir = os.path.join(WORK, name, "out")
        os.makedirs(self.indir)
        self.cases = []

    def add(self, case, data, dtype, kind, want, want32=None, ref_want=None, prefix="", extra=None):
        """kind 'decode' (joints out) or 'encode' (features out); want: the float64 peer's output;
        want32: the float32 emulation (decode only); ref_want: another reference to report against."""
        path = os.path.join(self.indir, case + ".npy")
        np.save(path, np.asarray(data).astype(dtype))
        self.cases.append(dict(case=case, kind=kind, want=want, want32=want32, ref_want=ref_want,
                               out=os.path.join(self.outdir, prefix + case + ".npy"), extra=extra or {}))

    def run_and_check(self, expect_rc=0):
        if not self.cases:
            return
        run(["convert"] + self.args + ["-q", self.indir, "-o", self.outdir], expect_rc)
        for c in self.cases:
            check(self.name, c)


def check(group, c):
    label = "%s/%s" % (group, c["case"])
    if c["want"] is None:  # expected failure: no output
        ok = not os.path.exists(c["out"])
        rows.append((label, "fails", 0, float("nan"), float("nan"), "no output" if ok else "OUTPUT WRITTEN", "", ok))
        if not ok:
            failures.append("%s: an output was written for a clip that cannot be converted" % label)
        return
    if not os.path.exists(c["out"]):
        rows.append((label, c["kind"], 0, float("inf"), 0, "", "", False))
        failures.append("%s: no output %s" % (label, c["out"]))
        return
    got = np.load(c["out"]).astype(np.float64)
    want = np.asarray(c["want"], dtype=np.float64)
    if got.shape != want.shape:
        rows.append((label, c["kind"], 0, float("inf"), 0, "shape %s vs %s" % (got.shape, want.shape), "", False))
        failures.append("%s: shape %s, peer %s" % (label, got.shape, want.shape))
        return
    notes = []
    contacts = ""
    if c["kind"] == "decode":
        limit = DECODE_TOL
        err = float(np.abs(got - want).max()) if got.size else 0.0
        ok = err < limit
    else:
        limit = ENCODE_TOL
        err = float(np.abs(got[:, :259] - want[:, :259]).max()) if got.size else 0.0
        differ = int((got[:, CONTACTS] != want[:, CONTACTS].astype(np.float32)).sum())
        total = got[:, CONTACTS].size
        contacts = "%d/%d" % (differ, total)
        ok = err < limit and differ <= CONTACT_FRACTION * total
    if not np.isfinite(got).all():
        ok = False
        notes.append("NON-FINITE")
    if c["want32"] is not None:
        w32 = np.asarray(c["want32"], dtype=np.float64)
        notes.append("f32ref-peer %.1e h3d-f32ref %.1e" % (np.abs(w32 - want).max(), np.abs(got - w32).max()))
    if c["ref_want"] is not None:
        name, arr, lim = c["ref_want"]
        e = float(np.abs(got - arr).max())
        notes.append("vs %s %.1e" % (name, e))
        if lim is not None and not e < lim:
            ok = False
            failures.append("%s: %.3g from %s (limit %.0e)" % (label, e, name, lim))
    for k, v in c["extra"].items():
        notes.append("%s %.1e" % (k, v))
    rows.append((label, c["kind"], got.shape[0], err, limit, "; ".join(notes), contacts, ok))
    if not ok and not any(f.startswith(label + ":") for f in failures):
        failures.append("%s: max error %.3g (limit %.0e), contacts differing %s" % (label, err, limit, contacts))


# --- Inputs ------------------------------------------------------------------------------------------------

def source_clips():
    """Realistic joint clips: the reference new_joints, or `h3d synth` motions without the reference."""
    clips = {}
    if HML and os.path.isdir(os.path.join(HML, "new_joints")):
        for n in sorted(os.listdir(os.path.join(HML, "new_joints"))):
            a = np.load(os.path.join(HML, "new_joints", n))
            if a.ndim == 3 and a.shape[0] >= 2 and np.isfinite(a).all():
                clips["ref" + n[:-4]] = a.astype(np.float64)
        origin = "reference new_joints"
    if not clips:
        synth = os.path.join(WORK, "synth")
        p = run(["synth", "-o", synth])
        if p.returncode == 0:
            jd = os.path.join(synth, "new_joints")
            for n in sorted(os.listdir(jd)):
                clips["syn" + n[4:-4] if n.startswith("h3d_") else n[:-4]] = np.load(os.path.join(jd, n)).astype(np.float64)
        origin = "h3d synth motions"
    return clips, origin


def yaw_matrix(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def transform(j, angle=0.0, shift=(0, 0, 0), scale=1.0, reverse=False):
    out = scale * (j @ yaw_matrix(angle).T) + np.asarray(shift, dtype=np.float64)
    return out[::-1].copy() if reverse else out


def random_features(T, dim, scale_mode, rng):
    x = rng.standard_normal((T, dim))
    if scale_mode == "0.1":
        x *= 0.1
    elif scale_mode == "mixed":  # 0.1, but 1 on the ric and velocity columns
        J = (dim + 1) // 12
        s = np.full(dim, 0.1)
        s[1:3] = 1.0                               # root linear velocity
        s[4:4 + 3 * (J - 1)] = 1.0                 # ric
        s[4 + 9 * (J - 1):4 + 9 * (J - 1) + 3 * J] = 1.0  # local velocities
        x *= s
    return x


def denorm32(x, mean, std):
    """Denormalisation as a float32 pipeline does it."""
    return x.astype(np.float32) * std.astype(np.float32) + mean.astype(np.float32)


def main():
    print("peer conformance: h3d = %s, seed %d, reference %s" % (H3D, SEED, REF or "absent"))
    if HML:
        res = peer.validate(HML, verbose=False)
        if res is not None:
            for n, e, lim, good, note in res[1]:
                rows.append(("peer-vs-ref/" + n.replace(" ", ":"), "ref", 0, e, lim, note, "", good))
                if not good:
                    failures.append("the peer disagrees with the reference files: %s %.3g" % (n, e))

    clips, origin = source_clips()
    print("joint clips from the %s: %d" % (origin, len(clips)))

    # Decoding of random features.
    dec = Group("decode", ["--to", "joints", "--no-plausibility-check"])
    for mode in ("0.1", "mixed", "1"):
        for dt in (np.float32, np.float64):
            x = random_features(200, 263, mode, rng).astype(dt)
            dec.add("random_T200_x%s_%s" % (mode, np.dtype(dt).name), x, dt, "decode", peer.decode(x),
                    peer.decode(x, dtype=np.float32))
    for T in (1, 2):
        for dt in (np.float32, np.float64):
            x = random_features(T, 263, "mixed", rng).astype(dt)
            dec.add("random_T%d_%s" % (T, np.dtype(dt).name), x, dt, "decode", peer.decode(x),
                    peer.decode(x, dtype=np.float32))
    x = random_features(120, 251, "mixed", rng).astype(np.float32)
    dec.add("kit251_T120_float32", x, np.float32, "decode", peer.decode(x, joints_num=21),
            peer.decode(x, joints_num=21, dtype=np.float32))
    # Features of realistic clips (the reference's own, when present).
    if HML:
        for n in sorted(os.listdir(os.path.join(HML, "new_joint_vecs"))):
            x = np.load(os.path.join(HML, "new_joint_vecs", n))
            dec.add("refvec" + n[:-4], x, x.dtype, "decode", peer.decode(x), peer.decode(x, dtype=np.float32),
                    ref_want=("new_joints", np.load(os.path.join(HML, "new_joints", n)), None))
        g = os.path.join(HML, "generator-outputs", "momask_example_000612.npy")
        if os.path.exists(g):
            x = np.load(g)
            dec.add("momask_000612", x, x.dtype, "decode", peer.decode(x), peer.decode(x, dtype=np.float32))

    # Normalised generator-like outputs: N(0,1) in normalised space, padded to 196 frames.
    pairs = []
    if HML:
        pairs.append(("dataset", np.load(os.path.join(HML, "Mean.npy")), np.load(os.path.join(HML, "Std.npy"))))
        if os.path.exists(os.path.join(HML, "t2m_mean.npy")):
            pairs.append(("t2m", np.load(os.path.join(HML, "t2m_mean.npy")), np.load(os.path.join(HML, "t2m_std.npy"))))
    else:
        feats = [peer.encode(j) for j in clips.values() if j.shape[0] >= 2]
        if feats:
            allf = np.concatenate(feats)
            pairs.append(("synth", allf.mean(axis=0), np.maximum(allf.std(axis=0), 1e-2)))
    for pname, mean, std in pairs:
        mdir = os.path.join(WORK, "norm_" + pname)
        os.makedirs(mdir)
        mpath, spath = os.path.join(mdir, "Mean.npy"), os.path.join(mdir, "Std.npy")
        np.save(mpath, mean)
        np.save(spath, std)
        grp = Group("denorm_" + pname, ["--to", "joints", "--denorm", mpath, spath, "--no-plausibility-check"])
        for k, dt in enumerate((np.float32, np.float64)):
            z = rng.standard_normal((196, 263)).astype(dt)
            grp.add("gen%d_%s" % (k, np.dtype(dt).name), z, dt, "decode",
                    peer.decode(peer.denormalise(z, mean, std)), peer.decode(denorm32(z, mean, std), dtype=np.float32))
        grp.run_and_check()
        # The same, already denormalised (as a generator's own post-processing writes them).
        z = rng.standard_normal((196, 263))
        x = peer.denormalise(z, mean, std).astype(np.float32)
        dec.add("denormalised_%s_float32" % pname, x, np.float32, "decode", peer.decode(x),
                peer.decode(x, dtype=np.float32))
        # --length: keep the first 60 frames of a padded output.
        cut = Group("denorm_%s_length60" % pname, ["--to", "joints", "--denorm", mpath, spath, "--length", "60",
                                                   "--no-plausibility-check"])
        z = rng.standard_normal((196, 263)).astype(np.float32)
        cut.add("gen_len60", z, np.float32, "decode", peer.decode(peer.denormalise(z[:60], mean, std)),
                peer.decode(denorm32(z[:60], mean, std), dtype=np.float32))
        cut.run_and_check()
    dec.run_and_check()

    # The seed paper's pipeline on its own file: denormalise, first 53 rows, decode, smooth sigma 2.5.
    if NAO and os.path.exists(os.path.join(NAO, "001.npy")):
        src = os.path.join(NAO, "A_person_raises_his_right_arm_and_then_lowers_it.npy")
        mean, std = np.load(os.path.join(NAO, "Mean.npy")), np.load(os.path.join(NAO, "Std.npy"))
        grp = Group("nao_pipeline", ["--to", "joints", "--denorm", os.path.join(NAO, "Mean.npy"),
                                     os.path.join(NAO, "Std.npy"), "--length", "53", "--smooth", "2.5",
                                     "--no-plausibility-check"])
        z = np.load(src)
        want = peer.smooth(peer.decode(peer.denormalise(z[:53], mean, std)), 2.5)
        ref001 = np.load(os.path.join(NAO, "001.npy"))
        peer_err = float(np.abs(want - ref001).max())
        rows.append(("peer-vs-ref/nao_001", "ref", 53, peer_err, DECODE_TOL, "", "", peer_err < DECODE_TOL))
        if not peer_err < DECODE_TOL:
            failures.append("the peer's pipeline differs from text2motion-nao/001.npy by %.3g" % peer_err)
        grp.add("mlct_001", z, z.dtype, "decode", want, ref_want=("001.npy", ref001, DECODE_TOL))
        grp.run_and_check()

    # Encoding of transformed joint clips.
    enc = Group("encode", ["--to", "features"])
    invariance = {}
    for name, j in clips.items():
        base = peer.encode(j)
        variants = [
            ("plain", dict()),
            ("yaw", dict(angle=rng.uniform(0, 2 * np.pi))),
            ("shift", dict(shift=(rng.uniform(-5, 5), rng.uniform(-1, 1), rng.uniform(-5, 5)))),
            ("scale", dict(scale=rng.uniform(0.5, 2.0))),
            ("combo", dict(angle=rng.uniform(0, 2 * np.pi), shift=(rng.uniform(-5, 5), rng.uniform(-1, 1),
                                                               rng.uniform(-5, 5)), scale=rng.uniform(0.5, 2.0))),
            ("reversed", dict(angle=rng.uniform(0, 2 * np.pi), shift=(rng.uniform(-3, 3), 0, rng.uniform(-3, 3)),
                              scale=rng.uniform(0.5, 2.0), reverse=True)),
        ]
        for vname, kw in variants:
            for dt in (np.float32, np.float64):
                if dt == np.float64 and vname not in ("combo", "reversed"):
                    continue
                x = transform(j, **kw).astype(dt)
                want = peer.encode(x)
                extra = {}
                if not kw.get("reverse") and vname != "plain":
                    # Yaw, translation and uniform scale leave the encoding unchanged (up to rounding).
                    extra["invariance"] = float(np.abs(want[:, :259] - base[:, :259]).max())
                    invariance[name + "_" + vname] = extra["invariance"]
                enc.add("%s_%s_%s" % (name, vname, np.dtype(dt).name), x, dt, "encode", want, extra=extra)
        # The first two frames only (one feature row).
        x = transform(j[:2], angle=rng.uniform(0, 2 * np.pi)).astype(np.float32)
        enc.add("%s_first2_float32" % name, x, np.float32, "encode", peer.encode(x))
    enc.run_and_check()

    # Mirror, smoothing, and features -> features.
    mir = Group("mirror", ["--to", "features", "--mirror"])
    smj = Group("smooth_joints", ["--to", "joints", "--smooth", "2.5"])
    sme = Group("smooth_mirror_encode", ["--to", "features", "--smooth", "3", "--mirror"])
    f2f = Group("features_to_features", ["--to", "features"])
    for name, j in clips.items():
        x = transform(j, angle=rng.uniform(0, 2 * np.pi), scale=rng.uniform(0.5, 2.0)).astype(np.float32)
        mir.add(name, x, np.float32, "encode", peer.encode(peer.mirror(x)), prefix="M")
        smj.add(name, x, np.float32, "decode", peer.smooth(x.astype(np.float64), 2.5))
        sme.add(name, x, np.float32, "encode", peer.encode(peer.smooth(peer.mirror(x), 3.0)), prefix="M")
        f = peer.encode(x).astype(np.float32)
        f2f.add(name, f, np.float32, "encode", peer.encode(peer.decode(f)))
    x = random_features(80, 263, "0.1", rng).astype(np.float32)
    smj.add("random_features_T80", x, np.float32, "decode", peer.smooth(peer.decode(x), 2.5))
    for g in (mir, smj, sme, f2f):
        g.run_and_check()

    # A clip that cannot be encoded (one frame) is reported; the others are still converted.
    bad = Group("batch_with_bad_clip", ["--to", "features"])
    j = next(iter(clips.values()))
    bad.add("one_frame", j[:1], np.float32, "encode", None)
    bad.add("good", j.astype(np.float32), np.float32, "encode", peer.encode(j.astype(np.float32)))
    bad.run_and_check(expect_rc=1)

    # Table.
    print()
    print("%-44s %-7s %5s %10s %7s %-9s %s" % ("case", "kind", "T", "max err", "limit", "contacts", "notes"))
    for label, kind, T, err, lim, note, contacts, ok in rows:
        print("%-44s %-7s %5s %10.2e %7.0e %-9s %s%s" % (label, kind, T or "", err, lim, contacts, note,
                                                         "" if ok else "   <-- FAIL"))
    by_kind = {}
    for label, kind, T, err, lim, note, contacts, ok in rows:
        if kind in ("decode", "encode") and np.isfinite(err):
            by_kind[kind] = max(by_kind.get(kind, 0.0), err)
    print()
    print("max h3d-vs-peer error: " + ", ".join("%s %.2e" % kv for kv in sorted(by_kind.items())))
    gap = [r for r in rows if "f32ref-peer" in r[5]]
    if gap:
        worst = max(float(r[5].split("f32ref-peer ")[1].split()[0]) for r in gap)
        print("largest float32-reference-emulation vs float64 gap (decode): %.2e" % worst)
    if invariance:
        print("largest change of the encoding under yaw/translation/scale: %.2e" % max(invariance.values()))
    if failures:
        print("\nFAILED (%d):" % len(failures))
        for f in failures:
            print("  " + f)
        return 1
    print("\nall %d cases agree" % sum(1 for r in rows if r[1] != "ref"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
