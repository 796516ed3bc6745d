#!/usr/bin/env python3
"""Writes data/nao/nao.urdf, h3dkit's own NAO H25 V5 model, from the facts of docs/nao.md.

Joints, axes, origins, limits, velocity limits, efforts, masses and the collision primitives are nao.md's.
nao.md gives no centres of mass or inertias: each link's are those of a solid of the link's mass filling
its collision primitives (or, for links without one, the small solid named below), about its centre of
mass, as URDF wants. Run: python3 scripts/nao_urdf.py > data/nao/nao.urdf  (standard library only).
"""
import math
import sys

MM = 1e-3
S = 1.0 / math.sqrt(2.0)
# The sole frame below the ankle. nao.md's table gives FootHeight 45.19 mm (and the seed's leg length
# 248.09 = 100 + 102.9 + 45.19 mm stays the normalisation constant), but the V5 URDF that nao.md names as
# its source, and which the mapping is measured against, puts l_sole/r_sole 45.11 mm below the ankle:
# the URDF is the geometry to trust (nao.md says so of the hand frame), so the model follows it.
FOOT = 0.04511

# ---- solids: (kind, params, centre) in mm; inertia of a solid of mass m about its own centre ----------

def sphere(r, c=(0, 0, 0)):
    return ("sphere", (r,), c, (0, 0, 0))

def cylinder(r, length, c=(0, 0, 0), axis="z"):
    return ("cylinder", (r, length, axis), c, {"x": (0, math.pi / 2, 0), "y": (math.pi / 2, 0, 0), "z": (0, 0, 0)}[axis])

def box(sx, sy, sz, c=(0, 0, 0)):
    return ("box", (sx, sy, sz), c, (0, 0, 0))

def volume(s):
    kind, p = s[0], s[1]
    if kind == "sphere":
        return 4.0 / 3.0 * math.pi * p[0] ** 3
    if kind == "cylinder":
        return math.pi * p[0] ** 2 * p[1]
    return p[0] * p[1] * p[2]

def own_inertia(s, m):
    """Diagonal inertia (kg m^2) about the solid's centre, in the link's axes."""
    kind, p = s[0], s[1]
    if kind == "sphere":
        i = 0.4 * m * (p[0] * MM) ** 2
        return [i, i, i]
    if kind == "cylinder":
        r, h, axis = p[0] * MM, p[1] * MM, p[2]
        a = 0.5 * m * r * r
        b = m * (3 * r * r + h * h) / 12.0
        return {"x": [a, b, b], "y": [b, a, b], "z": [b, b, a]}[axis]
    x, y, z = (v * MM for v in p)
    return [m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12]

def inertial(mass, solids):
    """Mass split over the solids by volume; centre of mass and inertia about it (parallel axes)."""
    vols = [volume(s) for s in solids]
    total = sum(vols)
    ms = [mass * v / total for v in vols]
    com = [sum(m * s[2][k] * MM for m, s in zip(ms, solids)) / mass for k in range(3)]
    I = [[0.0] * 3 for _ in range(3)]
    for m, s in zip(ms, solids):
        d = [s[2][k] * MM - com[k] for k in range(3)]
        own = own_inertia(s, m)
        for a in range(3):
            for b in range(3):
                I[a][b] += (own[a] if a == b else 0.0) + m * ((d[0] ** 2 + d[1] ** 2 + d[2] ** 2) * (a == b) - d[a] * d[b])
    return com, I

# ---- the model ------------------------------------------------------------------------------------------

# Collision primitives of nao.md (Aldebaran's V6 URDF, mm). The head cylinder is centred 53 mm above the
# HeadPitch axis (nao.md writes "x +53"; the head's centre of mass lies there, on z).
COLLISION = {
    "Head": [cylinder(53, 141, (0, 0, 53))],
    "torso": [sphere(64.2, (1.9, 0, 56)), sphere(60, (-10, 0, 0)), sphere(45.3, (0.6, 0, -15)), sphere(40, (-30, 0, -60))],
    "LPelvis": [sphere(35)], "RPelvis": [sphere(35)],
    "LThigh": [cylinder(45, 132.7, (0, 0, -50)), sphere(50, (0, 0, 0))],
    "RThigh": [cylinder(45, 132.7, (0, 0, -50)), sphere(50, (0, 0, 0))],
    "LTibia": [cylinder(47, 140.4, (0, 0, -50))], "RTibia": [cylinder(47, 140.4, (0, 0, -50))],
    "LAnklePitch": [sphere(50)], "RAnklePitch": [sphere(50)],
    "l_ankle": [box(160, 90, 35, (20, 0, -FOOT / MM + 17.5))], "r_ankle": [box(160, 90, 35, (20, 0, -FOOT / MM + 17.5))],
    "LForeArm": [cylinder(36, 174.3, (87.15, 0, 0), "x"), sphere(40, (116, 0, 0))],
    "RForeArm": [cylinder(36, 174.3, (87.15, 0, 0), "x"), sphere(40, (116, 0, 0))],
}
# Solids for the inertia of links nao.md gives no primitive for (B-Human's boxes where it names one).
MASS_SOLIDS = {
    "Neck": [cylinder(15, 60, (0, 0, -30))],
    "LShoulder": [sphere(30)], "RShoulder": [sphere(30)],
    "LBicep": [box(140, 50, 50, (50, 0, 0))], "RBicep": [box(140, 50, 50, (50, 0, 0))],
    "LElbow": [sphere(25)], "RElbow": [sphere(25)],
    "LForeArm": [box(55, 47, 47, (27.5, 0, 0))], "RForeArm": [box(55, 47, 47, (27.5, 0, 0))],
    "l_wrist": [box(80, 50, 50, (40, 0, 0))], "r_wrist": [box(80, 50, 50, (40, 0, 0))],
    "LHip": [sphere(55)], "RHip": [sphere(55)],
    "l_ankle": [box(160, 90, 35, (20, 0, -FOOT / MM + 17.5))], "r_ankle": [box(160, 90, 35, (20, 0, -FOOT / MM + 17.5))],
}
MASS = {
    "torso": 1.04956, "Neck": 0.07842, "Head": 0.60533,
    "LPelvis": 0.06981, "LHip": 0.14053, "LThigh": 0.38968, "LTibia": 0.30142, "LAnklePitch": 0.13416, "l_ankle": 0.17184,
    "LShoulder": 0.09304, "LBicep": 0.15777, "LElbow": 0.06483, "LForeArm": 0.07761, "l_wrist": 0.18533,
}
for k in list(MASS):
    for a, b in (("L", "R"), ("l_", "r_")):
        if k.startswith(a):
            MASS[b + k[len(a):]] = MASS[k]

# name, type, parent, child, xyz (m), axis, lower, upper, velocity, effort
L = [
    ("HeadYaw", "revolute", "torso", "Neck", (0, 0, 0.1265), (0, 0, 1), -2.08567, 2.08567, 8.26797, 1.547),
    ("HeadPitch", "revolute", "Neck", "Head", (0, 0, 0), (0, 1, 0), -0.671952, 0.514872, 7.19407, 1.532),
    ("LShoulderPitch", "revolute", "torso", "LShoulder", (0, 0.098, 0.100), (0, 1, 0), -2.08567, 2.08567, 8.26797, 1.329),
    ("LShoulderRoll", "revolute", "LShoulder", "LBicep", (0, 0, 0), (0, 0, 1), -0.314159, 1.32645, 7.19407, 1.7835),
    ("LElbowYaw", "revolute", "LBicep", "LElbow", (0.105, 0.015, 0), (1, 0, 0), -2.08567, 2.08567, 8.26797, 1.547),
    ("LElbowRoll", "revolute", "LElbow", "LForeArm", (0, 0, 0), (0, 0, 1), -1.54462, -0.0349066, 7.19407, 1.532),
    ("LWristYaw", "revolute", "LForeArm", "l_wrist", (0.05595, 0, 0), (1, 0, 0), -1.82387, 1.82387, 24.6229, 0.4075),
    ("l_gripper_fixedjoint", "fixed", "l_wrist", "l_gripper", (0.05775, 0, -0.01231), None, 0, 0, 0, 0),
    ("RShoulderPitch", "revolute", "torso", "RShoulder", (0, -0.098, 0.100), (0, 1, 0), -2.08567, 2.08567, 8.26797, 1.329),
    ("RShoulderRoll", "revolute", "RShoulder", "RBicep", (0, 0, 0), (0, 0, 1), -1.32645, 0.314159, 7.19407, 1.783),
    ("RElbowYaw", "revolute", "RBicep", "RElbow", (0.105, -0.015, 0), (1, 0, 0), -2.08567, 2.08567, 8.26797, 1.547),
    ("RElbowRoll", "revolute", "RElbow", "RForeArm", (0, 0, 0), (0, 0, 1), 0.0349066, 1.54462, 7.19407, 1.532),
    ("RWristYaw", "revolute", "RForeArm", "r_wrist", (0.05595, 0, 0), (1, 0, 0), -1.82387, 1.82387, 24.6229, 0.4075),
    ("r_gripper_fixedjoint", "fixed", "r_wrist", "r_gripper", (0.05775, 0, -0.01213), None, 0, 0, 0, 0),
    ("LHipYawPitch", "revolute", "torso", "LPelvis", (0, 0.050, -0.085), (0, S, -S), -1.14529, 0.740718, 4.16174, 3.348),
    ("LHipRoll", "revolute", "LPelvis", "LHip", (0, 0, 0), (1, 0, 0), -0.379435, 0.79046, 4.16174, 3.348),
    ("LHipPitch", "revolute", "LHip", "LThigh", (0, 0, 0), (0, 1, 0), -1.53589, 0.48398, 6.40239, 3.023),
    ("LKneePitch", "revolute", "LThigh", "LTibia", (0, 0, -0.100), (0, 1, 0), -0.0923279, 2.11255, 6.40239, 3.023),
    ("LAnklePitch", "revolute", "LTibia", "LAnklePitch", (0, 0, -0.1029), (0, 1, 0), -1.18944, 0.922581, 6.40239, 3.023),
    ("LAnkleRoll", "revolute", "LAnklePitch", "l_ankle", (0, 0, 0), (1, 0, 0), -0.397761, 0.768992, 4.16174, 3.348),
    ("l_sole_fixedjoint", "fixed", "l_ankle", "l_sole", (0, 0, -FOOT), None, 0, 0, 0, 0),
    ("RHipYawPitch", "revolute", "torso", "RPelvis", (0, -0.050, -0.085), (0, S, S), -1.14529, 0.740718, 4.16174, 3.348),
    ("RHipRoll", "revolute", "RPelvis", "RHip", (0, 0, 0), (1, 0, 0), -0.79046, 0.379435, 4.16174, 3.348),
    ("RHipPitch", "revolute", "RHip", "RThigh", (0, 0, 0), (0, 1, 0), -1.53589, 0.48398, 6.40239, 3.0226),
    ("RKneePitch", "revolute", "RThigh", "RTibia", (0, 0, -0.100), (0, 1, 0), -0.0923279, 2.11255, 6.40239, 3.0226),
    ("RAnklePitch", "revolute", "RTibia", "RAnklePitch", (0, 0, -0.1029), (0, 1, 0), -1.1863, 0.932006, 6.40239, 3.0226),
    ("RAnkleRoll", "revolute", "RAnklePitch", "r_ankle", (0, 0, 0), (1, 0, 0), -0.768992, 0.397761, 4.16174, 3.348),
    ("r_sole_fixedjoint", "fixed", "r_ankle", "r_sole", (0, 0, -FOOT), None, 0, 0, 0, 0),
]
MIMIC = {"RHipYawPitch": "LHipYawPitch"}


def f(v):
    return "%.9g" % v


def geometry(s):
    kind, p = s[0], s[1]
    if kind == "sphere":
        return '<sphere radius="%s"/>' % f(p[0] * MM)
    if kind == "cylinder":
        return '<cylinder radius="%s" length="%s"/>' % (f(p[0] * MM), f(p[1] * MM))
    return '<box size="%s %s %s"/>' % tuple(f(v * MM) for v in p)


def link(name):
    out = ['  <link name="%s">' % name]
    if name in MASS:
        com, I = inertial(MASS[name], MASS_SOLIDS.get(name) or COLLISION[name])
        out += ['    <inertial>',
                '      <origin xyz="%s %s %s" rpy="0 0 0"/>' % tuple(f(v) for v in com),
                '      <mass value="%s"/>' % f(MASS[name]),
                '      <inertia ixx="%s" ixy="%s" ixz="%s" iyy="%s" iyz="%s" izz="%s"/>'
                % tuple(f(v) for v in (I[0][0], I[0][1], I[0][2], I[1][1], I[1][2], I[2][2])),
                '    </inertial>']
    for s in COLLISION.get(name, []):
        out += ['    <collision>',
                '      <origin xyz="%s %s %s" rpy="%s %s %s"/>' % tuple(f(v) for v in [c * MM for c in s[2]] + list(s[3])),
                '      <geometry>%s</geometry>' % geometry(s),
                '    </collision>']
    out.append('  </link>')
    return out


def main():
    lines = ['<?xml version="1.0"?>',
             '<!-- h3dkit\'s NAO H25 V5 model, written by scripts/nao_urdf.py from docs/nao.md. Inertial values',
             '     are those of solids filling each link\'s collision primitives (see the script). -->',
             '<robot name="nao_h25_v5_h3dkit">']
    lines += link("torso")
    for name, kind, parent, child, xyz, axis, lo, hi, vel, eff in L:
        lines += link(child)
        lines.append('  <joint name="%s" type="%s">' % (name, kind))
        lines.append('    <parent link="%s"/>' % parent)
        lines.append('    <child link="%s"/>' % child)
        lines.append('    <origin xyz="%s %s %s" rpy="0 0 0"/>' % tuple(f(v) for v in xyz))
        if axis:
            lines.append('    <axis xyz="%s %s %s"/>' % tuple(f(v) for v in axis))
            lines.append('    <limit lower="%s" upper="%s" velocity="%s" effort="%s"/>' % (f(lo), f(hi), f(vel), f(eff)))
        if name in MIMIC:
            lines.append('    <mimic joint="%s" multiplier="1" offset="0"/>' % MIMIC[name])
        lines.append('  </joint>')
    lines.append('</robot>')
    sys.stdout.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
