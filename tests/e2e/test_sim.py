#!/usr/bin/env python3
# h3d-test: needs mapper
"""h3d sim as a user runs it: the MJCF (NAO's mass, actuators, coupling, sensors, keyframe), a
CI-sized PPO run that learns (the mean episode return of its last 20 iterations at least 1.4x that
of its first 5: from the seed's initial noise, std 1, the policy learns to stand still), its
outputs (train.csv with every reward term, train.png, policy.npz, policy.onnx passing ONNX's
checker and running in OpenCV's dnn), resume equal to an uninterrupted run, and open-loop playback
(a clip holding the default pose never falls, one leaning far out of balance always does, a damaged
clip is reported and the others still played).
Exit 0 = pass, 1 = failure (each printed).
"""

import json
import os
import sys
import xml.etree.ElementTree as ET

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from h3dtest import check, finish, h3d, require_h3d, scratch  # noqa: E402

require_h3d()
TMP = scratch("e2e_sim")
DATA = os.environ.get("H3D_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "data"))

# --- the model ---------------------------------------------------------------------------------------
xml_path = os.path.join(TMP, "nao.xml")
r = h3d("sim", "model", "-o", xml_path)
check(r.returncode == 0, f"h3d sim model: {r.stderr}")
root = ET.parse(xml_path).getroot()
mass = sum(float(e.get("mass")) for e in root.iter("inertial"))
check(abs(mass - 5.3054) / 5.3054 < 0.03, f"MJCF mass {mass:.4f} kg, NAO's is 5.3054")
acts = list(root.find("actuator"))
check(len(acts) >= 21 and all(a.tag == "position" for a in acts[:21]),
      f"21 position actuators first, got {[a.tag for a in acts[:3]]}... ({len(acts)})")
check(any(k.get("name") == "crouch" for k in root.iter("key")), "a keyframe named crouch")
check(any(e.tag == "joint" for e in root.find("equality")), "the hip coupling as an equality")
check(len(list(root.find("contact"))) >= 8, "the contact exclusions")
check(sum(1 for _ in root.iter("touch")) >= 5, "touch sensors on wrists/forearms, torso, thighs")
with open(os.path.join(TMP, "a_file"), "w") as f:
    f.write("x")
r = h3d("sim", "model", "-o", os.path.join(TMP, "a_file", "nao.xml"))
check(r.returncode == 2 and "a_file" in r.stderr, f"an unwritable output is an error: {r.stderr}")

# --- clips -----------------------------------------------------------------------------------------------
jm = json.load(open(os.path.join(DATA, "nao", "joint_map.json")))
names = jm["joints"]
dp = jm["default_pose"]
q0 = np.array([dp[n] for n in names] if isinstance(dp, dict) else dp, dtype=np.float32)
clips = os.path.join(TMP, "clips")
os.makedirs(clips)
np.save(os.path.join(clips, "hold_default.npy"), np.tile(q0, (60, 1)))
lean = q0.copy()
for j, v in (("LHipPitch", -1.5), ("RHipPitch", -1.5), ("LAnklePitch", 0.9), ("RAnklePitch", 0.9)):
    lean[names.index(j)] = v
np.save(os.path.join(clips, "lean.npy"), np.tile(lean, (60, 1)))
with open(os.path.join(clips, "hold_default.npy"), "rb") as f:
    good = f.read()
with open(os.path.join(clips, "damaged.npy"), "wb") as f:
    f.write(good[:150])

# --- a CI-sized run that learns ---------------------------------------------------------------------
run = os.path.join(TMP, "run")
r = h3d("sim", "train", "--clips", os.path.join(clips, "hold_default.npy"), "-o", run, "--envs", "32",
        "--iterations", "50", "-j1", "--episode-s", "3", "--fixed-lr", "--lr", "1e-3", "--entropy", "0",
        "-q")
check(r.returncode == 0, f"h3d sim train: {r.stderr}")
rows = [line.rstrip("\n").split(",") for line in open(os.path.join(run, "train.csv"))]
head, rows = rows[0], rows[1:]
for term in ("dof_torque", "ankle_torque", "dof_acc", "action_rate", "action", "torso_flat",
             "feet_flat", "undesired_contacts", "dof_target", "termination"):
    check(term in head, f"train.csv has a column {term}")
check(len(rows) == 50, f"50 rows in train.csv, got {len(rows)}")
ret = [float(x[head.index("mean_return")]) for x in rows]
first = np.nanmean(ret[1:6])
last = np.nanmean(ret[-20:])
print(f"mean episode return: iterations 2-6 {first:.3f}, last 20 {last:.3f}")
check(last > 1.4 * first and last > first + 0.5,
      f"training raises the return clearly: first {first:.3f}, last {last:.3f}")
with open(os.path.join(run, "train.png"), "rb") as f:
    check(f.read(8) == b"\x89PNG\r\n\x1a\n", "train.png is a PNG")
summary = json.load(open(os.path.join(run, "train.json")))
check(summary["iterations"] == 50 and summary["ranks"] == 1, f"train.json: {summary}")

onnx_path = os.path.join(run, "policy.onnx")
try:
    import onnx  # python3-onnx
    onnx.checker.check_model(onnx.load(onnx_path))
    m = onnx.load(onnx_path)
    check([i.name for i in m.graph.input] == ["obs"] and [o.name for o in m.graph.output] == ["actions"],
          "policy.onnx: input obs, output actions")
except ImportError:
    print("python3-onnx absent: the checker runs in the C++ tests only")
try:
    import cv2  # python3-opencv
    net = cv2.dnn.readNetFromONNX(onnx_path)
    net.setInput(np.zeros((1, 66), dtype=np.float32), "obs")
    out = net.forward("actions")
    check(out.shape == (1, 21) and np.all(np.isfinite(out)), f"OpenCV runs policy.onnx: {out.shape}")
except ImportError:
    print("python3-opencv absent: OpenCV's dnn runs in the C++ tests only")

# --- resume: the checkpoint restores the policy exactly, the run goes on from its iteration ----------
small = ["--clips", os.path.join(clips, "hold_default.npy"), "--envs", "8", "--steps", "8", "-j2", "-q",
         "--checkpoint-every", "2"]
a, b = os.path.join(TMP, "a"), os.path.join(TMP, "b")
r1 = h3d("sim", "train", *small, "-o", a, "--iterations", "4")
p4 = np.load(os.path.join(a, "policy.npz"))
p4 = {k: p4[k] for k in p4.files if k != "h3d_metadata"}
r2 = h3d("sim", "train", *small, "-o", b, "--iterations", "4", "--resume", os.path.join(a, "checkpoint_000004.npz"))
pb = np.load(os.path.join(b, "policy.npz"))
check(r1.returncode == 0 and r2.returncode == 0, f"the resume runs: {r1.stderr} {r2.stderr}")
check(all(np.array_equal(p4[k], pb[k]) for k in p4), "a checkpoint restores the policy bit for bit")
r = h3d("sim", "train", *small, "-o", a, "--iterations", "2")
check(r.returncode == 2 and "--resume" in r.stderr, f"a new run into a run folder is refused: {r.stderr}")
check(np.array_equal(np.load(os.path.join(a, "policy.npz"))["log_std"], p4["log_std"]),
      "the refused run changed nothing")
r3 = h3d("sim", "train", *small, "-o", a, "--iterations", "6", "--resume", a)
check(r3.returncode == 0, f"resume from the run folder: {r3.stderr}")
ja = json.load(open(os.path.join(a, "train.json")))
check(ja["iterations"] == 6 and ja["resumed_from_iteration"] == 4, f"resumed run: {ja}")
check(len(open(os.path.join(a, "train.csv")).readlines()) == 7, "the resumed train.csv has 6 rows")
p6 = np.load(os.path.join(a, "policy.npz"))
check(any(not np.array_equal(p4[k], p6[k]) for k in p4), "the resumed run trained on")
r = h3d("sim", "train", *small, "-o", os.path.join(TMP, "c"), "--iterations", "6", "--resume",
        os.path.join(a, "policy.npz"))
check(r.returncode == 2 and "checkpoint" in r.stderr, f"resuming from a policy file is refused: {r.stderr}")
r = h3d("sim", "train", *small, "-o", os.path.join(TMP, "d"), "--iterations", "8", "--resume", a,
        "--action-base", "target")
check(r.returncode == 2 and "action-base" in r.stderr, f"resuming with another action base is refused: {r.stderr}")

# --- open-loop playback ----------------------------------------------------------------------------------
ev = os.path.join(TMP, "eval")
r = h3d("sim", "eval", "--policy", "none", "--clips", clips, "-o", ev, "--episodes", "4", "-q")
check(r.returncode == 1, f"eval with a damaged clip exits 1: {r.returncode} {r.stderr}")
check("damaged.npy" in r.stderr, f"the damaged clip is named: {r.stderr}")
e = json.load(open(os.path.join(ev, "eval.json")))
by = {c["name"]: c for c in e["clips"]}
check(set(by) == {"hold_default", "lean"}, f"the two good clips evaluated: {sorted(by)}")
check(by["hold_default"]["falls"] == 0, f"holding the default pose never falls: {by['hold_default']}")
check(by["lean"]["falls"] == by["lean"]["episodes"] == 4, f"the leaning clip always falls: {by['lean']}")
check(by["hold_default"]["joint_error_rad"] < 0.02, f"joint error holding still: {by['hold_default']}")
for k in ("name", "episodes", "falls", "joint_error_rad", "undesired_contacts", "undesired_contacts_per_s",
          "feet_flat"):
    check(k in by["lean"], f"eval.json clip entries have {k}")
check(len(e["failures"]) == 1, f"one failure listed: {e['failures']}")
check(os.path.exists(os.path.join(ev, "eval.html")), "eval.html")
r = h3d("sim", "eval", "--policy", run, "--clips", os.path.join(clips, "hold_default.npy"), "-o",
        os.path.join(TMP, "eval2"), "-q", "--animation")
check(r.returncode == 0, f"eval with the trained run: {r.stderr}")
strip = os.path.join(TMP, "eval2", "figures", "hold_default_robot.png")
check(os.path.exists(strip) and open(strip, "rb").read(8) == b"\x89PNG\r\n\x1a\n",
      "--animation draws the simulated robot")
gif = os.path.join(TMP, "eval2", "figures", "hold_default.gif")
check(os.path.exists(gif) and open(gif, "rb").read(6) == b"GIF89a", "--animation writes an animated GIF")
# policy.onnx run by OpenCV's dnn plays as the C++ policy does: the bundled policy (its action base,
# balanced, read from the ONNX metadata) on a clip it holds. (A policy that falls, as the CI-sized
# run's may, diverges after the fall: float-level differences decide when.)
en, eo = os.path.join(TMP, "eval_npz"), os.path.join(TMP, "eval_onnx")
hold = os.path.join(clips, "hold_default.npy")
r1 = h3d("sim", "eval", "--policy", os.path.join(DATA, "sim", "policy.npz"), "--clips", hold, "-o", en, "-q",
         "--episodes", "2")
r2 = h3d("sim", "eval", "--policy", os.path.join(DATA, "sim", "policy.onnx"), "--clips", hold, "-o", eo, "-q",
         "--episodes", "2")
check(r1.returncode == r2.returncode == 0, f"eval with policy.npz and policy.onnx: {r1.stderr} {r2.stderr}")
r3 = h3d("sim", "eval", "--policy", onnx_path, "--clips", clips, "-o", os.path.join(TMP, "eval_run_onnx"), "-q")
check(r3.returncode == 1, f"eval with the run's policy.onnx (a damaged clip: exit 1): {r3.stderr}")
cn = {c["name"]: c for c in json.load(open(os.path.join(en, "eval.json")))["clips"]}
co = {c["name"]: c for c in json.load(open(os.path.join(eo, "eval.json")))["clips"]}
check(cn.keys() == co.keys(), "the same clips")
check(all(c["falls"] == 0 for c in cn.values()), f"the bundled policy holds the default pose: {cn}")
for k in cn:
    check(cn[k]["falls"] == co[k]["falls"] and abs(cn[k]["joint_error_rad"] - co[k]["joint_error_rad"]) < 1e-5,
          f"{k}: policy.onnx in OpenCV plays as the C++ policy: {cn[k]} vs {co[k]}")
pol = dict(np.load(os.path.join(run, "policy.npz")))
pol["actor.network.0.weight"] = np.full(pol["actor.network.0.weight"].shape, np.nan)
np.savez(os.path.join(TMP, "nan_policy.npz"), **pol)
r = h3d("sim", "eval", "--policy", os.path.join(TMP, "nan_policy.npz"), "-o", os.path.join(TMP, "eval4"), "-q")
check(r.returncode == 2 and "non-finite" in r.stderr, f"a policy with NaN weights is refused: {r.stderr}")
with open(os.path.join(TMP, "garbage.npz"), "wb") as f:
    f.write(b"PK\x03\x04 not really a zip")
r = h3d("sim", "train", *small, "-o", os.path.join(TMP, "e"), "--iterations", "2", "--resume",
        os.path.join(TMP, "garbage.npz"))
check(r.returncode == 2 and "garbage.npz" in r.stderr and not os.path.exists(os.path.join(TMP, "e")),
      f"a damaged checkpoint is refused, nothing written: {r.stderr}")
r = h3d("sim", "eval", "--policy", os.path.join(TMP, "nothing"), "-o", os.path.join(TMP, "eval3"), "-q")
check(r.returncode == 2 and "nothing" in r.stderr, f"a missing policy is an error: {r.stderr}")

# --- h3d pipeline --sim: the playback figures as columns of the mapping report ---------------------
r = h3d("synth", "-o", os.path.join(TMP, "motions"))
check(r.returncode == 0, f"h3d synth: {r.stderr}")
po = os.path.join(TMP, "pipeline")
r = h3d("pipeline", os.path.join(TMP, "motions", "new_joints"), "-o", po, "--sim", "--no-figures", "-q")
check(r.returncode == 0, f"h3d pipeline --sim: {r.stderr}")
ps = json.load(open(os.path.join(po, "sim", "eval.json")))
n_motions = len([f for f in os.listdir(os.path.join(TMP, "motions", "new_joints")) if f.endswith(".npy")])
check(len(ps["clips"]) == n_motions, f"every bundled motion played: {len(ps['clips'])} of {n_motions}")
page = open(os.path.join(po, "report", "index.html")).read()
check("sim falls" in page and "sim/eval.html" in page, "the report has the sim columns and links the playback page")
for c in ps["clips"]:
    check(f"{c['falls']}/{c['episodes']}" in page, f"the report shows {c['name']}'s falls")

# --- the bundled policy on the bundled clips, randomisation on (issue 12's acceptance) --------------
bp = os.path.join(TMP, "eval_bundled")
r = h3d("sim", "eval", "-o", bp, "--episodes", "3", "-q")
check(r.returncode == 0, f"h3d sim eval of the bundled policy on the bundled clips: {r.stderr}")
if r.returncode == 0:
    s = json.load(open(os.path.join(bp, "eval.json")))["summary"]
    print(f"bundled policy, bundled clips: {s['episodes'] - s['falls']}/{s['episodes']} without a fall, "
          f"joint error {s['mean_joint_error_rad']:.4f} rad")
    check(s["no_fall_fraction"] >= 0.9, f"at least 90% of the episodes without a fall: {s}")
    check(s["mean_joint_error_rad"] < 0.1, f"mean joint error below 0.1 rad: {s}")

# --- controller clips of h3d export play at their own rate -----------------------------------------
ex = os.path.join(TMP, "exported")
r = h3d("export", os.path.join(po, "nao_angles"), "-o", ex, "-q")
check(r.returncode == 0, f"h3d export: {r.stderr}")
r = h3d("sim", "eval", "--policy", "none", "--clips", ex, "-o", os.path.join(TMP, "eval_exported"), "-q",
        "--randomize", "off")
check(r.returncode == 0, f"eval of controller clips: {r.stderr}")
ee = json.load(open(os.path.join(TMP, "eval_exported", "eval.json")))
for c in ee["clips"]:
    rows = np.load(os.path.join(ex, c["name"] + ".npy")).shape[0]
    check(c["frames"] == rows and abs(c["fps"] - 1000 / 12) < 1e-9,
          f"{c['name']}: {c['frames']} rows at {c['fps']} fps (the clip: {rows} rows, 12 ms)")

# --- bench ------------------------------------------------------------------------------------------------
r = h3d("sim", "bench", "--envs", "8", "-j1", "--seconds", "0.3", "--json", "-", "-q")
check(r.returncode == 0, f"h3d sim bench: {r.stderr}")
if r.returncode == 0:
    j = json.loads(r.stdout)
    for k in ("env_steps_per_s", "physics_steps_per_env_step", "bare_mj_step_per_s"):
        check(k in j and j[k] > 0, f"bench JSON has {k}")
    check(j["physics_steps_per_env_step"] == 3, f"3 physics steps per env step: {j}")

finish("e2e sim")
