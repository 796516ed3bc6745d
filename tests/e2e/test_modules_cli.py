#!/usr/bin/env python3
"""The heavy libraries stay out of the h3d program's start-up (formats/plugin.hpp):

- `readelf -d` of h3d lists no NEEDED entry for OpenCV, Ceres, glog, gflags, SuiteSparse, BLAS/LAPACK, MuJoCo, ONNX, protobuf, MPI
  or assimp, and every built module (libh3d_*.so) exports exactly one symbol, the entry;
- a module that cannot be loaded is a clear error from the program, naming the module, the file
  and dlerror()'s reason (a damaged libh3d_assimp.so, or libh3d_draw_opencv.so, in $H3D_PLUGIN_DIR);
- `cmake --install` into a temporary prefix gives a working PREFIX/bin/h3d that loads its modules
  from PREFIX/lib/h3dkit and its data from PREFIX/share/h3dkit: --help, synth, a BVH import
  (assimp) and, with the mapper, a report (figures).

Environment: H3D_BIN, H3D_TEST_TMP, H3D_BUILD_DIR, H3D_MODULE_DIR, H3D_CMAKE. Exit 77 (skip) without
readelf.
"""

import os
import re
import shutil
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from h3dtest import H3D, check, finish, require_h3d, scratch  # noqa: E402

require_h3d()
READELF = shutil.which("readelf")
if not READELF:
    print("readelf (binutils) missing: skipped")
    sys.exit(77)
TMP = scratch("modules_cli")
MODULES = os.environ.get("H3D_MODULE_DIR", "")
HEAVY = re.compile(r"opencv|ceres|glog|gflags|cholmod|spqr|cxsparse|suitesparse|lapack|blas|atlas|assimp|mujoco|onnx|protobuf|mpi")


def run(*args, env=None):
    return subprocess.run([*map(str, args)], capture_output=True, text=True, errors="replace", env=env)


def needed(path):
    return re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", run(READELF, "-d", path).stdout)


def has_mapper(h3d):
    """True when the program has the mapper's subcommands (not the core-only build)."""
    return re.search(r"^\s+report\s", run(h3d, "--help").stdout, re.M) is not None


# --- Structure -----------------------------------------------------------------------------------
libs = needed(H3D)
check(libs, f"readelf -d {H3D} shows no NEEDED entries")
heavy = [n for n in libs if HEAVY.search(n)]
check(not heavy, f"h3d needs heavy libraries at start: {heavy}")
print("h3d NEEDED:", " ".join(libs))

mods = sorted(f for f in os.listdir(MODULES) if f.startswith("libh3d_") and f.endswith(".so")) \
    if os.path.isdir(MODULES) else []
check("libh3d_assimp.so" in mods, f"no libh3d_assimp.so in {MODULES}: {mods}")
if has_mapper(H3D):
    for m in ("libh3d_ceres.so", "libh3d_draw_opencv.so"):
        check(m in mods, f"no {m} in {MODULES}: {mods}")
for m in mods:
    syms = run(READELF, "--dyn-syms", "-W", os.path.join(MODULES, m)).stdout.splitlines()
    exported = [s.split()[-1] for s in syms
                if re.search(r"\s(FUNC|OBJECT)\s+(GLOBAL|WEAK)\s+DEFAULT\s+\d+\s", s)]
    check(exported == ["h3d_module_entry_v1"], f"{m} exports {exported[:10]}, not only the entry")

# --- A module that cannot be loaded ------------------------------------------------------------
bvh_dir = os.path.join(TMP, "bvh")
r = run(H3D, "synth", "-o", os.path.join(TMP, "synth"))
check(r.returncode == 0, f"h3d synth failed: {r.stderr}")
r = run(H3D, "bvh", "export", os.path.join(TMP, "synth"), "-o", bvh_dir, "-q")
check(r.returncode == 0, f"h3d bvh export failed: {r.stderr}")
bvh = [os.path.join(bvh_dir, f) for f in sorted(os.listdir(bvh_dir)) if f.endswith(".bvh")] \
    if os.path.isdir(bvh_dir) else []
check(bvh, "bvh export wrote no file")

broken = os.path.join(TMP, "broken_modules")
os.makedirs(broken)
for m in ("assimp", "draw_opencv"):
    with open(os.path.join(broken, f"libh3d_{m}.so"), "w") as f:
        f.write("not a shared object, but long enough for the loader to read a header of it\n")
env = dict(os.environ, H3D_PLUGIN_DIR=broken)
if bvh:
    r = run(H3D, "bvh", "import", bvh[0], "-o", os.path.join(TMP, "imported"), "-q", env=env)
    msg = r.stdout + r.stderr
    want = f"{broken}/libh3d_assimp.so: the module 'assimp' cannot be loaded: "
    check(r.returncode != 0 and want in msg, f"broken assimp module: rc {r.returncode}, {msg!r}")
    check("libh3d_assimp.so:" in msg.split("cannot be loaded: ", 1)[-1],
          f"no dlerror() reason in {msg!r}")
    # The same import works with the real module, and --help never loads one.
    r = run(H3D, "--help", env=env)
    check(r.returncode == 0, f"h3d --help with broken modules: {r.stderr}")

clip = None
if has_mapper(H3D):
    S, M = os.path.join(TMP, "synth"), os.path.join(TMP, "mapped")
    r = run(H3D, "map", S, "-o", M, "-q", "--method", "net")
    check(r.returncode == 0, f"h3d map failed: {r.stderr}")
    r = run(H3D, "report", M, "--human", S, "-o", os.path.join(TMP, "report_broken"), "-q", env=env)
    msg = r.stdout + r.stderr
    want = f"{broken}/libh3d_draw_opencv.so: the module 'draw_opencv' cannot be loaded: "
    check(r.returncode != 0 and want in msg, f"broken drawing module: rc {r.returncode}, {msg!r}")

# --- Install -----------------------------------------------------------------------------------
prefix = os.path.join(TMP, "prefix")
r = run(os.environ.get("H3D_CMAKE", "cmake"), "--install", os.environ.get("H3D_BUILD_DIR", ""),
        "--prefix", prefix)
check(r.returncode == 0, f"cmake --install failed: {r.stdout}{r.stderr}")
inst = os.path.join(prefix, "bin", "h3d")
libdir = os.path.join(prefix, "lib", "h3dkit")
if check(os.access(inst, os.X_OK), f"{inst} not installed"):
    r = run(inst, "--help")
    check(r.returncode == 0 and "convert" in r.stdout, f"installed h3d --help: {r.stderr}")
    env = dict(os.environ, H3D_PLUGIN_VERBOSE="1")
    env.pop("H3D_PLUGIN_DIR", None)
    # The bundled data is installed too, and the installed program reads it from PREFIX/share/h3dkit
    # (a motion added there is synthesised; the source tree's data/ does not have it).
    share = os.path.join(prefix, "share", "h3dkit")
    check(os.path.isfile(os.path.join(share, "nao", "nao.urdf")), f"{share}/nao/nao.urdf installed")
    src = os.path.join(share, "motions", "squat.json")
    if check(os.path.isfile(src), f"{src} installed"):
        with open(src) as f:
            text = f.read().replace('"h3d_squat"', '"h3d_installed_squat"', 1)
        with open(os.path.join(share, "motions", "installed_squat.json"), "w") as f:
            f.write(text)
        env_data = dict(env)
        env_data.pop("H3D_DATA", None)
        r = run(inst, "synth", "-o", os.path.join(TMP, "inst_synth"), env=env_data)
        check(r.returncode == 0 and os.path.isfile(os.path.join(TMP, "inst_synth", "new_joints",
                                                                "h3d_installed_squat.npy")),
              f"installed h3d synth reads PREFIX/share/h3dkit/motions: {r.stderr}")
    if bvh:
        r = run(inst, "bvh", "import", bvh[0], "-o", os.path.join(TMP, "inst_imported"), "-q", env=env)
        check(r.returncode == 0, f"installed bvh import failed: {r.stderr}")
        check(f"module 'assimp' loaded from {libdir}/libh3d_assimp.so" in r.stderr,
              f"installed h3d did not load assimp from {libdir}: {r.stderr!r}")
    if has_mapper(inst):
        R = os.path.join(TMP, "inst_report")
        r = run(inst, "report", os.path.join(TMP, "mapped"), "--human", os.path.join(TMP, "synth"),
                "-o", R, "-q", env=env)
        check(r.returncode == 0, f"installed h3d report failed: {r.stderr}")
        check(f"module 'draw_opencv' loaded from {libdir}/libh3d_draw_opencv.so" in r.stderr,
              f"installed h3d did not load the drawing module from {libdir}: {r.stderr!r}")
        pngs = [os.path.join(d, f) for d, _, fs in os.walk(R) for f in fs if f.endswith(".png")]
        check(pngs, f"installed h3d report drew no figure in {R}")
        for p in pngs[:3]:
            with open(p, "rb") as f:
                check(f.read(8) == b"\x89PNG\r\n\x1a\n", f"{p} is not a PNG")
finish("modules")
