"""An independent NumPy implementation of the HumanML3D reference pipeline, written from
../shared/docs/humanml3d.md (decoder, encoder and their quirks). It is the peer the end-to-end tests
compare `h3d convert` with, and the side-by-side reference figure of scripts/bench.sh.

Only NumPy is used. Everything is computed in float64 unless a function is asked for another dtype:
decode(..., dtype=np.float32) emulates the float32 torch reference (every elementwise operation
rounded to float32, the cumulative sums accumulated in float64 and rounded to float32 as torch's CPU
cumsum does).

Public functions:
  decode(features, joints_num=22, dtype=np.float64)     (T, 12J-1) -> (T, J, 3)
  encode(joints, feet_thre=0.002, ...)                  (T, 22, 3) -> (T-1, 263) float64
  gaussian_kernel(sigma, truncate=4.0)                  scipy.ndimage.gaussian_filter1d's weights
  gaussian_filter_time(x, sigma)                        filter along axis 0, mode 'nearest'
  smooth(joints, sigma)                                 = gaussian_filter_time on (T, J, 3)
  mirror(joints)                                        negate x, swap left/right joints
  denormalise(features, mean, std), normalise(features, mean, std)

Run as a script to validate against ../shared/reference/humanml3d (exit 0 = agrees, 77 = no reference).
"""

import os
import sys

import numpy as np

# --- Skeleton (humanml3d.md, "Skeleton") ---------------------------------------------------------------

JOINTS = 22
PARENTS = np.array([-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19])
RAW_OFFSETS = np.array([
    [0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, -1, 0],
    [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1],
    [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0]], dtype=np.float64)
TARGET_LENGTHS = np.array([
    0.0, 0.1030740, 0.1098834, 0.1315682, 0.3936232, 0.3901882, 0.1431902, 0.4324330, 0.4256434,
    0.0573647, 0.1433818, 0.1494191, 0.2193600, 0.1374868, 0.1433828, 0.1030392, 0.1316140,
    0.1229844, 0.2568399, 0.2630919, 0.2660118, 0.2698763])
TARGET_OFFSETS = RAW_OFFSETS * TARGET_LENGTHS[:, None]
CHAINS = [[0, 2, 5, 8, 11], [0, 1, 4, 7, 10], [0, 3, 6, 9, 12, 15], [9, 14, 17, 19, 21], [9, 13, 16, 18, 20]]
# Face joints as the reference lists them: right hip, left hip, right shoulder, left shoulder.
R_HIP, L_HIP, R_SHOULDER, L_SHOULDER = 2, 1, 17, 16
LEG_JOINTS = (5, 8)          # bones whose lengths give the uniform-skeleton scale
FEET_LEFT = (7, 10)          # ankle, foot
FEET_RIGHT = (8, 11)
MIRROR_LEFT = [1, 4, 7, 10, 13, 16, 18, 20]
MIRROR_RIGHT = [2, 5, 8, 11, 14, 17, 19, 21]
FPS = 20


def feature_dim(joints_num=JOINTS):
    return 12 * joints_num - 1


# --- Quaternions (w, x, y, z), Hamilton product (humanml3d.md, "Quaternions and 6D rotations") -----------

def qmul(a, b):
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def qinv(q):
    out = q.copy()
    out[..., 1:] = -out[..., 1:]
    return out


def _cross(a, b):
    # Written out (rather than np.cross) so that every operation keeps the operands' dtype.
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def qrot(q, v):
    """Rotates v by q: v + 2 (w (u x v) + u x (u x v)), u the vector part. Broadcasts."""
    shape = np.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    q = np.broadcast_to(q, shape + (4,))
    v = np.broadcast_to(v, shape + (3,))
    u = q[..., 1:]
    w = q[..., :1]
    uv = _cross(u, v)
    uuv = _cross(u, uv)
    two = np.asarray(2, dtype=v.dtype)
    return v + two * (w * uv + uuv)


def qnormalize(q):
    return q / np.sqrt((q * q).sum(axis=-1, keepdims=True))


def qbetween(v0, v1):
    """Rotation taking direction v0 onto v1: normalise([|v0||v1| + v0.v1, v0 x v1])."""
    v0, v1 = np.broadcast_arrays(v0, v1)
    c = _cross(v0, v1)
    w = np.sqrt((v0 * v0).sum(axis=-1, keepdims=True) * (v1 * v1).sum(axis=-1, keepdims=True)) + \
        (v0 * v1).sum(axis=-1, keepdims=True)
    return qnormalize(np.concatenate([w, c], axis=-1))


def qmatrix(q):
    """Rotation matrix (..., 3, 3) of a quaternion (normalised on the fly)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    s = 2.0 / (q * q).sum(axis=-1)
    m = np.empty(q.shape[:-1] + (3, 3), dtype=q.dtype)
    m[..., 0, 0] = 1 - s * (y * y + z * z)
    m[..., 0, 1] = s * (x * y - z * w)
    m[..., 0, 2] = s * (x * z + y * w)
    m[..., 1, 0] = s * (x * y + z * w)
    m[..., 1, 1] = 1 - s * (x * x + z * z)
    m[..., 1, 2] = s * (y * z - x * w)
    m[..., 2, 0] = s * (x * z - y * w)
    m[..., 2, 1] = s * (y * z + x * w)
    m[..., 2, 2] = 1 - s * (x * x + y * y)
    return m


def cont6d(q):
    """First two COLUMNS of the rotation matrix: [R00, R10, R20, R01, R11, R21]."""
    m = qmatrix(q)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


# --- Gaussian filter along time, scipy.ndimage.gaussian_filter1d semantics ---------------------------------

def gaussian_kernel(sigma, truncate=4.0):
    radius = int(truncate * float(sigma) + 0.5)
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    w = np.exp(-0.5 / (float(sigma) ** 2) * x * x)
    return w / w.sum()


def gaussian_filter_time(x, sigma, truncate=4.0):
    """Gaussian filter of x along axis 0, edge mode 'nearest' (edges clamped), in float64."""
    x = np.asarray(x, dtype=np.float64)
    if sigma <= 0 or x.shape[0] == 0:
        return x.copy()
    w = gaussian_kernel(sigma, truncate)
    r = len(w) // 2
    n = x.shape[0]
    idx = np.clip(np.arange(-r, n + r), 0, n - 1)
    padded = x[idx]
    out = np.zeros_like(x)
    for k in range(2 * r + 1):
        out += w[k] * padded[k:k + n]
    return out


def smooth(joints, sigma):
    """Gaussian smoothing of joint trajectories (T, J, 3) along time, mode 'nearest'."""
    return gaussian_filter_time(joints, sigma)


# --- Whole-clip operations -------------------------------------------------------------------------------

def mirror(joints):
    """Negate x, then swap left/right joints."""
    j = np.array(joints, dtype=np.float64, copy=True)
    j[..., 0] = -j[..., 0]
    left = j[:, MIRROR_LEFT].copy()
    j[:, MIRROR_LEFT] = j[:, MIRROR_RIGHT]
    j[:, MIRROR_RIGHT] = left
    return j


def denormalise(features, mean, std):
    return np.asarray(features, np.float64) * np.asarray(std, np.float64) + np.asarray(mean, np.float64)


def normalise(features, mean, std):
    return (np.asarray(features, np.float64) - np.asarray(mean, np.float64)) / np.asarray(std, np.float64)


# --- Decoding: features -> joints ("recover from ric") ------------------------------------------------------

def _cumsum(x, dtype, axis=0):
    # torch's CPU cumsum accumulates float32 in double and rounds each partial sum to float32.
    return np.cumsum(x.astype(np.float64), axis=axis).astype(dtype)


def decode(features, joints_num=JOINTS, dtype=np.float64):
    """(T, 12J-1) features -> (T, J, 3) joint positions, computed in `dtype`."""
    f = np.asarray(features).astype(dtype)
    if f.ndim != 2 or f.shape[1] != feature_dim(joints_num):
        raise ValueError("expected (T, %d) features, got %s" % (feature_dim(joints_num), f.shape))
    T = f.shape[0]
    # 1. theta[0] = 0, theta[t] = sum_{k<t} f[k,0]
    ang = np.zeros(T, dtype=dtype)
    ang[1:] = f[:-1, 0]
    theta = _cumsum(ang, dtype)
    # 2. q[t] = (cos theta, 0, sin theta, 0)
    q = np.zeros((T, 4), dtype=dtype)
    q[:, 0] = np.cos(theta)
    q[:, 2] = np.sin(theta)
    qi = qinv(q)
    # 3. root: step at t is (f[t-1,1], 0, f[t-1,2]) rotated by q[t]^-1; cumulative sum; y = f[t,3]
    step = np.zeros((T, 3), dtype=dtype)
    step[1:, 0] = f[:-1, 1]
    step[1:, 2] = f[:-1, 2]
    root = _cumsum(qrot(qi, step), dtype)
    root[:, 1] = f[:, 3]
    # 4. joints 1..J-1 = ric rotated by q^-1, plus root x and z
    ric = f[:, 4:4 + 3 * (joints_num - 1)].reshape(T, joints_num - 1, 3)
    pos = qrot(qi[:, None, :], ric)
    pos[..., 0] += root[:, None, 0]
    pos[..., 2] += root[:, None, 2]
    return np.concatenate([root[:, None, :], pos], axis=1)


# --- Encoding: joints -> features ("process file") ----------------------------------------------------------

def _unit(v):
    return v / np.sqrt((v * v).sum(axis=-1, keepdims=True))


def _facing(g, swapped_hips):
    """Per-frame forward = Y x normalise(across), NOT normalised (the caller smooths, then normalises)."""
    if swapped_hips:   # reference quirk: (J_lhip - J_rhip) + (J_rshoulder - J_lshoulder)
        across = (g[:, L_HIP] - g[:, R_HIP]) + (g[:, R_SHOULDER] - g[:, L_SHOULDER])
    else:
        across = (g[:, R_HIP] - g[:, L_HIP]) + (g[:, R_SHOULDER] - g[:, L_SHOULDER])
    across = _unit(across)
    return _cross(np.broadcast_to(np.array([0.0, 1.0, 0.0]), across.shape), across)


def inverse_kinematics(g, smooth_sigma=0.0, swapped_hips=True, identity_first_root=True):
    """Per-joint quaternions (T, J, 4): [:, 0] the root rotation, [:, c] the local rotation of bone c."""
    T = g.shape[0]
    fwd = _facing(g, swapped_hips)
    if smooth_sigma > 0:
        fwd = gaussian_filter_time(fwd, smooth_sigma)
    fwd = _unit(fwd)
    root = qbetween(fwd, np.array([0.0, 0.0, 1.0]))
    if identity_first_root:
        root[0] = [1.0, 0.0, 0.0, 0.0]
    quat = np.zeros((T, JOINTS, 4))
    quat[:, 0] = root
    for chain in CHAINS:
        R = root
        for p, c in zip(chain[:-1], chain[1:]):
            u = np.broadcast_to(RAW_OFFSETS[c], (T, 3))
            v = _unit(g[:, c] - g[:, p])
            local = qmul(qinv(R), qbetween(u, v))
            quat[:, c] = local
            R = qmul(R, local)
    return quat


def forward_kinematics(quat, root_pos, offsets):
    T = quat.shape[0]
    out = np.zeros((T, JOINTS, 3))
    out[:, 0] = root_pos
    for chain in CHAINS:
        R = quat[:, 0]
        for p, c in zip(chain[:-1], chain[1:]):
            R = qmul(R, quat[:, c])
            out[:, c] = qrot(R, np.broadcast_to(offsets[c], (T, 3))) + out[:, p]
    return out


def uniform_skeleton(joints):
    """Step 1: the motion rebuilt on the target skeleton, root trajectory scaled by the leg ratio."""
    j0 = joints[0]
    src_offsets = RAW_OFFSETS * np.sqrt(((j0 - j0[np.maximum(PARENTS, 0)]) ** 2).sum(axis=-1))[:, None]
    src_leg = sum(np.abs(src_offsets[k]).max() for k in LEG_JOINTS)
    tgt_leg = sum(np.abs(TARGET_OFFSETS[k]).max() for k in LEG_JOINTS)
    scale = tgt_leg / src_leg
    quat = inverse_kinematics(joints)   # no smoothing; r[0] forced to identity
    return forward_kinematics(quat, joints[:, 0] * scale, TARGET_OFFSETS)


def global_positions(joints, uniform=True):
    """Steps 1-4: uniform skeleton, floor, XZ origin, face +Z. (T, 22, 3) float64."""
    p = np.array(joints, dtype=np.float64, copy=True)
    if uniform:
        p = uniform_skeleton(p)
    p[..., 1] -= p[..., 1].min()
    p[..., 0] -= p[0, 0, 0]
    p[..., 2] -= p[0, 0, 2]
    across = (p[0, R_HIP] - p[0, L_HIP]) + (p[0, R_SHOULDER] - p[0, L_SHOULDER])
    across = _unit(across)
    fwd = _unit(_cross(np.array([0.0, 1.0, 0.0]), across))
    q0 = qbetween(fwd, np.array([0.0, 0.0, 1.0]))
    return qrot(np.broadcast_to(q0, p.shape[:-1] + (4,)), p)


def encode(joints, feet_thre=0.002, swapped_ik_hips=True, identity_first_root=True, uniform=True,
           forward_sigma=20.0):
    """(T, 22, 3) joint positions (m, Y up) -> (T-1, 263) features, float64."""
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim == 2 and joints.shape[1] == 3 * JOINTS:
        joints = joints.reshape(-1, JOINTS, 3)
    if joints.ndim != 3 or joints.shape[1:] != (JOINTS, 3):
        raise ValueError("expected (T, 22, 3) joints, got %s" % (joints.shape,))
    T = joints.shape[0]
    if T < 2:
        raise ValueError("encoding needs at least 2 frames, the clip has %d" % T)
    if not np.isfinite(joints).all():
        raise ValueError("non-finite joint positions")
    g = global_positions(joints, uniform)

    # 5. foot contacts on the global positions
    d = g[1:] - g[:-1]
    sq = (d * d).sum(axis=-1)
    feet_l = (sq[:, list(FEET_LEFT)] < feet_thre).astype(np.float64)
    feet_r = (sq[:, list(FEET_RIGHT)] < feet_thre).astype(np.float64)

    # 6. rotations by IK with the smoothed (and quirky) facing direction
    quat = inverse_kinematics(g, smooth_sigma=forward_sigma, swapped_hips=swapped_ik_hips,
                              identity_first_root=identity_first_root)
    r = quat[:, 0]

    # 7. root features
    vel = qrot(r[1:], g[1:, 0] - g[:-1, 0])
    rv = qmul(r[1:], qinv(r[:-1]))
    ang = np.arcsin(np.clip(rv[:, 2], -1.0, 1.0))
    root_data = np.stack([ang, vel[:, 0], vel[:, 2], g[:-1, 0, 1]], axis=-1)

    # 8. ric, rotations, local velocities
    rel = g.copy()
    rel[..., 0] -= g[:, None, 0, 0]
    rel[..., 2] -= g[:, None, 0, 2]
    ric = qrot(r[:, None, :], rel)[:, 1:].reshape(T, -1)
    rot = cont6d(quat[:, 1:]).reshape(T, -1)
    local_vel = qrot(r[:-1, None, :], d).reshape(T - 1, -1)

    # 9. the T-1 first rows of every block
    return np.concatenate([root_data, ric[:-1], rot[:-1], local_vel, feet_l, feet_r], axis=-1)


# --- Validation against the reference files -----------------------------------------------------------------

def reference_dir():
    d = os.environ.get("H3D_REFERENCE_DIR")
    if not d:
        d = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "shared", "reference")
    return os.path.join(d, "humanml3d")


def validate(ref=None, verbose=True):
    """Checks the peer against the reference files. Returns (ok, rows) or None without them."""
    ref = ref or reference_dir()
    if not os.path.isdir(os.path.join(ref, "new_joint_vecs")):
        return None
    rows, ok = [], True
    for name in sorted(os.listdir(os.path.join(ref, "new_joint_vecs"))):
        vec = np.load(os.path.join(ref, "new_joint_vecs", name))
        want = np.load(os.path.join(ref, "new_joints", name))
        err = float(np.abs(decode(vec) - want).max())
        err32 = float(np.abs(decode(vec, dtype=np.float32) - want).max())
        good = err < 1e-5
        ok &= good
        rows.append(("decode " + name, err, 1e-5, good, "f32-emulation %.2e" % err32))
    for name in sorted(os.listdir(os.path.join(ref, "reencoded"))):
        want = np.load(os.path.join(ref, "reencoded", name))
        if name.startswith("M") and name.endswith("_from_mirrored_joints.npy"):
            src = np.load(os.path.join(ref, "new_joints", name[1:].split("_")[0] + ".npy"))
            got = encode(mirror(src))
        else:
            got = encode(np.load(os.path.join(ref, "new_joints", name)))
        if got.shape != want.shape:
            rows.append(("encode " + name, float("inf"), 1e-4, False, "shape %s vs %s" % (got.shape, want.shape)))
            ok = False
            continue
        err = float(np.abs(got[:, :259] - want[:, :259]).max())
        differ = int((got[:, 259:].astype(np.float32) != want[:, 259:]).sum())
        good = err < 1e-4 and differ <= 0.005 * got[:, 259:].size
        ok &= good
        rows.append(("encode " + name, err, 1e-4, good, "contacts differing %d/%d" % (differ, got[:, 259:].size)))
    if verbose:
        print("%-44s %10s %8s  %s" % ("case", "max err", "limit", "note"))
        for n, e, lim, good, note in rows:
            print("%-44s %10.2e %8.0e  %s%s" % (n, e, lim, note, "" if good else "  FAIL"))
    return ok, rows


if __name__ == "__main__":
    res = validate()
    if res is None:
        print("no reference files at %s: nothing to validate" % reference_dir())
        sys.exit(77)
    sys.exit(0 if res[0] else 1)
