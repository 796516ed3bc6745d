#!/usr/bin/env python3
"""numpy as a peer of h3d's .npy reader and writer.

numpy writes arrays of every dtype h3d reads (float16/32/64, signed and unsigned integers of 1..8
bytes, bool; both byte orders; C and Fortran order; ranks 0..4 and zero-size dimensions) with
np.save and with np.lib.format.write_array at versions 2.0 and 3.0. h3d_npy_tool reads each file
and writes it back as float64 (and as int64 for integers and bool); numpy checks the values are
exactly equal. numpy also loads files h3d writes (float32, float64, int64, int32, uint8) and reads
their header with read_array_header_1_0.
Exit 0 = pass, 77 = skip (no numpy), 1 = failure (each one printed).
"""

import os
import shutil
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

try:
    import numpy as np
except ImportError:
    print("numpy is not installed: interop test skipped")
    sys.exit(77)

TOOLS = os.environ.get("H3D_TOOLS_DIR", "")
TOOL = os.path.join(TOOLS, "h3d_npy_tool")
if not os.access(TOOL, os.X_OK):
    print(f"h3d_npy_tool not found in H3D_TOOLS_DIR={TOOLS!r}")
    sys.exit(1)

TMP = os.path.join(os.environ.get("H3D_TEST_TMP", "/tmp/h3d-tests"), "interop_numpy")
shutil.rmtree(TMP, ignore_errors=True)
os.makedirs(TMP)

failures = []
checked = 0
lock = threading.Lock()


def fail(what):
    with lock:
        failures.append(what)
        print("FAIL:", what)


def count():
    global checked
    with lock:
        checked += 1


def tool(*args):
    return subprocess.run([TOOL, *args], capture_output=True, text=True)


FLOATS = ["<f2", ">f2", "<f4", ">f4", "<f8", ">f8"]
INTS = ["|i1", "|u1"] + [o + k + str(n) for k in "iu" for n in (2, 4, 8) for o in "<>"]
DTYPES = FLOATS + INTS + ["|b1"]
SHAPES = [(), (5,), (0,), (3, 4), (4, 0), (2, 3, 4), (2, 1, 3, 2), (3, 0, 2, 1)]

rng = np.random.default_rng(20240501)


def values(dtype, shape):
    dt = np.dtype(dtype)
    n = int(np.prod(shape, dtype=np.int64))
    if dt.kind == "f":
        info = np.finfo(dt)
        special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, info.max, -info.max, info.tiny,
                            info.tiny / 4, -info.tiny / 8, 1.0, -1.5], dtype=dt)
        v = (rng.standard_normal(n) * 100).astype(dt)
        v[: min(n, len(special))] = special[: min(n, len(special))]
    elif dt.kind in "iu":
        info = np.iinfo(dt)
        hi = min(int(info.max), 2**63 - 1)  # uint64 beyond int64 is tested on its own below
        v = rng.integers(int(info.min), hi, size=n, endpoint=True, dtype=np.int64 if dt.kind == "i"
                         else np.uint64).astype(dt)
        special = np.array([info.min, hi, 0, 1], dtype=dt)
        v[: min(n, 4)] = special[: min(n, 4)]
    else:
        v = rng.integers(0, 2, size=n).astype(bool)
    return v.reshape(shape)


def exactly_equal(got, want):
    """Same shape and values; NaN matches NaN, and zeros must agree in sign."""
    if got.shape != want.shape:
        return f"shape {got.shape} != {want.shape}"
    if got.dtype.kind == "f":
        if not np.array_equal(got, want, equal_nan=True):
            bad = np.argwhere(~((got == want) | (np.isnan(got) & np.isnan(want))))
            return f"values differ, first at {tuple(bad[0])}: {got[tuple(bad[0])]!r} vs " \
                   f"{want[tuple(bad[0])]!r}"
        if not np.array_equal(np.signbit(got), np.signbit(want)):
            return "signs of zeros differ"
        return None
    if not np.array_equal(got, want):
        return "values differ"
    return None


def write(path, arr, how):
    if how == "save":
        np.save(path, arr)
    else:
        with open(path, "wb") as f:
            np.lib.format.write_array(f, arr, version=how)


def check_read_back(src, want, out_type, label):
    out = src[:-4] + "." + out_type + ".npy"
    r = tool(src, out, out_type)
    if r.returncode != 0:
        fail(f"{label}: h3d_npy_tool -> {out_type} exited {r.returncode}: {r.stderr.strip()}")
        return
    got = np.load(out)
    if got.dtype != np.dtype(out_type):
        fail(f"{label}: h3d wrote {got.dtype}, expected {out_type}")
        return
    why = exactly_equal(got, want)
    if why:
        fail(f"{label} -> {out_type}: {why}")
    count()


# 1. numpy writes, h3d reads (the tool runs on every core: it is slow to start under ASan).
tasks = []
for dtype in DTYPES:
    for shape in SHAPES:
        a = values(dtype, shape)
        for order in "CF":
            arr = np.array(a, order=order)  # keeps rank 0, unlike np.asfortranarray
            for how in ("save", (2, 0), (3, 0)):
                tag = "v1" if how == "save" else f"v{how[0]}"
                name = f"{dtype.replace('<', 'le').replace('>', 'be').replace('|', 'na')}_" \
                       f"{order}_{'x'.join(map(str, shape)) or 'scalar'}_{tag}"
                src = os.path.join(TMP, name + ".npy")
                write(src, arr, how)
                label = f"{name} (dtype {dtype}, shape {shape}, order {order})"
                tasks.append((src, a.astype(np.float64), "float64", label))
                if np.dtype(dtype).kind in "iub":
                    tasks.append((src, a.astype(np.int64), "int64", label))
with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
    for _ in pool.map(lambda t: check_read_back(*t), tasks):
        pass

# The header as h3d parses it, for a version-3.0 Fortran file.
p = os.path.join(TMP, "header_v3.npy")
with open(p, "wb") as f:
    np.lib.format.write_array(f, np.asfortranarray(np.zeros((2, 3), ">f8")), version=(3, 0))
r = tool("--header", p)
if r.returncode != 0 or r.stdout.strip() != "3.0 >f8 F (2, 3)":
    fail(f"--header of a version 3.0 file: {r.stdout.strip()!r} {r.stderr.strip()!r}")

# uint64 values beyond int64 do not fit int64: an error naming the file, not a wrapped value.
p = os.path.join(TMP, "u8_big.npy")
np.save(p, np.array([1, 2**63, 2**64 - 1], dtype="<u8"))
r = tool(p, os.path.join(TMP, "u8_big_out.npy"), "int64")
if r.returncode != 1 or not r.stderr.startswith(p + ": ") or "does not fit" not in r.stderr:
    fail(f"uint64 2**63 read as int64: exit {r.returncode}, {r.stderr.strip()!r}")
if os.path.exists(os.path.join(TMP, "u8_big_out.npy")):
    fail("uint64 2**63 read as int64: an output was written")
check_read_back(p, np.array([1, 2**63, 2**64 - 1], dtype="<u8").astype(np.float64), "float64",
                "uint64 beyond int64 as float64")

# Files numpy writes that h3d must refuse, naming the file and the reason.
refusals = []
p = os.path.join(TMP, "objects.npy")
np.save(p, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
refusals.append((p, "saved with allow_pickle: re-save the array with np.save"))
p = os.path.join(TMP, "archive.npz")
np.savez(p, x=np.zeros(3))
refusals.append((p, "zip archive"))
p = os.path.join(TMP, "complex.npy")
np.save(p, np.zeros(3, np.complex64))
refusals.append((p, "complex"))
p = os.path.join(TMP, "strings.npy")
np.save(p, np.array(["ab", "c"]))
refusals.append((p, "strings"))
p = os.path.join(TMP, "record.npy")
np.save(p, np.zeros(2, dtype=[("x", "<f4"), ("y", "<i2")]))
refusals.append((p, "structured"))
p = os.path.join(TMP, "longdouble.npy")
np.save(p, np.zeros(2, np.longdouble))
refusals.append((p, "unsupported dtype"))
for path, needle in refusals:
    r = tool(path, os.path.join(TMP, "refused_out.npy"), "float64")
    if r.returncode != 1 or not r.stderr.startswith(path + ": ") or needle not in r.stderr:
        fail(f"{os.path.basename(path)}: expected exit 1 and '{path}: ...{needle}...', "
             f"got exit {r.returncode}: {r.stderr.strip()!r}")
    if os.path.exists(os.path.join(TMP, "refused_out.npy")):
        fail(f"{os.path.basename(path)}: an output was written for a refused file")

# 2. h3d writes, numpy reads.
WRITES = {
    "float32": np.array([[1.5, -2.25, 3e-39, 65504.0], [np.inf, -0.0, 1e38, np.nan]], np.float32),
    "float64": np.array([1e-310, -1.0, 2.0**60, np.pi]).reshape(2, 2, 1),
    "int64": np.array([-(2**63), 2**63 - 1, 0, -5, 7, 9]).reshape(3, 2),
    "int32": np.array([-(2**31), 2**31 - 1, 0, 12], np.int32),
    "uint8": np.arange(0, 256, 3, dtype=np.uint8).reshape(1, 86),
}
for out_type, a in WRITES.items():
    for k, shape in enumerate((a.shape, (0,) + a.shape[1:], ())):
        arr = a if shape == a.shape else (np.zeros(shape, a.dtype) if shape else a.reshape(-1)[:1]
                                          .reshape(()))
        src = os.path.join(TMP, f"peer_{out_type}_{k}.npy")
        np.save(src, arr)  # same dtype in: h3d's writer is what is being tested
        out = os.path.join(TMP, f"h3d_{out_type}_{k}.npy")
        r = tool(src, out, out_type)
        label = f"h3d-written {out_type} {arr.shape}"
        if r.returncode != 0:
            fail(f"{label}: h3d_npy_tool exited {r.returncode}: {r.stderr.strip()}")
            continue
        got = np.load(out)
        if got.dtype != np.dtype(out_type).newbyteorder("<"):
            fail(f"{label}: numpy loads dtype {got.dtype}")
        why = exactly_equal(got, arr)
        if why:
            fail(f"{label}: {why}")
        with open(out, "rb") as f:
            version = np.lib.format.read_magic(f)
            if version != (1, 0):
                fail(f"{label}: version {version}, expected (1, 0)")
            shape_h, fortran, dtype_h = np.lib.format.read_array_header_1_0(f)
            offset = f.tell()
        if (shape_h, fortran, dtype_h) != (arr.shape, False, np.dtype(out_type)):
            fail(f"{label}: header reads as {(shape_h, fortran, dtype_h)}")
        if offset % 64 != 0:
            fail(f"{label}: data starts at {offset}, not a multiple of 64")
        with open(out, "rb") as f:
            raw = f.read()
        if raw[offset - 1:offset] != b"\n":
            fail(f"{label}: header does not end with a newline")
        if len(raw) != offset + arr.nbytes:
            fail(f"{label}: file has {len(raw)} bytes, expected {offset + arr.nbytes}")
        count()

print(f"{checked} conversions checked, {len(failures)} failures")
sys.exit(1 if failures else 0)
