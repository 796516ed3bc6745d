#!/usr/bin/env python3
# h3d-test: needs mapper
"""Text to motion end to end (issue 13), checked with numpy on the files h3d writes.

1. The bundled generator on captions that paraphrase its training captions
   (scripts/check_generator.py): a raised right arm raises the right wrist above the right
   shoulder and not the left, a squat lowers the pelvis, a walk moves the root forward, different
   captions differ, the same seed gives the same bytes, bone lengths are constant.
2. A CI-sized training run on five of the bundled motions: each caption's generated motion is
   closer to its own clip than to the other four.
3. `h3d pipeline --text "..."`: NAO's right arm rises in the angle file, the caption is in the
   report, the controller clip is there.
4. Usage and damaged models: exit 2 with the file named, nothing written.
Environment: H3D_BIN, H3D_TEST_TMP, H3D_SOURCE_DIR. Exit 0 = pass, 1 = failure, 77 = skipped.
"""

import os
import shutil
import subprocess
import sys

try:
    import numpy as np
except ImportError:
    print("skipped: Debian's python3-numpy is not installed")
    sys.exit(77)

from h3dtest import H3D, check, finish, h3d, require_h3d, scratch

require_h3d()
SRC = os.environ.get("H3D_SOURCE_DIR") or os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TMP = scratch("generate")
BUNDLED = os.path.join(SRC, "data", "diffusion", "generator.npz")

# 1. The bundled generator.
check(os.path.exists(BUNDLED), f"the bundled generator {BUNDLED} exists")
r = subprocess.run([sys.executable, os.path.join(SRC, "scripts", "check_generator.py"), BUNDLED],
                   capture_output=True, text=True, env={**os.environ, "H3D_BIN": H3D})
print(r.stdout, end="")
check(r.returncode == 0, "every paraphrase check of the bundled generator passes:\n" + r.stdout + r.stderr)

# 2. Training on five motions: each caption's motion is closest to its own clip.
motions = ["h3d_squat", "h3d_raise_right_arm", "h3d_walk_forward", "h3d_kick_right", "h3d_bow"]
root = os.path.join(TMP, "five")
check(h3d("synth", "-o", root).returncode == 0, "h3d synth")
with open(os.path.join(root, "all.txt"), "w") as f:
    f.write("\n".join(motions) + "\n")
model = os.path.join(TMP, "five.npz")
r = h3d("train-gen", root, "-o", model, "--channels", "32", "--blocks", "3", "--heads", "2",
        "--iterations", "3000", "--distill-iterations", "200", "--validation", "0", "--no-mirror",
        "--lr", "1e-3", "--every", "100", "-q")
check(r.returncode == 0, f"train-gen on five motions: {r.stderr}")
if r.returncode == 0:
    clips = {m: np.load(os.path.join(root, "new_joints", m + ".npy")) for m in motions}
    for m in motions:
        caption = open(os.path.join(root, "texts", m + ".txt")).readline().split("#")[0]
        out = os.path.join(TMP, "five_" + m)
        T = len(clips[m]) - 1
        r = h3d("generate", "--model", model, "--text", caption, "--frames", str(T), "-o", out, "-q")
        if not check(r.returncode == 0, f"generate '{caption}': {r.stderr}"):
            continue
        g = np.load(os.path.join(out, "new_joints", "gen000_00.npy"))

        def dist(c):
            n = min(len(c), len(g))
            a = g[:n] - g[:n, :1] * [1, 0, 1]  # root-relative in x, z: the pose and the height
            b = c[:n] - c[:n, :1] * [1, 0, 1]
            return float(np.linalg.norm(a - b, axis=2).mean())

        d = {o: dist(c) for o, c in clips.items()}
        best = min(d, key=d.get)
        print(f"'{caption}' -> closest {best} ({d[best]:.3f} m; own {d[m]:.3f} m)")
        check(best == m, f"'{caption}': its motion is closest to {m}, not {best} ({d})")

# 3. The whole seed in one command, on the issue's own example caption.
out = os.path.join(TMP, "pipe")
r = h3d("pipeline", "--text", "a person raises the right arm", "--text", "a person squats down",
        "-o", out, "-q", "--no-figures")
check(r.returncode == 0, f"pipeline --text: {r.returncode} {r.stderr}")
angles = os.path.join(out, "nao_angles", "gen000_00.npy")
if check(os.path.exists(angles), "pipeline --text wrote NAO angles for the first caption"):
    q = np.load(angles)
    rsp, lsp = q[:, 5], q[:, 0]  # RShoulderPitch, LShoulderPitch (the joint map's order)
    print(f"'a person raises the right arm' -> NAO RShoulderPitch {rsp.max():.2f} -> {rsp.min():.2f} rad, "
          f"LShoulderPitch min {lsp.min():.2f}")
    check(rsp.min() < rsp.max() - 0.8, "NAO's right arm rises (RShoulderPitch falls by > 0.8 rad)")
    check(lsp.min() > rsp.min() + 0.5, "NAO's left arm stays lower than the right")
report = os.path.join(out, "report", "index.html")
if check(os.path.exists(report), "pipeline --text wrote the corpus report"):
    html = open(report, encoding="utf-8").read()
    check("a person raises the right arm" in html and "caption" in html, "the captions are in the report")
clips_dir = os.path.join(out, "clips")
check(os.path.isdir(clips_dir) and any(f.startswith("gen000_00") for f in os.listdir(clips_dir)),
      "a controller clip was exported")

# 4. Usage and damaged models.
bad = os.path.join(TMP, "bad.npz")
with open(bad, "wb") as f:
    f.write(b"PK\x03\x04garbage")
for args, what in [(["--model", bad], "a damaged model"), (["--model", os.path.join(TMP, "none.npz")], "a missing model"),
                   (["--frames", "0"], "--frames 0"), (["--frames", "1000"], "--frames beyond the model's")]:
    o = os.path.join(TMP, "bad_out")
    shutil.rmtree(o, ignore_errors=True)
    r = h3d("generate", "--text", "a person walks", "-o", o, *args)
    check(r.returncode == 2, f"generate with {what}: exit 2 (got {r.returncode})")
    check(not os.path.exists(os.path.join(o, "all.txt")), f"generate with {what}: nothing written")
    if "model" in args[0]:
        check(args[1] in r.stderr, f"generate with {what}: the message names the file: {r.stderr}")
r = h3d("generate", "--info")
check(r.returncode == 0 and "consistency" in r.stdout, f"generate --info: {r.stdout}")
finish("test_generate")
