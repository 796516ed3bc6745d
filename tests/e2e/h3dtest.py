"""What the e2e scripts share: the h3d program, a scratch folder, checks that collect failures, a
plain .npy reader (float32/float64, little-endian, C order; no numpy needed)."""

import os
import re
import shutil
import struct
import subprocess
import sys

H3D = os.environ.get("H3D_BIN", "")
failures = []


def require_h3d():
    if not os.access(H3D, os.X_OK):
        print(f"h3d program not found: H3D_BIN={H3D!r}")
        sys.exit(1)


def scratch(name):
    """A fresh folder below $H3D_TEST_TMP for one script."""
    tmp = os.path.join(os.environ.get("H3D_TEST_TMP", "/tmp/h3d-tests"), name)
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    return tmp


def check(cond, what):
    if not cond:
        failures.append(what)
        print("FAIL:", what)
    return cond


def h3d(*args):
    return subprocess.run([H3D, *args], capture_output=True, text=True, errors="replace")


def read_npy(path):
    """(shape, descr, flat data) of a float32/float64 little-endian C-order .npy."""
    with open(path, "rb") as f:
        raw = f.read()
    assert raw[:6] == b"\x93NUMPY", path
    n = 2 if raw[6] == 1 else 4
    hlen = struct.unpack("<H" if n == 2 else "<I", raw[8:8 + n])[0]
    header = raw[8 + n:8 + n + hlen].decode("latin1")
    descr = re.search(r"'descr':\s*'([^']+)'", header).group(1)
    shape = tuple(int(x) for x in re.search(r"'shape':\s*\(([^)]*)\)", header).group(1).split(",") if x.strip())
    code = {"<f4": "f", "<f8": "d"}[descr]
    count = 1
    for s in shape:
        count *= s
    data = struct.unpack(f"<{count}{code}", raw[8 + n + hlen:8 + n + hlen + count * struct.calcsize(code)])
    return shape, descr, data


def finish(label):
    if failures:
        print(f"{len(failures)} failure(s)")
        sys.exit(1)
    print(f"{label}: all checks passed")
