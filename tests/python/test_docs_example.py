"""docs/python.md's example, run as it is written (the first ```python block) on the bundled
motions made a corpus with features, so that the page cannot drift from the module: it must run,
print one line per clip in the documented form, and end with the totals line."""

import os
import re
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "e2e"))
from h3dtest import check, finish, h3d, require_h3d, scratch  # noqa: E402

import h3dkit  # noqa: E402

require_h3d()
if not h3dkit.has_mapper:
    print("skipped: the example maps to NAO, and this build has no mapper (the sanitizer build)")
    sys.exit(77)
tmp = scratch("python_docs_example")
page = open(os.path.join(HERE, "..", "..", "docs", "python.md")).read()
code = re.search(r"```python\n(.*?)```", page, re.S).group(1)
script = os.path.join(tmp, "example.py")
with open(script, "w") as f:
    f.write(code)
synth = os.path.join(tmp, "synth")
check(h3d("synth", "-o", synth).returncode == 0, "h3d synth")
check(h3d("convert", synth, "--to", "features", "-q", "-o", synth).returncode == 0,
      "h3d convert synth --to features -o synth")
r = subprocess.run([sys.executable, script, synth], capture_output=True, text=True)
print(r.stdout[-3000:], r.stderr[-3000:])
check(r.returncode == 0, "the example runs")
lines = r.stdout.strip().splitlines()
clips = len(os.listdir(os.path.join(synth, "new_joint_vecs")))
per_clip = [l for l in lines if re.match(r"^\S+: \d+ frames, NPR \d+\.\d{3}, self-collision frames \d+: ", l)]
check(len(per_clip) == clips, f"one line per clip ({len(per_clip)} of {clips})")
check(bool(lines) and re.match(rf"^{clips} clips, \d+ frames in \d+\.\d\d s; mean NPR \d+\.\d{{3}}$", lines[-1]),
      "the totals line")
check(all(" self-collision frames 0:" in l for l in per_clip), "no clip of the bundled motions in self-collision")
finish("docs example")
