#!/usr/bin/env python3
"""Synthetic joint corpus for scripts/bench.sh: N clips of F frames made from a few source clips (the
`h3d synth` motions and, where present, the reference new_joints), each played forward and backward
(so that any length can be cut from it) from a random start frame, turned about Y by a random angle and
moved by a random offset. Writes OUT/ID.npy, float32 (F, 22, 3); IDs are clip_000000, clip_000001, ...

  make_bench_corpus.py --out DIR --clips N --frames F [--seed S] SOURCE_DIR...

  link_corpus: make_bench_corpus.py --link-from DIR --out DIR --clips N
      fills OUT with N hard links cycling over DIR's files (a large corpus without the disk space).
"""

import argparse
import os
import sys

import numpy as np


def load_sources(dirs):
    clips = []
    for d in dirs:
        if not os.path.isdir(d):
            continue
        for n in sorted(os.listdir(d)):
            if not n.endswith(".npy"):
                continue
            a = np.load(os.path.join(d, n))
            if a.ndim == 3 and a.shape[1:] == (22, 3) and a.shape[0] >= 2 and np.isfinite(a).all():
                clips.append(a.astype(np.float64))
    return clips


def ping_pong(a, start, frames):
    T = a.shape[0]
    period = 2 * (T - 1)
    k = (start + np.arange(frames)) % period
    k = np.where(k >= T, period - k, k)
    return a[k]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--clips", type=int, required=True)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=20240611)
    ap.add_argument("--link-from")
    ap.add_argument("sources", nargs="*")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    if a.link_from:
        names = sorted(n for n in os.listdir(a.link_from) if n.endswith(".npy"))
        if not names:
            sys.exit("no .npy files in %s" % a.link_from)
        for i in range(a.clips):
            os.link(os.path.join(a.link_from, names[i % len(names)]), os.path.join(a.out, "clip_%06d.npy" % i))
        return 0
    src = load_sources(a.sources)
    if not src:
        sys.exit("no source clips in %s" % a.sources)
    rng = np.random.default_rng(a.seed)
    for i in range(a.clips):
        s = src[i % len(src)]
        j = ping_pong(s, int(rng.integers(0, 2 * (s.shape[0] - 1))), a.frames)
        ang = rng.uniform(0, 2 * np.pi)
        c, sn = np.cos(ang), np.sin(ang)
        rot = np.array([[c, 0, sn], [0, 1, 0], [-sn, 0, c]])
        j = j @ rot.T + np.array([rng.uniform(-5, 5), 0.0, rng.uniform(-5, 5)])
        np.save(os.path.join(a.out, "clip_%06d.npy" % i), j.astype(np.float32))
    return 0


if __name__ == "__main__":
    sys.exit(main())
