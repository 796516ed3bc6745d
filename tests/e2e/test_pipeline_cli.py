#!/usr/bin/env python3
# h3d-test: needs mapper
"""`h3d pipeline` end to end, checked independently of h3dkit's own code.

1. A HumanML3D root made by h3d synth, given as joints and (re-encoded) as features, with a
   damaged file and an id of all.txt without a file: exit status 1; a report page per clip (the
   failed ones with their errors) plus the corpus page; metrics.json and summary.json name both
   failures; the other clips are processed.
2. metrics.json's NPR of every clip against an independent computation: the seed's NPR evaluated
   here on `h3d fk` of the written angle files and `h3d spec` (in the spec mode the .ik.json files record) of the decoded joints,
   within 1% (in fact 1e-6).
3. The controller clips, read here (.npy, CSV, JSON, NAOqi, ROS 2 YAML): (N,26) float32 in NAOqi's
   order, at the requested rate, within the URDF's limits (parsed here) and its speed limits,
   RHipYawPitch == LHipYawPitch, first and last rows the default pose of data/nao/joint_map.json.
4. Resuming: a second run skips every finished clip and writes the same report totals;
   --restart redoes them.
Environment: H3D_BIN, H3D_TEST_TMP. Exit 0 = pass, 1 = failure (each printed).
"""

import json
import math
import os
import shutil
import sys
import xml.etree.ElementTree as ET

from h3dtest import check, finish, h3d, read_npy, require_h3d, scratch

require_h3d()
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TMP = scratch("e2e_pipeline")


# --- the robot, read here: limits and speed limits from the URDF, default pose from the joint map

urdf = ET.parse(os.path.join(ROOT, "data", "nao", "nao.urdf")).getroot()
LIMITS = {}
for j in urdf.iter("joint"):
    lim = j.find("limit")
    if lim is not None and j.get("type") == "revolute":
        LIMITS[j.get("name")] = (float(lim.get("lower")), float(lim.get("upper")), float(lim.get("velocity")))
with open(os.path.join(ROOT, "data", "nao", "joint_map.json")) as f:
    jmap = json.load(f)
DEFAULT = dict(jmap["default_pose"])
DEFAULT.update(jmap["controller_defaults"])
DEFAULT.setdefault("RHipYawPitch", DEFAULT.get("LHipYawPitch", 0.0))
NAOQI = ["HeadYaw", "HeadPitch", "LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll",
         "LWristYaw", "LHand", "LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch",
         "LAnkleRoll", "RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch",
         "RAnkleRoll", "RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw",
         "RHand"]


def check_rows(label, names, times, rows, dt):
    """The guarantees of a controller clip on its rows (lists of floats, one per joint)."""
    check(sorted(names) == sorted(NAOQI), f"{label}: NAOqi's 26 joints: {names}")
    check(len(rows) == len(times) and len(rows) > 2, f"{label}: {len(rows)} rows, {len(times)} times")
    check(all(abs(times[k] - k * dt) < 1e-6 for k in range(len(times))), f"{label}: rows every {dt} s")
    col = {n: i for i, n in enumerate(names)}
    worst_lim = worst_speed = worst_hip = worst_ends = 0.0
    for k, r in enumerate(rows):
        for n, i in col.items():
            if n in LIMITS:
                lo, hi, _ = LIMITS[n]
                worst_lim = max(worst_lim, lo - r[i], r[i] - hi)
        worst_hip = max(worst_hip, abs(r[col["RHipYawPitch"]] - r[col["LHipYawPitch"]]))
        if k > 0:
            for n, i in col.items():
                if n in LIMITS:
                    worst_speed = max(worst_speed, abs(r[i] - rows[k - 1][i]) / dt / LIMITS[n][2])
    for r in (rows[0], rows[-1]):
        for n, i in col.items():
            worst_ends = max(worst_ends, abs(r[i] - DEFAULT[n]))
    check(worst_lim <= 1e-6, f"{label}: within the URDF limits (worst excess {worst_lim})")
    check(worst_speed <= 1 + 1e-4, f"{label}: within the URDF speed limits (worst {worst_speed:.4f} x)")
    check(worst_hip == 0, f"{label}: RHipYawPitch == LHipYawPitch (worst {worst_hip})")
    check(worst_ends <= 1e-6, f"{label}: starts and ends at the default pose (worst {worst_ends})")


# --- 1. the corpus ------------------------------------------------------------------------------

S = os.path.join(TMP, "synth")
r = h3d("synth", "-o", S)
check(r.returncode == 0, f"h3d synth: {r.stderr}")
names = sorted(f[:-4] for f in os.listdir(os.path.join(S, "new_joints")))
# The features of three clips, the joints of the others: the pipeline takes each clip's features
# where they are.
r = h3d("convert", os.path.join(S, "new_joints"), "--to", "features", "-o", os.path.join(TMP, "feat"), "-q")
check(r.returncode == 0, f"h3d convert --to features: {r.stderr}")
os.makedirs(os.path.join(S, "new_joint_vecs"))
for n in names[:3]:
    shutil.move(os.path.join(TMP, "feat", n + ".npy"), os.path.join(S, "new_joint_vecs", n + ".npy"))
    os.remove(os.path.join(S, "new_joints", n + ".npy"))
with open(os.path.join(S, "new_joints", "h3d_damaged.npy"), "wb") as f:
    f.write(b"\x93NUMPY\x01\x00\x10\x00{'descr': '<f4'")
with open(os.path.join(S, "all.txt"), "a") as f:
    f.write("h3d_missing\n")
GOOD = names
BAD = ("h3d_damaged", "h3d_missing")

O = os.path.join(TMP, "out")
r = h3d("pipeline", S, "-o", O, "--format", "npy,csv,json,naoqi,ros2", "-q")
print(r.stderr.strip())
check(r.returncode == 1, f"exit status 1 with bad clips, got {r.returncode}")
check(os.path.join(O, "report", "index.html") in r.stdout, f"prints the report's path: {r.stdout!r}")
with open(os.path.join(O, "report", "metrics.json")) as f:
    metrics = json.load(f)
clips = {c["name"]: c for c in metrics["clips"]}
check(sorted(clips) == sorted(GOOD + list(BAD)), f"every clip in metrics.json: {sorted(clips)}")
check(metrics["corpus"]["ok"] == len(GOOD) and metrics["corpus"]["failed"] == 2, f"totals {metrics['corpus']}")
check("h3d_damaged.npy" in clips.get("h3d_damaged", {}).get("error", ""), f"damaged: {clips.get('h3d_damaged')}")
check("missing" in clips.get("h3d_missing", {}).get("error", ""), f"missing: {clips.get('h3d_missing')}")
with open(os.path.join(O, "summary.json")) as f:
    summ = json.load(f)
check(summ["ok"] == len(GOOD) and summ["failed"] == 2, f"summary {summ['ok']} ok, {summ['failed']} failed")
errs = " ".join(x.get("error", "") for x in summ["results"])
check(all(b in errs for b in BAD), "the summary names both failures")
with open(os.path.join(O, "report", "index.html")) as f:
    index = f.read()
for name, c in clips.items():
    page = os.path.join(O, "report", c.get("page", "-"))
    check(os.path.isfile(page), f"{name}: its page {page}")
    check(f'href="{c.get("page")}"' in index, f"{name}: linked from the corpus page")
for b in BAD:
    check(clips[b]["error"][-25:] in index, f"{b}: its error on the corpus page")
leftover = [p for d, _, fs in os.walk(O) for p in fs if ".tmp" in p or p.startswith(".")]
check(not leftover, f"no temporary files left: {leftover}")
for b in BAD:
    check(not os.path.exists(os.path.join(O, "nao_angles", b + ".npy")), f"{b}: no angle file")
    check(not os.path.exists(os.path.join(O, "clips", b + ".npy")), f"{b}: no controller clip")

# --- 2. NPR against an independent computation -----------------------------------------------

F, P = os.path.join(TMP, "fk"), os.path.join(TMP, "spec")
r = h3d("fk", os.path.join(O, "nao_angles"), "-o", F, "--float64", "-q")
check(r.returncode == 0, f"h3d fk: {r.stderr}")
# The spec mode the angles were mapped against, as the clips' .ik.json record it.
modes = {json.load(open(os.path.join(O, "nao_angles", n + ".npy.ik.json")))["spec_mode"] for n in GOOD}
check(len(modes) == 1, f"one spec mode for every clip: {modes}")
r = h3d("spec", os.path.join(O, "new_joints"), "-o", P, "--float64", "-q", "--mode", sorted(modes)[0])
check(r.returncode == 0, f"h3d spec: {r.stderr}")
SCALE = [219.6, 219.6, 248.09, 248.09]  # pipeline.md section 3: the seed's per-limb scales
worst_rel = 0.0
JOINTS = [j["name"] if isinstance(j, dict) else j for j in jmap["joints"]]
for name in GOOD:
    shape, _, q = read_npy(os.path.join(O, "nao_angles", name + ".npy"))
    check(shape == (clips[name]["frames"], len(JOINTS)), f"{name}: angle file shape {shape}")
    excess = max(max(LIMITS[JOINTS[i % len(JOINTS)]][0] - v, v - LIMITS[JOINTS[i % len(JOINTS)]][1])
                 for i, v in enumerate(q))
    check(excess <= 0, f"{name}: angles within the URDF limits (worst excess {excess})")
    check(clips[name]["limit_violation_frames"] == 0, f"{name}: the report finds no limit violation")
for name in GOOD:
    _, _, pred = read_npy(os.path.join(F, name + ".npy.f64.npy"))
    spec_file = [os.path.join(d, name + ".npy.f64.npy") for d in (P, os.path.join(P, "limb_spec"))]
    spec_file = [p for p in spec_file if os.path.isfile(p)]
    if not check(spec_file, f"{name}: h3d spec output"):
        continue
    _, _, target = read_npy(spec_file[0])
    T = len(pred) // 28
    check(T == clips[name]["frames"] and len(target) == len(pred), f"{name}: {T} frames")
    total = 0.0
    for t in range(T):
        lt = lq = 0.0
        for k in range(4):
            p = pred[t * 28 + 7 * k:t * 28 + 7 * k + 7]
            q = target[t * 28 + 7 * k:t * 28 + 7 * k + 7]
            lt += SCALE[k] / 6 * sum((p[i] - q[i]) ** 2 for i in range(3))
            nq = math.sqrt(sum(x * x for x in q[3:]))
            w = abs(sum(p[3 + i] * q[3 + i] / nq for i in range(4)))
            lq += 2 * math.degrees(math.acos(min(w, 1 - 1e-6))) / 4
        total += (lt + lq) / T
    got = clips[name]["npr"]["total"]
    worst_rel = max(worst_rel, abs(got - total) / total)
    check(abs(got - total) <= 0.01 * total, f"{name}: NPR {got} vs independent {total}")
print(f"NPR of metrics.json vs the independent computation: worst relative difference {worst_rel:.2e}")

# --- 3. the controller clips ---------------------------------------------------------------------

for name in GOOD:
    base = os.path.join(O, "clips", name)
    shape, descr, data = read_npy(base + ".npy")
    with open(base + ".npy.json") as f:
        side = json.load(f)
    check(descr == "<f4" and len(shape) == 2 and shape[1] == 26, f"{name}: (N,26) float32, got {shape} {descr}")
    check(abs(side["rate_ms"] - 12) < 1e-12 and side["names"] and len(side["names"]) == 26, f"{name}: sidecar")
    rows = [list(data[k * 26:(k + 1) * 26]) for k in range(shape[0])]
    check_rows(name + ".npy", side["names"], [k * 0.012 for k in range(shape[0])], rows, 0.012)
    with open(base + ".csv") as f:
        lines = f.read().splitlines()
    head = lines[0].split(",")
    check(head[0] == "time_s" and head[1:] == side["names"], f"{name}.csv: header {head[:3]}")
    crow = [[float(x) for x in ln.split(",")] for ln in lines[1:]]
    check(len(crow) == shape[0], f"{name}.csv: {len(crow)} rows")
    check(all(abs(crow[k][j + 1] - rows[k][j]) < 1e-6 for k in range(len(crow)) for j in range(26)),
          f"{name}.csv: the .npy's angles")
    with open(base + ".json") as f:
        js = json.load(f)
    check(js["names"] == side["names"] and len(js["times"]) == shape[0], f"{name}.json: names, times")
    with open(base + ".naoqi.json") as f:
        nq = json.load(f)
    check(len(nq["names"]) == 26 and len(nq["angleLists"]) == 26 and len(nq["timeLists"]) == 26,
          f"{name}.naoqi.json: 26 lists")
    t0 = nq["timeLists"][0]
    check(t0[0] > 0 and all(b > a for a, b in zip(t0, t0[1:])), f"{name}.naoqi.json: increasing times > 0")
    with open(base + ".yaml") as f:
        y = f.read()
    check("joint_names:" in y and y.count("positions:") == shape[0], f"{name}.yaml: {shape[0]} points")

# A rate of 10 ms, one clip.
O10 = os.path.join(TMP, "out10")
one = os.path.join(S, "new_joints", names[-1] + ".npy")
r = h3d("pipeline", one, "-o", O10, "--rate-ms", "10", "--method", "nlopt", "-q", "--no-figures")
check(r.returncode == 0, f"pipeline --rate-ms 10 --method nlopt: {r.returncode} {r.stderr}")
shape, _, data = read_npy(os.path.join(O10, "clips", names[-1] + ".npy"))
with open(os.path.join(O10, "clips", names[-1] + ".npy.json")) as f:
    side = json.load(f)
check(abs(side["rate_ms"] - 10) < 1e-12, f"10 ms: sidecar rate {side['rate_ms']}")
check_rows("10 ms", side["names"], [k * 0.01 for k in range(shape[0])],
           [list(data[k * 26:(k + 1) * 26]) for k in range(shape[0])], 0.01)

# Per-frame series: the clip's metrics.json holds them only with --per-frame.
def clip_metrics(out, name):
    with open(os.path.join(out, "report", "clips", name, "metrics.json")) as f:
        return json.load(f)
check("per_frame" not in clip_metrics(O10, names[-1]), "pipeline: no per-frame series by default")
OPF = os.path.join(TMP, "out_per_frame")
r = h3d("pipeline", one, "-o", OPF, "--per-frame", "-q", "--no-figures")
check(r.returncode == 0, f"pipeline --per-frame: {r.returncode} {r.stderr}")
pf = clip_metrics(OPF, names[-1]).get("per_frame", {})
T1 = read_npy(one)[0][0]
check(len(pf.get("npr_total", [])) == T1 and len(pf.get("angles", [])) == T1,
      f"pipeline --per-frame: the series of the {T1} frames ({len(pf.get('npr_total', []))})")

# --- 4. resuming --------------------------------------------------------------------------------

r = h3d("pipeline", S, "-o", O, "--format", "npy,csv,json,naoqi,ros2", "--summary", os.path.join(TMP, "again.json"), "-q")
check(r.returncode == 1, f"rerun: exit status 1 (the bad clips still fail), got {r.returncode}")
with open(os.path.join(TMP, "again.json")) as f:
    again = json.load(f)
check(again["skipped"] == len(GOOD) and again["failed"] == 2, f"rerun: {again['skipped']} skipped, {again['failed']} failed")
with open(os.path.join(O, "report", "metrics.json")) as f:
    m2 = json.load(f)
check(abs(m2["corpus"]["npr"]["total"] - metrics["corpus"]["npr"]["total"]) < 1e-9 and m2["corpus"]["ok"] == len(GOOD),
      f"rerun: the same totals ({m2['corpus']['npr']['total']} vs {metrics['corpus']['npr']['total']})")
r = h3d("pipeline", S, "-o", O, "--restart", "--summary", os.path.join(TMP, "restart.json"), "-q")
with open(os.path.join(TMP, "restart.json")) as f:
    rs = json.load(f)
check(rs["ok"] == len(GOOD) and rs["skipped"] == 0, f"--restart redoes every clip: {rs['ok']} ok")

finish("pipeline e2e")
