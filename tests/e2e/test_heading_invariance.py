#!/usr/bin/env python3
# h3d-test: needs mapper
"""The same motion facing any direction, or turning in place, maps to the same angles (issue:
within 0.02 rad), through the real program with default options: `h3d map` (the IK, NLopt, heading
mode) and `h3d map --method net` (the bundled network, in the heading mode it was trained on).

Each clip (the bundled motions, and the reference HumanML3D clips where ../shared/reference is
present) is turned about the vertical through its root: by a constant angle, by 180 degrees, and
turning in place through 180 degrees over the clip while it moves sideways; the angles of every
variant are compared with the unturned clip's. Needs Debian's python3-numpy.
Exit 0 = pass, 1 = failure, 77 = skipped (no numpy).
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from h3dtest import check, finish, h3d, require_h3d, scratch  # noqa: E402

try:
    import numpy as np
except ImportError:
    print("skipped: python3-numpy is not installed")
    sys.exit(77)

require_h3d()
TMP = scratch("e2e_heading_invariance")
TOL = 0.02  # rad

r = h3d("synth", "-o", os.path.join(TMP, "synth"))
check(r.returncode == 0, f"h3d synth: {r.stderr}")
clips = {}
for d in (os.path.join(TMP, "synth", "new_joints"),
          os.path.join(os.environ.get("H3D_REFERENCE_DIR", ""), "humanml3d", "new_joints")):
    if os.path.isdir(d):
        for f in sorted(os.listdir(d)):
            if f.endswith(".npy"):
                clips[f[:-4]] = np.load(os.path.join(d, f)).astype(np.float64)


def turned(J, yaw, drift=0.0):
    """Each frame t turned by yaw[t] about the vertical (HumanML3D Y) through its root, and moved
    sideways by drift * t metres."""
    out = np.empty_like(J)
    for t in range(len(J)):
        c, s = np.cos(yaw[t]), np.sin(yaw[t])
        R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        root = J[t, 0]
        out[t] = (J[t] - root) @ R.T + root + np.array([drift * t, 0, 0.5 * drift * t])
    return out


src = os.path.join(TMP, "in")
os.makedirs(src)
variants = ["yaw_1.3", "yaw_180", "turning_180"]
for name, J in clips.items():
    T = len(J)
    np.save(os.path.join(src, name + ".npy"), J.astype(np.float32))
    np.save(os.path.join(src, name + "__yaw_1.3.npy"), turned(J, np.full(T, 1.3)).astype(np.float32))
    np.save(os.path.join(src, name + "__yaw_180.npy"), turned(J, np.full(T, np.pi)).astype(np.float32))
    np.save(os.path.join(src, name + "__turning_180.npy"),
            turned(J, np.linspace(0, np.pi, T), drift=0.01).astype(np.float32))

for label, args in (("h3d map (defaults: NLopt, heading mode)", []),
                    ("h3d map --method net", ["--method", "net"])):
    out = os.path.join(TMP, "out_" + ("nlopt" if not args else "net"))
    r = h3d("map", src, "-o", out, "-q", *args)
    if not check(r.returncode == 0, f"{label}: exit {r.returncode}: {r.stderr[-500:]}"):
        continue
    worst = (0.0, "")
    for name in clips:
        base = np.load(os.path.join(out, name + ".npy")).astype(np.float64)
        for v in variants:
            q = np.load(os.path.join(out, f"{name}__{v}.npy")).astype(np.float64)
            d = float(np.abs(q - base).max())
            worst = max(worst, (d, f"{name} {v}"))
            check(d <= TOL, f"{label}: {name} {v}: angles differ by up to {d:.4f} rad (tolerance {TOL})")
    print(f"{label}: {len(clips)} clips x {len(variants)} turns, worst difference "
          f"{worst[0]:.2e} rad ({worst[1]})")
finish("heading invariance")
