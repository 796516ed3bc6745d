#!/usr/bin/env python3
"""Times the NumPy peer (humanml3d_ref.py) on the first N clips of a features folder and a joints folder:
the side-by-side reference figure of scripts/bench.sh. One core (NumPy's elementwise code is
single-threaded). Prints one JSON object:
  decode_fps, encode_fps             frames/s, in memory (arrays already loaded)
  decode_file_fps, encode_file_fps   frames/s, file to file (np.load, convert, float32 np.save)
Frames are input frames: feature rows for decoding, joint frames for encoding.

  bench_peer.py --features DIR --joints DIR --clips N --tmp DIR
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import numpy as np  # noqa: E402

import humanml3d_ref as peer  # noqa: E402


def first(d, n):
    return [os.path.join(d, f) for f in sorted(os.listdir(d)) if f.endswith(".npy")][:n]


def best_of(fn, reps):
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--features", required=True)
    ap.add_argument("--joints", required=True)
    ap.add_argument("--clips", type=int, default=100)
    ap.add_argument("--tmp", required=True)
    ap.add_argument("--reps", type=int, default=2)
    a = ap.parse_args()
    os.makedirs(a.tmp, exist_ok=True)
    fpaths, jpaths = first(a.features, a.clips), first(a.joints, a.clips)
    feats = [np.load(p) for p in fpaths]
    joints = [np.load(p) for p in jpaths]
    nf = sum(f.shape[0] for f in feats)
    nj = sum(j.shape[0] for j in joints)

    def dec_mem():
        for f in feats:
            peer.decode(f)

    def enc_mem():
        for j in joints:
            peer.encode(j)

    def dec_file():
        for p in fpaths:
            np.save(os.path.join(a.tmp, os.path.basename(p)), peer.decode(np.load(p)).astype(np.float32))

    def enc_file():
        for p in jpaths:
            np.save(os.path.join(a.tmp, os.path.basename(p)), peer.encode(np.load(p)).astype(np.float32))

    out = dict(clips=len(feats), decode_frames=nf, encode_frames=nj,
               decode_fps=nf / best_of(dec_mem, a.reps), encode_fps=nj / best_of(enc_mem, a.reps),
               decode_file_fps=nf / best_of(dec_file, a.reps), encode_file_fps=nj / best_of(enc_file, a.reps))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
