#!/usr/bin/env python3
"""What a generator does on captions that paraphrase the bundled motions' captions (none of these
sentences is a training caption): the right arm raised above the right shoulder and not the left,
the pelvis lowered by a squat, the root moved forward by a walk, different captions giving
different motions, the same seed the same bytes, bone lengths constant over time.

  H3D_BIN=build/release/cli/h3d /usr/bin/python3 scripts/check_generator.py [GEN.npz] [--json F]

Prints one line per check; exit status 1 when one fails. tests/e2e/test_generate.py runs it on the
bundled generator."""

import json
import os
import subprocess
import sys
import tempfile

import numpy as np

H3D = os.environ.get("H3D_BIN", "build/release/cli/h3d")
PELVIS, L_SHOULDER, R_SHOULDER, L_WRIST, R_WRIST = 0, 16, 17, 20, 21
BONES = [(1, 0), (2, 0), (3, 0), (4, 1), (5, 2), (6, 3), (7, 4), (8, 5), (9, 6), (10, 7), (11, 8),
         (12, 9), (13, 9), (14, 9), (15, 12), (16, 13), (17, 14), (18, 16), (19, 17), (20, 18),
         (21, 19)]

# (kind, caption, asserted). None of these is a training caption. The asserted ones say what the
# motion is in other words; the others also borrow words of other motions ("up high", "above the
# head" belong to raising both arms and reaching up): they are reported, not asserted, and show
# where a bag-of-words text encoder stops.
CASES = [
    ("right_arm", "a person raises the right arm", True),
    ("right_arm", "a person raises his right arm", True),
    ("right_arm", "a person lifts the right arm", True),
    ("right_arm", "the man raises the right hand", True),
    ("right_arm", "someone lifts their right arm up high", False),
    ("right_arm", "the person puts the right hand up above the head", False),
    ("squat", "a person squats", True),
    ("squat", "someone bends the knees and squats down", True),
    ("squat", "a man crouches into a squat and stands back up", True),
    ("walk", "a man walks forward", True),
    ("walk", "the person walks straight ahead", True),
    ("walk", "someone takes several steps forward", True),
]
SEEDS = (1, 2, 3)


def generate(model, texts, out, seed=1, frames=120, fix=True):
    args = [H3D, "generate", "-o", out, "--frames", str(frames), "--seed", str(seed), "-q"]
    if model:
        args += ["--model", model]
    if not fix:
        args.append("--no-fix-bones")
    for t in texts:
        args += ["--text", t]
    r = subprocess.run(args, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"h3d generate failed ({r.returncode}): {r.stderr}")
    ids = open(os.path.join(out, "all.txt")).read().split()
    return [np.load(os.path.join(out, "new_joints", i + ".npy")) for i in ids], ids


def bone_spread(j):
    """Largest standard deviation over time of a bone's length, m."""
    return max(float(np.linalg.norm(j[:, a] - j[:, b], axis=1).std()) for a, b in BONES)


def main():
    model = next((a for a in sys.argv[1:] if a.endswith(".npz")), "")
    out_json = sys.argv[sys.argv.index("--json") + 1] if "--json" in sys.argv else ""
    rows, ok = [], True

    def report(name, passed, value):
        nonlocal ok
        ok &= bool(passed)
        rows.append({"check": name, "passed": bool(passed), "value": value})
        print(f"{'ok  ' if passed else 'FAIL'} {name}: {value}")

    tally = {}  # kind -> [good, samples] over the asserted captions
    with tempfile.TemporaryDirectory() as tmp:
        # Each caption with three seeds; it passes when at least two of its samples do. What is
        # asserted: at least 75% of the asserted captions' samples pass, and at least half of
        # each kind's.
        for n, (kind, text, asserted) in enumerate(CASES):
            good, values = 0, []
            for seed in SEEDS:
                (j,), _ = generate(model, [text], os.path.join(tmp, f"c{n}_{seed}"), seed=seed)
                if kind == "right_arm":
                    r = float((j[:, R_WRIST, 1] - j[:, R_SHOULDER, 1]).max())
                    l = float((j[:, L_WRIST, 1] - j[:, L_SHOULDER, 1]).max())
                    good += r > 0.05 and l < 0
                    values.append(f"R{r:+.2f}/L{l:+.2f}")
                elif kind == "squat":
                    drop = float(j[:8, PELVIS, 1].mean() - j[:, PELVIS, 1].min())
                    good += drop > 0.15
                    values.append(f"{drop:.2f}")
                else:
                    # Forward = the facing direction at the start (+Z for decoded clips).
                    d = float(j[-1, PELVIS, 2] - j[0, PELVIS, 2])
                    good += d > 0.5
                    values.append(f"{d:+.2f}")
            what = {"right_arm": "right wrist above the right shoulder, left not (max wrist - shoulder, m)",
                    "squat": "the pelvis goes down by > 0.15 m (drop, m)",
                    "walk": "the root moves forward by > 0.5 m (m)"}[kind]
            name = f"'{text}': {what}" + ("" if asserted else " [reported, not counted]")
            passed = good >= 2
            if asserted:
                t = tally.setdefault(kind, [0, 0])
                t[0] += good
                t[1] += len(SEEDS)
            rows.append({"check": name, "passed": passed, "value": f"{good}/3 seeds: " + ", ".join(values)})
            print(f"{'ok  ' if passed else 'miss'} {name}: {good}/3 seeds: " + ", ".join(values))
        good = sum(t[0] for t in tally.values())
        total = sum(t[1] for t in tally.values())
        report("samples of the counted paraphrases that do what they say", good >= 0.75 * total,
               f"{good}/{total} ({100.0 * good / total:.0f}%; at least 75%)")
        for kind, (g, n) in tally.items():
            report(f"{kind}: samples that do what the caption says", g >= 0.5 * n,
                   f"{g}/{n} (at least half)")
        # Different captions, different motions; the same seed, the same bytes.
        a, _ = generate(model, ["a person raises the right arm"], os.path.join(tmp, "a"))
        b, _ = generate(model, ["a person squats down"], os.path.join(tmp, "b"))
        a2, _ = generate(model, ["a person raises the right arm"], os.path.join(tmp, "a2"))
        diff = float(np.abs(a[0] - b[0]).mean())
        report("different captions give different motions", diff > 0.05,
               f"mean joint distance {diff:.3f} m")
        same = open(os.path.join(tmp, "a", "new_joints", "gen000_00.npy"), "rb").read() == \
            open(os.path.join(tmp, "a2", "new_joints", "gen000_00.npy"), "rb").read()
        report("the same seed gives the same bytes", same, "identical" if same else "different")
        raw, _ = generate(model, ["a person walks forward"], os.path.join(tmp, "raw"), fix=False)
        fixed, _ = generate(model, ["a person walks forward"], os.path.join(tmp, "fixed"))
        report("bone lengths constant over time (bones fixed, the default)", bone_spread(fixed[0]) < 1e-4,
               f"largest bone-length std {bone_spread(fixed[0]) * 1000:.4f} mm "
               f"(as generated: {bone_spread(raw[0]) * 1000:.1f} mm)")
        # Reported, not asserted: the first training caption of each bundled motion, generated at
        # the motion's length, against every motion's clip (root-relative poses, symmetric
        # nearest-frame distance): does it come out closest to its own?
        subprocess.run([H3D, "synth", "-o", os.path.join(tmp, "synth")], capture_output=True, check=True)
        synth = os.path.join(tmp, "synth")
        ids = open(os.path.join(synth, "all.txt")).read().split()
        clips = {i: np.load(os.path.join(synth, "new_joints", i + ".npy")) for i in ids}

        def poses(j):
            return (j - j[:, :1]).reshape(len(j), -1)

        def chamfer(a, b):
            d = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
            return d.min(1).mean() + d.min(0).mean()

        own = 0
        for i in ids:
            caption = open(os.path.join(synth, "texts", i + ".txt")).readline().split("#")[0].strip()
            (g,), _ = generate(model, [caption], os.path.join(tmp, "own_" + i), frames=len(clips[i]) - 1)
            best = min(ids, key=lambda o: chamfer(poses(g), poses(clips[o])))
            own += best == i
        rows.append({"check": "training captions whose motion is closest to its own clip [reported]",
                     "passed": True, "value": f"{own}/{len(ids)}"})
        print(f"info training captions whose motion is closest to its own clip: {own}/{len(ids)}")
    if out_json:
        with open(out_json, "w") as f:
            json.dump({"model": model or "bundled", "checks": rows}, f, indent=2)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
