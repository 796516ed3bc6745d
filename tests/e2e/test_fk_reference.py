#!/usr/bin/env python3
# h3d-test: needs mapper
"""`h3d fk` and `h3d spec` against independent NumPy implementations, through the real program.

1. FK: an independent reading of the reference URDF (../shared/reference/nao/naoV50_generated_urdf/
   nao.urdf, parsed here with xml.etree: origins xyz/rpy, axis rotations, mimic joints) at random
   configurations within the limits, compared with `h3d fk --urdf REF --links --float64`: every
   link frame within 1e-9 m (float64 outputs), the spec of pipeline.md section 2 within 1e-12
   (float64) and 1e-6 (the float32 output), for both --hand-offset seed and urdf.
2. Spec: an independent implementation of paper mode (pipeline.md section 2, the seed's recipe),
   checked first against the seed's own 001_limb_spec.npy, compared with `h3d spec` within 1e-5
   (quaternion sign aside) on the reference clips and on turned, tilted, scaled, moved, reversed,
   cut, float64 and (T,66) variants of them; the same for heading mode (the default) within 1e-9;
   and the invariance of heading and robust modes to turning a clip about the vertical.
Needs Debian's python3-numpy. Exit 0 = pass, 1 = failure (each printed), 77 = skipped (no
reference folder).
"""

import math
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

try:
    import numpy as np
except ImportError:
    print("numpy is not installed (python3-numpy): skipped")
    sys.exit(77)

H3D = os.environ.get("H3D_BIN", "")
REF = os.environ.get("H3D_REFERENCE_DIR", "")
if not os.access(H3D, os.X_OK):
    print(f"h3d program not found: H3D_BIN={H3D!r}")
    sys.exit(1)
if not REF or not os.path.isdir(REF):
    print("../shared/reference is absent (set H3D_REFERENCE_DIR): skipped")
    sys.exit(77)

TMP = os.path.join(os.environ.get("H3D_TEST_TMP", "/tmp/h3d-tests"), "e2e_fk_reference")
shutil.rmtree(TMP, ignore_errors=True)
os.makedirs(TMP)
URDF = os.path.join(REF, "nao", "naoV50_generated_urdf", "nao.urdf")
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print("FAIL:", what)
    return cond


def h3d(*args):
    r = subprocess.run([H3D, *args], capture_output=True, text=True, errors="replace")
    if r.returncode != 0:
        print(r.stdout, r.stderr)
    return r


# --- 1. independent FK of the reference URDF --------------------------------------------------------

# nao.md's table order: the angle vectors h3d reads.
CONTROLLED = ["LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw",
              "RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw",
              "LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll",
              "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll"]


def rpy_matrix(r, p, y):
    """URDF: fixed-axis roll about x, then pitch about y, then yaw about z: Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def axis_angle(axis, a):
    k = np.asarray(axis, float)
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * (K @ K)


def floats(text, default):
    return [float(v) for v in text.split()] if text is not None else default


def read_urdf(path):
    root = ET.parse(path).getroot()
    joints = {}
    for j in root.findall("joint"):
        o = j.find("origin")
        a = j.find("axis")
        lim = j.find("limit")
        mim = j.find("mimic")
        joints[j.get("name")] = {
            "type": j.get("type"),
            "parent": j.find("parent").get("link"),
            "child": j.find("child").get("link"),
            "xyz": np.array(floats(o.get("xyz") if o is not None else None, [0, 0, 0])),
            "R": rpy_matrix(*floats(o.get("rpy") if o is not None else None, [0, 0, 0])),
            "axis": floats(a.get("xyz") if a is not None else None, [1, 0, 0]),
            "lower": float(lim.get("lower", 0)) if lim is not None else 0.0,
            "upper": float(lim.get("upper", 0)) if lim is not None else 0.0,
            "mimic": None if mim is None else (mim.get("joint"), float(mim.get("multiplier", 1)),
                                                float(mim.get("offset", 0))),
        }
    links = [l.get("name") for l in root.findall("link")]
    return joints, links


JOINTS, LINKS = read_urdf(URDF)
BY_CHILD = {j["child"]: (name, j) for name, j in JOINTS.items()}


def joint_value(name, q):
    j = JOINTS[name]
    if j["type"] == "fixed":
        return 0.0
    if j["mimic"] is not None:
        master, mult, off = j["mimic"]
        return mult * joint_value(master, q) + off
    return q[CONTROLLED.index(name)] if name in CONTROLLED else 0.0


def link_frame(link, q, memo):
    """(R, p) of `link` in the URDF's root frame, by composing joints from the root."""
    if link in memo:
        return memo[link]
    if link not in BY_CHILD:
        memo[link] = (np.eye(3), np.zeros(3))
        return memo[link]
    name, j = BY_CHILD[link]
    Rp, pp = link_frame(j["parent"], q, memo)
    R = Rp @ j["R"]
    p = pp + Rp @ j["xyz"]
    v = joint_value(name, q)
    if j["type"] in ("revolute", "continuous"):
        R = R @ axis_angle(j["axis"], v)
    elif j["type"] == "prismatic":
        p = p + R @ (np.asarray(j["axis"]) / np.linalg.norm(j["axis"]) * v)
    memo[link] = (R, p)
    return memo[link]


def frames_in_torso(q):
    memo = {}
    Rt, pt = link_frame("torso", q, memo)
    out = {}
    for l in LINKS:
        R, p = link_frame(l, q, memo)
        out[l] = (Rt.T @ R, Rt.T @ (p - pt))
    return out


def quat_of(R):
    """(w, x, y, z), w >= 0, from the largest of the four squared components."""
    t = np.trace(R)
    c = [1 + t, 1 + 2 * R[0, 0] - t, 1 + 2 * R[1, 1] - t, 1 + 2 * R[2, 2] - t]
    i = int(np.argmax(c))
    s = 2 * math.sqrt(c[i])
    if i == 0:
        q = [s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif i == 1:
        q = [(R[2, 1] - R[1, 2]) / s, s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif i == 2:
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s]
    else:
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4]
    q = np.array(q)
    return -q if q[0] < 0 else q


# pipeline.md section 2, robot side: torso frame moved down to hip height (85 mm), limb bases and
# normalisation lengths of nao.md.
SPEC_ORIGIN = np.array([0, 0, -0.085])
LIMBS = [("l_wrist", "l_gripper", [0, 0.098, 0.185], 0.2196),
         ("r_wrist", "r_gripper", [0, -0.098, 0.185], 0.2196),
         ("l_sole", None, [0, 0.050, 0], 0.24809),
         ("r_sole", None, [0, -0.050, 0], 0.24809)]
SEED_HAND = np.array([0.05775, 0, 0.01231])  # the seed's hand point: 12.31 mm ABOVE the wrist axis


def robot_spec(frames, hand):
    out = np.zeros((4, 7))
    for k, (link, gripper, base, length) in enumerate(LIMBS):
        if gripper is not None and hand == "urdf":
            R, p = frames[gripper]
        else:
            R, p = frames[link]
            if gripper is not None:
                p = p + R @ SEED_HAND
        out[k, :3] = (p - SPEC_ORIGIN - np.asarray(base)) / length
        out[k, 3:] = quat_of(R)
    return out


def quat_sign_aside(a, b):
    """Max difference of (...,7) specs, each quaternion compared up to its sign."""
    dp = np.abs(a[..., :3] - b[..., :3]).max(initial=0)
    dq = np.minimum(np.abs(a[..., 3:] - b[..., 3:]).max(-1), np.abs(a[..., 3:] + b[..., 3:]).max(-1))
    return max(dp, dq.max(initial=0))


rng = np.random.default_rng(20250613)
lower = np.array([JOINTS[n]["lower"] for n in CONTROLLED])
upper = np.array([JOINTS[n]["upper"] for n in CONTROLLED])
Q = rng.uniform(lower, upper, size=(60, 21))
Q[0] = 0.0
Q[1] = lower
Q[2] = upper
qfile = os.path.join(TMP, "angles", "q.npy")
os.makedirs(os.path.dirname(qfile))
np.save(qfile, Q)

for hand in ("seed", "urdf"):
    out = os.path.join(TMP, "fk_" + hand)
    r = h3d("fk", "-q", "--urdf", URDF, "--hand-offset", hand, "--float64", "--links", qfile, "-o", out)
    if not check(r.returncode == 0, f"h3d fk --hand-offset {hand} exits 0 (got {r.returncode})"):
        continue
    spec32 = np.load(os.path.join(out, "q.npy"))
    spec64 = np.load(os.path.join(out, "q.npy.f64.npy"))
    links = np.load(os.path.join(out, "q.npy.links.npy"))
    with open(os.path.join(out, "q.npy.links.txt")) as f:
        names = f.read().split()
    check(spec32.dtype == np.float32 and spec32.shape == (60, 4, 7), f"{hand}: (60,4,7) float32")
    check(spec64.dtype == np.float64, f"{hand}: the --float64 spec is float64")
    check(links.shape == (60, len(names), 4, 4), f"{hand}: links shape {links.shape}")
    check(sorted(names) == sorted(LINKS), f"{hand}: every URDF link is written once")
    worst_p = worst_R = worst_s = worst_s32 = 0.0
    for t in range(60):
        fr = frames_in_torso(Q[t])
        for i, n in enumerate(names):
            R, p = fr[n]
            worst_p = max(worst_p, np.abs(links[t, i, :3, 3] - p).max())
            worst_R = max(worst_R, np.abs(links[t, i, :3, :3] - R).max())
        want = robot_spec(fr, hand)
        worst_s = max(worst_s, quat_sign_aside(spec64[t], want))
        worst_s32 = max(worst_s32, quat_sign_aside(spec32[t].astype(np.float64), want))
    print(f"fk {hand}: link positions {worst_p:.2e} m, rotations {worst_R:.2e}, "
          f"spec {worst_s:.2e} (float64) {worst_s32:.2e} (float32)")
    check(worst_p < 1e-9, f"{hand}: link positions within 1e-9 m (got {worst_p:.3e})")
    check(worst_R < 1e-9, f"{hand}: link rotations within 1e-9 (got {worst_R:.3e})")
    check(worst_s < 1e-12, f"{hand}: float64 spec within 1e-12 (got {worst_s:.3e})")
    check(worst_s32 < 1e-6, f"{hand}: float32 spec within 1e-6 (got {worst_s32:.3e})")

# Angles beyond the limits: warned about, not clamped.
Qx = Q[3:8].copy()  # random angles inside the limits (the zero pose is not: ElbowRoll)
Qx[3, 0] = upper[0] + 0.3
np.save(os.path.join(TMP, "angles_out.npy"), Qx)
r = h3d("fk", "--urdf", URDF, "--float64", os.path.join(TMP, "angles_out.npy"), "-o", os.path.join(TMP, "fk_out"))
check(r.returncode == 0 and "1 of 105 angles outside the joint limits" in r.stderr,
      "an angle beyond its limit is reported")
if r.returncode == 0:
    s = np.load(os.path.join(TMP, "fk_out", "angles_out.npy.f64.npy"))
    check(quat_sign_aside(s[3], robot_spec(frames_in_torso(Qx[3]), "seed")) < 1e-12,
          "an angle beyond its limit is used as given")

# --- 2. independent paper-mode spec ----------------------------------------------------------------


def normalise(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def procedure1(v1, v2):
    a, b = v1 / np.linalg.norm(v1), v2 / np.linalg.norm(v2)
    k = np.cross(a, b)
    theta = math.acos(float(np.clip(np.dot(a, b), -1, 1)))
    if np.linalg.norm(k) < 1e-2:
        return np.eye(3)
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * (K @ K)


def seed_quat(R):
    w = math.sqrt(max(0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
    return [w, x, y, z]


def paper_spec(joints):
    J = np.asarray(joints, np.float64).reshape(-1, 22, 3)[..., [2, 0, 1]]  # robot (x,y,z) = human (z,x,y)
    T = len(J)
    f = normalise(np.cross(J[:, 2] - J[:, 0], J[:, 1] - J[:, 0]))
    R = [procedure1(f[t], f[0]) for t in range(T)]
    arms = [(16, 18, 20), (17, 19, 21)]
    legs = [(1, 4, 7, 10), (2, 5, 8, 11)]
    arm_len = [max(0.5, np.max(np.linalg.norm(J[:, e] - J[:, s], axis=1) + np.linalg.norm(J[:, w] - J[:, e], axis=1)))
               for s, e, w in arms]
    leg_len = [max(0.5, np.max(np.linalg.norm(J[:, k] - J[:, h], axis=1) + np.linalg.norm(J[:, a] - J[:, k], axis=1)))
               for h, k, a, _ in legs]
    out = np.zeros((T, 4, 7))
    x = np.array([1.0, 0, 0])
    for t in range(T):
        for i, (s, e, w) in enumerate(arms):
            out[t, i, :3] = R[t] @ (J[t, w] - J[t, s]) / arm_len[i]
            out[t, i, 3:] = seed_quat(procedure1(x, R[t] @ (J[t, w] - J[t, e])))
        for i, (h, k, a, ft) in enumerate(legs):
            out[t, 2 + i, :3] = R[t] @ (J[t, a] - J[t, h]) / leg_len[i]
            d = R[t] @ (J[t, ft] - J[t, a])
            d[2] = 0
            out[t, 2 + i, 3:] = seed_quat(procedure1(x, d / np.linalg.norm(d)))
    return out


# The independent implementation is itself checked against the seed's files first.
for name in ("001", "001_mirror"):
    J = np.load(os.path.join(REF, "text2motion-nao", name + ".npy"))
    want = np.load(os.path.join(REF, "text2motion-nao", name + "_limb_spec.npy")).astype(np.float64)
    d = quat_sign_aside(paper_spec(J), want)
    print(f"numpy paper spec vs {name}_limb_spec.npy: {d:.2e}")
    check(d < 1e-5, f"the NumPy paper spec reproduces {name}_limb_spec.npy (got {d:.3e})")


def yaw(J, a):
    """Turns a clip about the vertical (HumanML3D Y) through its first root position."""
    c, s = math.cos(a), math.sin(a)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    o = J[0, 0]
    return (J - o) @ R.T + o


def random_rotation(rng, max_angle):
    k = rng.normal(size=3)
    return axis_angle(k, rng.uniform(-max_angle, max_angle))


clips = {}
for d in (os.path.join(REF, "humanml3d", "new_joints"), os.path.join(REF, "text2motion-nao")):
    for f in sorted(os.listdir(d)):
        if f.endswith(".npy") and (d.endswith("new_joints") or f in ("001.npy", "001_mirror.npy")):
            clips[f[:-4]] = np.load(os.path.join(d, f)).astype(np.float64)

cases = {}
for name, J in clips.items():
    cases[name] = J
    cases[name + "_yaw"] = yaw(J, rng.uniform(-math.pi, math.pi))
    cases[name + "_tilt"] = J @ random_rotation(rng, 0.6).T  # an odd world frame
    cases[name + "_big"] = 1.7 * J + np.array([3.0, -0.2, -7.5])  # longer limbs (over the 0.5 m floor)
    cases[name + "_small"] = 0.4 * J  # every limb under the floor
    cases[name + "_rev"] = J[::-1].copy()
    cases[name + "_cut"] = J[7:19].copy()
    cases[name + "_one"] = J[len(J) // 2:len(J) // 2 + 1].copy()
    cases[name + "_turn180"] = np.concatenate([J[:5], yaw(J[5:10], math.pi)])  # near-opposite forwards

src = os.path.join(TMP, "clips")
os.makedirs(src)
for name, J in cases.items():
    if name.endswith("_big"):
        np.save(os.path.join(src, name + ".npy"), J)  # float64 input
    elif name.endswith("_rev"):
        np.save(os.path.join(src, name + ".npy"), J.reshape(len(J), 66).astype(np.float32))  # (T,66)
    else:
        np.save(os.path.join(src, name + ".npy"), J.astype(np.float32))
r = h3d("spec", "-q", "--mode", "paper", src, "-o", os.path.join(TMP, "spec_paper"))
check(r.returncode == 0, f"h3d spec on {len(cases)} clips exits 0 (got {r.returncode})")
worst = (0.0, "")
for name, J in cases.items():
    out = os.path.join(TMP, "spec_paper", name + ".npy")
    if not check(os.path.exists(out), f"{name}: spec written"):
        continue
    got = np.load(out)
    J32 = J.astype(np.float32).astype(np.float64) if not name.endswith("_big") else J
    want = paper_spec(J32)
    check(got.dtype == np.float32 and got.shape == want.shape, f"{name}: shape {got.shape} float32")
    d = quat_sign_aside(got.astype(np.float64), want)
    worst = max(worst, (d, name))
    check(d < 1e-5, f"{name}: h3d spec (paper) vs NumPy within 1e-5 (got {d:.3e})")
print(f"h3d spec --mode paper vs NumPy on {len(cases)} clips: worst {worst[0]:.2e} ({worst[1]})")

# Features: h3d decodes (T,263) first.
r = h3d("spec", "-q", "--mode", "paper", os.path.join(REF, "humanml3d", "new_joint_vecs", "007005.npy"), "-o", os.path.join(TMP, "spec_feat"))
if check(r.returncode == 0, "h3d spec on features exits 0"):
    d = quat_sign_aside(np.load(os.path.join(TMP, "spec_feat", "007005.npy")).astype(np.float64),
                        paper_spec(clips["007005"]))
    check(d < 1e-5, f"features 007005: spec of the decoded joints within 1e-5 (got {d:.3e})")

# Heading mode (the default): an independent implementation of its formulas (the frame's own
# heading from the hips' across vector by atan2, exact shortest-arc rotations, paper mode's lengths
# and heading-only feet) on the same 81 clips, and its invariance to turning.


def shortest_arc_from_x(d):
    d = d / np.linalg.norm(d)
    q = np.array([1 + d[0], 0.0, -d[2], d[1]])  # (1 + x.d, x cross d)
    if q[0] < 1e-12:  # opposite to x: half a turn about the vertical
        return np.array([0.0, 0.0, 0.0, 1.0])
    return q / np.linalg.norm(q)


def heading_spec(joints):
    J = np.asarray(joints, np.float64).reshape(-1, 22, 3)[..., [2, 0, 1]]
    T = len(J)
    arms = [(16, 18, 20), (17, 19, 21)]
    legs = [(1, 4, 7, 10), (2, 5, 8, 11)]
    arm_len = [max(0.5, np.max(np.linalg.norm(J[:, e] - J[:, s], axis=1) + np.linalg.norm(J[:, w] - J[:, e], axis=1)))
               for s, e, w in arms]
    leg_len = [max(0.5, np.max(np.linalg.norm(J[:, k] - J[:, h], axis=1) + np.linalg.norm(J[:, a] - J[:, k], axis=1)))
               for h, k, a, _ in legs]
    out = np.zeros((T, 4, 7))
    for t in range(T):
        a = J[t, 1] - J[t, 2]
        a = a / np.linalg.norm(a)
        fwd = np.array([a[1], -a[0]])
        assert np.linalg.norm(fwd) > 0.3, "a clip whose heading needs the fallbacks"
        psi = math.atan2(fwd[1], fwd[0])
        c, s_ = math.cos(psi), math.sin(psi)
        R = np.array([[c, s_, 0], [-s_, c, 0], [0, 0, 1]])  # Rz(-psi)
        for i, (sh, e, w) in enumerate(arms):
            out[t, i, :3] = R @ (J[t, w] - J[t, sh]) / arm_len[i]
            out[t, i, 3:] = shortest_arc_from_x(R @ (J[t, w] - J[t, e]))
        for i, (h, k, an, ft) in enumerate(legs):
            out[t, 2 + i, :3] = R @ (J[t, an] - J[t, h]) / leg_len[i]
            d = R @ (J[t, ft] - J[t, an])
            d[2] = 0
            out[t, 2 + i, 3:] = shortest_arc_from_x(d)
    return out


r = h3d("spec", "-q", "--float64", src, "-o", os.path.join(TMP, "spec_heading"))
check(r.returncode == 0, f"h3d spec (default mode) on {len(cases)} clips exits 0 (got {r.returncode})")
worst = (0.0, "")
for name, J in cases.items():
    out = os.path.join(TMP, "spec_heading", name + ".npy.f64.npy")
    if not check(os.path.exists(out), f"{name}: heading spec written"):
        continue
    got = np.load(out)
    J32 = J.astype(np.float32).astype(np.float64) if not name.endswith("_big") else J
    d = quat_sign_aside(got, heading_spec(J32))
    worst = max(worst, (d, name))
    check(d < 1e-9, f"{name}: h3d spec (heading) vs NumPy within 1e-9 (got {d:.3e})")
print(f"h3d spec (heading, the default) vs NumPy on {len(cases)} clips: worst {worst[0]:.2e} ({worst[1]})")

# Robust mode: turning a clip about the vertical does not change its spec.
rob = os.path.join(TMP, "robust_in")
os.makedirs(rob)
for name, J in clips.items():
    np.save(os.path.join(rob, name + ".npy"), J)
    np.save(os.path.join(rob, name + "_yaw.npy"), yaw(J, rng.uniform(-math.pi, math.pi)))
for mode in ("robust", "heading"):
    r = h3d("spec", "-q", "--mode", mode, "--float64", rob, "-o", os.path.join(TMP, "spec_" + mode + "_yaw"))
    if check(r.returncode == 0, f"h3d spec --mode {mode} exits 0"):
        for name in clips:
            a = np.load(os.path.join(TMP, "spec_" + mode + "_yaw", name + ".npy.f64.npy"))
            b = np.load(os.path.join(TMP, "spec_" + mode + "_yaw", name + "_yaw.npy.f64.npy"))
            d = quat_sign_aside(a, b)
            check(d < 1e-9, f"{mode} {name}: invariant to turning the clip (got {d:.3e})")

if failures:
    print(f"{len(failures)} failure(s)")
    sys.exit(1)
print("all passed")
