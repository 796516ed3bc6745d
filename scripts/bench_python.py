#!/usr/bin/env python3
"""The Python module's speed, side by side with what it replaces, in one run:

1. per-call overhead: h3dkit.decode / encode / limb_spec / map of a one-frame clip;
2. one 200-frame clip: h3dkit.decode against the NumPy reference decoder on the same array (the
   issue's target: 20x), and h3dkit.encode against the NumPy encoder;
3. a batch (N clips of 196 frames, padded, with lengths): decode and map (network) throughput in
   frames/s, against the NumPy decoder clip by clip and against `h3d convert` / `h3d map` run on
   the same clips as files (whole process: start-up, reading, writing).

Usage: PYTHONPATH=build/release/python python3 scripts/bench_python.py [H3D_BIN] [--clips N]
Writes out/bench/python.md and prints it. Clips: the reference clips of ../shared/reference (when
present) and the bundled motions, cut or repeated to 196 frames, turned about the vertical.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests", "peer"))
import humanml3d_ref as ref  # noqa: E402

import h3dkit  # noqa: E402


def best(fn, repeat=5, number=1):
    """Best of `repeat` of the mean time of `number` calls, s."""
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        out.append((time.perf_counter() - t) / number)
    return min(out)


def run(cmd):
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed: {r.stderr[-2000:]}")
    return dt


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("h3d", nargs="?", default=os.path.join(ROOT, "build", "release", "cli", "h3d"))
    ap.add_argument("--clips", type=int, default=256)
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="h3d-bench-python-")
    try:
        run([a.h3d, "synth", "-o", os.path.join(tmp, "synth")])
        src = [np.load(os.path.join(tmp, "synth", "new_joints", f))
               for f in sorted(os.listdir(os.path.join(tmp, "synth", "new_joints")))]
        refdir = os.path.join(ROOT, "..", "shared", "reference", "humanml3d", "new_joints")
        if os.path.isdir(refdir):
            src += [np.load(os.path.join(refdir, f)) for f in sorted(os.listdir(refdir))]
        rng = np.random.default_rng(1)
        T = 196
        clips = []
        for k in range(a.clips):
            j = src[k % len(src)].astype(np.float64)
            j = np.concatenate([j] * (T // len(j) + 1))[:T]
            c, s = np.cos(rng.uniform(-np.pi, np.pi)), np.sin(rng.uniform(-np.pi, np.pi))
            x, z = j[..., 0].copy(), j[..., 2].copy()
            j[..., 0], j[..., 2] = c * x + s * z, -s * x + c * z
            clips.append(j.astype(np.float32))
        feats = [h3dkit.encode(j) for j in clips]  # (195, 263)
        pad = np.stack(feats)
        lengths = [len(f) for f in feats]
        jpad = np.stack([j[:195] for j in clips])
        os.makedirs(os.path.join(tmp, "feat"))
        os.makedirs(os.path.join(tmp, "joints"))
        for k, (f, j) in enumerate(zip(feats, clips)):
            np.save(os.path.join(tmp, "feat", f"{k:05d}.npy"), f)
            np.save(os.path.join(tmp, "joints", f"{k:05d}.npy"), j[:195])
        rows = []

        # 1. Per-call overhead on one frame.
        f1, j1, j2 = feats[0][:1].copy(), clips[0][:1].copy(), clips[0][:2].copy()
        for name, fn in [("decode (1, 263)", lambda: h3dkit.decode(f1)),
                         ("encode (2, 22, 3)", lambda: h3dkit.encode(j2)),
                         ("limb_spec (1, 22, 3)", lambda: h3dkit.limb_spec(j1)),
                         ("map (1, 22, 3), network", lambda: h3dkit.map(j1)),
                         ("NumPy reference decoder (1, 263)", lambda: ref.decode(f1))]:
            rows.append(("per call", name, f"{best(fn, 5, 200) * 1e6:.1f} us"))

        # 2. One 200-frame clip, float32 (HumanML3D's dtype) and float64. The NumPy decoder is
        # given the same array (it converts it to float64 itself) and timed in a process of its
        # own (in this one, h3dkit's kept buffers change glibc's choices for NumPy's temporaries
        # and slow it down up to 3x).
        f200 = np.concatenate([feats[0], feats[1]])[:200].copy()
        j200 = np.concatenate([clips[0], clips[1]])[:200].copy()
        # Random features (np.random.standard_normal, an implausible motion: the plausibility
        # check's exact path, and a UserWarning on every call, here not shown).
        cases = [("a bundled motion", f200),
                 ("random features", np.random.default_rng(7).standard_normal((200, 263)))]
        real = os.path.join(ROOT, "..", "shared", "reference", "humanml3d", "new_joint_vecs", "000000.npy")
        if os.path.exists(real):  # a HumanML3D clip, repeated to 200 frames
            r = np.load(real)
            cases.insert(0, ("HumanML3D 000000", np.concatenate([r, r])[:200].copy()))
        numpy_timer = (
            "import sys, time, numpy as np\n"
            f"sys.path.insert(0, {os.path.join(ROOT, 'tests', 'peer')!r})\n"
            "import humanml3d_ref as ref\n"
            "x = np.load(sys.argv[1]); m = []\n"
            "for _ in range(7):\n"
            "    t = time.perf_counter()\n"
            "    for _ in range(20): ref.decode(x)\n"
            "    m.append((time.perf_counter() - t) / 20)\n"
            "print(min(m))\n")
        for (label, f), dt in [(c, d) for c in cases for d in (np.float32, np.float64)]:
            x = f.astype(dt)
            path = os.path.join(tmp, "clip200.npy")
            np.save(path, x)
            # Three rounds, each the NumPy process and then h3dkit, both the fastest of their
            # repeats, and the fastest of the rounds kept for each: a shared VM's neighbours slow
            # either side by up to 2x for seconds at a time, and what is left is the code's speed.
            tn = th = float("inf")
            for _ in range(3):
                tn = min(tn, float(subprocess.run([sys.executable, "-c", numpy_timer, path],
                                                  capture_output=True, text=True,
                                                  check=True).stdout))
                # Warmed up first (0.1-0.2 s of calls): the first few milliseconds after the NumPy
                # process ran are up to 2x slower on this VM, whichever function is timed.
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    best(lambda: h3dkit.decode(x), 1, 5000)
                    th = min(th, best(lambda: h3dkit.decode(x), 15, 200))
            rows.append((f"200 frames, {label}", f"h3dkit.decode, {np.dtype(dt).name}",
                         f"{th * 1e6:.0f} us, {tn / th:.1f}x the NumPy decoder ({tn * 1e6:.0f} us)"))
        te = best(lambda: h3dkit.encode(j200), 7, 20)
        tne = best(lambda: ref.encode(j200.astype(np.float64)), 3, 2)
        rows.append(("200 frames", "h3dkit.encode", f"{te * 1e6:.0f} us, {tne / te:.0f}x the NumPy encoder ({tne * 1e3:.1f} ms)"))

        # 3. Batches, against NumPy and against h3d on files.
        N = len(feats)
        frames = sum(lengths)
        tb = best(lambda: h3dkit.decode(pad, lengths=lengths), 5)
        tb1 = best(lambda: h3dkit.decode(pad, lengths=lengths, threads=1), 3)
        tnb = best(lambda: [ref.decode(f) for f in feats[:32]], 1) * N / 32
        tc = min(run([a.h3d, "convert", "--to", "joints", "-q", os.path.join(tmp, "feat"), "-o",
                      os.path.join(tmp, "out_dec")]) for _ in range(3))
        rows.append((f"decode {N} x 195", "h3dkit.decode(batch), all cores", f"{frames / tb:,.0f} frames/s"))
        rows.append((f"decode {N} x 195", "h3dkit.decode(batch), 1 thread", f"{frames / tb1:,.0f} frames/s"))
        rows.append((f"decode {N} x 195", "NumPy decoder, clip by clip", f"{frames / tnb:,.0f} frames/s"))
        rows.append((f"decode {N} x 195", "h3d convert on the files (whole process)", f"{frames / tc:,.0f} frames/s"))
        tm = best(lambda: h3dkit.map(jpad, lengths=lengths), 3)
        tmf = best(lambda: h3dkit.map(jpad, lengths=lengths, model="fast"), 3)
        tcm = min(run([a.h3d, "map", "--method", "net", "-q", os.path.join(tmp, "joints"), "-o",
                       os.path.join(tmp, "out_map")]) for _ in range(2))
        sub = [clips[k][:195] for k in range(8)]
        tnl = best(lambda: h3dkit.map(sub, method="nlopt"), 1)
        rows.append((f"map {N} x 195", "h3dkit.map(batch), network, all cores", f"{frames / tm:,.0f} frames/s"))
        rows.append((f"map {N} x 195", "h3dkit.map(batch), model='fast'", f"{frames / tmf:,.0f} frames/s"))
        rows.append((f"map {N} x 195", "h3d map --method net on the files (whole process)", f"{frames / tcm:,.0f} frames/s"))
        rows.append((f"map 8 x 195", "h3dkit.map(list), method='nlopt'", f"{8 * 195 / tnl:,.0f} frames/s"))

        out = ["| case | call | time / throughput |", "|---|---|---|"]
        out += [f"| {a_} | {b_} | {c_} |" for a_, b_, c_ in rows]
        text = "\n".join(out) + "\n"
        os.makedirs(os.path.join(ROOT, "out", "bench"), exist_ok=True)
        with open(os.path.join(ROOT, "out", "bench", "python.md"), "w") as fh:
            fh.write(text)
        print(text)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
