"""numpy writes .npz archives (np.savez and np.savez_compressed, several dtypes and shapes); h3d's reader
(through tests/support/npy_tool.cpp --npz) reads every entry and writes them back as an archive; numpy
checks names, shapes and values. Exit 77 (skip) without numpy or the tool."""
import os
import subprocess
import sys
import tempfile

try:
    import numpy as np
except ImportError:
    print("numpy missing: skipped")
    sys.exit(77)

tool = os.path.join(os.environ.get("H3D_TOOLS_DIR", ""), "h3d_npy_tool")
if not os.path.exists(tool):
    print("h3d_npy_tool missing: skipped")
    sys.exit(77)

rng = np.random.default_rng(11)
arrays = {
    "network.0.weight": rng.standard_normal((128, 28)).astype(np.float32),
    "network.0.bias": rng.standard_normal(128).astype(">f8"),
    "network.1.num_batches_tracked": np.array(12345, dtype=np.int64),
    "fortran": np.asfortranarray(rng.standard_normal((3, 4, 5))),
    "small_ints": np.arange(-5, 5, dtype=np.int16),
    "empty": np.zeros((0, 7), dtype=np.float32),
}
failures = 0
with tempfile.TemporaryDirectory(dir=os.environ.get("H3D_TEST_TMP")) as d:
    for kind, save in (("stored", np.savez), ("deflated", np.savez_compressed)):
        src, dst = os.path.join(d, kind + ".npz"), os.path.join(d, kind + "_back.npz")
        save(src, **arrays)
        r = subprocess.run([tool, "--npz", src, dst], capture_output=True, text=True)
        if r.returncode != 0:
            print("FAIL %s: h3d could not read numpy's archive: %s" % (kind, r.stderr.strip()))
            failures += 1
            continue
        back = np.load(dst)
        if sorted(back.files) != sorted(arrays):
            print("FAIL %s: names %s" % (kind, sorted(back.files)))
            failures += 1
        for k, v in arrays.items():
            got = back[k]
            if got.shape != v.shape or not np.array_equal(got, v.astype(got.dtype)):
                print("FAIL %s: entry %s differs" % (kind, k))
                failures += 1
    # A damaged archive is a clean error naming the file.
    bad = os.path.join(d, "bad.npz")
    data = open(os.path.join(d, "stored.npz"), "rb").read()
    open(bad, "wb").write(data[: len(data) // 2])
    r = subprocess.run([tool, "--npz", bad, os.path.join(d, "x.npz")], capture_output=True, text=True)
    if r.returncode != 1 or "bad.npz" not in r.stderr:
        print("FAIL truncated archive: rc %d, %s" % (r.returncode, r.stderr.strip()))
        failures += 1
print("npz interop: %d failures" % failures)
sys.exit(1 if failures else 0)
