#!/usr/bin/env python3
# h3d-test: needs mapper
"""docs/scale-out.md's loop, run here: a corpus split into N = 3 shards with `--shard K/N` for
`h3d convert`, `h3d map --method net` and `h3d pipeline`, the summaries merged by `h3d
merge-summaries`, the pipeline's corpus page by a last run without --shard. The outputs must equal
one machine's: every file byte for byte, and the merged summaries the same clips with the same
status, frames, errors and warnings (only `seconds` differs). The corpus: the bundled motions as
features, plus a damaged and a missing clip.
Exit 0 = pass, 1 = failure (each printed).
"""

import json
import os
import shutil
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from h3dtest import check, finish, h3d, require_h3d, scratch  # noqa: E402

require_h3d()
TMP = scratch("e2e_scaleout")
N = 3

# --- the corpus ------------------------------------------------------------------------------------
r = h3d("synth", "-o", os.path.join(TMP, "motions"))
check(r.returncode == 0, f"h3d synth: {r.stderr}")
C = os.path.join(TMP, "corpus")
r = h3d("convert", "--to", "features", os.path.join(TMP, "motions"), "-o", C, "-q")
check(r.returncode == 0, f"h3d convert --to features: {r.stderr}")
feats = os.path.join(C, "new_joint_vecs")
names = sorted(f[:-4] for f in os.listdir(feats) if f.endswith(".npy"))
with open(os.path.join(feats, names[0] + ".npy"), "rb") as f:
    good = f.read()
with open(os.path.join(feats, "h3d_damaged.npy"), "wb") as f:
    f.write(good[:200])  # a truncated file
with open(os.path.join(C, "all.txt"), "w") as f:
    f.write("\n".join(names + ["h3d_damaged", "h3d_missing"]) + "\n")


def run(*args):
    r = h3d(*args)
    check(r.returncode in (0, 1), f"h3d {' '.join(args)}: exit {r.returncode}: {r.stderr[-400:]}")
    return r


# --- one machine -----------------------------------------------------------------------------------
ONE = os.path.join(TMP, "one")
run("convert", "--to", "joints", C, "-o", os.path.join(ONE, "conv"), "--summary", os.path.join(ONE, "conv.json"), "-q")
run("map", "--method", "net", C, "-o", os.path.join(ONE, "map"), "--summary", os.path.join(ONE, "map.json"), "-q")
run("pipeline", C, "-o", os.path.join(ONE, "pipe"), "-q")

# --- the cluster, as a loop over K (docs/scale-out.md) ------------------------------------------------
CL = os.path.join(TMP, "cluster")
for k in range(N):
    s = f"{k}/{N}"
    run("convert", "--to", "joints", C, "-o", os.path.join(CL, "conv"), "--shard", s,
        "--summary", os.path.join(CL, f"conv-{k}.json"), "-q")
    run("map", "--method", "net", C, "-o", os.path.join(CL, "map"), "--shard", s,
        "--summary", os.path.join(CL, f"map-{k}.json"), "-q")
    r = run("pipeline", C, "-o", os.path.join(CL, "pipe"), "--shard", s, "-q")
    check(not os.path.exists(os.path.join(CL, "pipe", "report", "index.html")),
          f"shard {s}: no corpus page before the last run")
    check(os.path.isfile(os.path.join(CL, "pipe", "summaries", f"shard-{k}-{N}.json")),
          f"shard {s}: its summary in OUT/summaries/")
for cmd, parts in (("conv", [os.path.join(CL, f"conv-{k}.json") for k in range(N)]),
                   ("map", [os.path.join(CL, f"map-{k}.json") for k in range(N)]),
                   ("pipe", [os.path.join(CL, "pipe", "summaries", f"shard-{k}-{N}.json") for k in range(N)])):
    r = h3d("merge-summaries", *parts, "-o", os.path.join(CL, cmd + ".json"))
    # Exit 1: the merged summary holds the damaged clip's failure, as one machine's does.
    check(r.returncode == 1 and os.path.isfile(os.path.join(CL, cmd + ".json")),
          f"merge-summaries {cmd}: exit {r.returncode} {r.stderr}")
run("pipeline", C, "-o", os.path.join(CL, "pipe"), "-q")


# --- the same outputs ----------------------------------------------------------------------------------
def tree(root, skip=()):
    out = {}
    for d, _, files in os.walk(root):
        for f in files:
            rel = os.path.relpath(os.path.join(d, f), root)
            if rel.split(os.sep)[0] in skip or rel in skip:
                continue
            with open(os.path.join(d, f), "rb") as fh:
                out[rel] = fh.read()
    return out


for sub, skip in (("conv", ()), ("map", ()), ("pipe", ("summaries", "summary.json", "shards.json"))):
    a = tree(os.path.join(ONE, sub), skip)
    b = tree(os.path.join(CL, sub), skip)
    check(sorted(a) == sorted(b), f"{sub}: the same files (only one machine: {sorted(set(a) - set(b))[:5]}, "
          f"only the cluster: {sorted(set(b) - set(a))[:5]})")
    diff = [p for p in a if p in b and a[p] != b[p]]
    check(not diff, f"{sub}: every file byte for byte (differ: {diff[:5]})")
    print(f"{sub}: {len(a)} files compared, {len(diff)} differ")
check(os.path.isfile(os.path.join(CL, "pipe", "report", "index.html")), "the last run wrote the corpus page")


def results(path, root):
    """The summary and its results by input, output paths relative to the output folder."""
    with open(path) as f:
        s = json.load(f)
    rs = []
    for r in s["results"]:
        r = dict(r)
        if r.get("output"):
            r["output"] = os.path.relpath(r["output"], root)
        rs.append(r)
    return s, sorted(rs, key=lambda r: r["input"])


for sub, one, merged in (("conv", os.path.join(ONE, "conv.json"), os.path.join(CL, "conv.json")),
                         ("map", os.path.join(ONE, "map.json"), os.path.join(CL, "map.json")),
                         ("pipe", os.path.join(ONE, "pipe", "summary.json"), os.path.join(CL, "pipe.json"))):
    s1, r1 = results(one, os.path.join(ONE, sub))
    s2, r2 = results(merged, os.path.join(CL, sub))
    label = os.path.basename(merged)
    check(s1["command"] == s2["command"], f"{label}: the same command")
    check(r1 == r2, f"{label}: the same results (first difference: "
          f"{next(((x, y) for x, y in zip(r1, r2) if x != y), None)})")
    statuses = sorted(r["status"] for r in r1)
    print(f"{label}: {len(r1)} clips, statuses {statuses}")
    check("failed" in statuses, f"{label}: the damaged clip failed in both")
_, pipe = results(os.path.join(ONE, "pipe", "summary.json"), os.path.join(ONE, "pipe"))
check(any("h3d_missing" in r["input"] and r["status"] == "failed" for r in pipe),
      "the missing clip is a failure of the pipeline")
finish("scale-out")
