#!/usr/bin/env python3
# h3d-test: needs mapper
"""Data-parallel PPO on Open MPI: `mpirun -n 2 h3d sim train` completes and writes one policy; the
two ranks hold the same parameters (train.json's rank_parameter_max_deviation, measured with
MPI_Allreduce after the run, is 0); and the run equals one process with twice the environments
split into 2 shards (--shards 2) in what must match: every parameter after an update (bit for bit, checked
to 1e-12), the rollout's mean reward exactly. Longer runs drift apart by
rounding only, amplified by the dynamics: not compared.
Skipped (exit 77) where mpirun is absent or h3d was built without MPI.
"""

import json
import os
import shutil
import subprocess
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from h3dtest import H3D, check, finish, require_h3d, scratch  # noqa: E402

require_h3d()
MPIRUN = shutil.which("mpirun")
if not MPIRUN:
    print("SKIP: mpirun not found (Debian: openmpi-bin)")
    sys.exit(77)
TMP = scratch("e2e_sim_mpi")
env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1",
           # containers without ptrace: no cross-memory attach between the ranks
           OMPI_MCA_btl_vader_single_copy_mechanism="none")

DATA = os.environ.get("H3D_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "data"))
jm = json.load(open(os.path.join(DATA, "nao", "joint_map.json")))
dp = jm["default_pose"]
q0 = np.array([dp[n] for n in jm["joints"]] if isinstance(dp, dict) else dp, dtype=np.float32)
clip = os.path.join(TMP, "hold.npy")
np.save(clip, np.tile(q0, (40, 1)))
common = ["sim", "train", "--clips", clip, "--steps", "8", "-j1", "-q"]


def mpi(*args):
    return subprocess.run([MPIRUN, "-n", "2", H3D, *args], capture_output=True, text=True, env=env,
                          timeout=600)


def one(*args):
    return subprocess.run([H3D, *args], capture_output=True, text=True, env=env, timeout=600)


def params(run):
    p = np.load(os.path.join(run, "policy.npz"))
    return {k: p[k].astype(np.float64) for k in p.files if k != "h3d_metadata"}


# 2 ranks, 3 iterations, randomisation on: one policy, the ranks agree.
a = os.path.join(TMP, "mpi3")
r = mpi(*common, "--envs", "8", "--iterations", "3", "-o", a)
check(r.returncode == 0, f"mpirun -n 2 h3d sim train: {r.returncode} {r.stderr}")
if r.returncode == 0:
    j = json.load(open(os.path.join(a, "train.json")))
    if j["ranks"] != 2:
        print("SKIP: h3d was built without MPI (train.json says 1 rank)")
        sys.exit(77)
    check(j["rank_parameter_max_deviation"] == 0, f"the ranks' parameters agree: {j}")
    check(os.path.exists(os.path.join(a, "policy.onnx")), "one policy.onnx written")
    check(sorted(os.listdir(a)) == sorted(["checkpoint_000003.npz", "policy.npz", "policy.onnx",
                                           "train.csv", "train.json", "train.png"]),
          f"rank 0 writes, once: {sorted(os.listdir(a))}")

# 2 ranks x 8 environments == 1 process x 16 environments in 2 shards, after one update.
m1, s1 = os.path.join(TMP, "mpi1"), os.path.join(TMP, "shards1")
r1 = mpi(*common, "--envs", "8", "--iterations", "1", "--no-randomize", "-o", m1)
r2 = one(*common, "--envs", "16", "--shards", "2", "--iterations", "1", "--no-randomize", "-o", s1)
check(r1.returncode == 0 and r2.returncode == 0, f"the two runs: {r1.stderr} {r2.stderr}")
if r1.returncode == 0 and r2.returncode == 0:
    pm, ps = params(m1), params(s1)
    worst = max(float(np.max(np.abs(pm[k] - ps[k]))) for k in ps)
    print(f"largest parameter difference, 2 ranks vs 2 shards: {worst:.3g}")
    check(worst < 1e-12, f"2 ranks equal 2 shards of one process: {worst}")
    rm = open(os.path.join(m1, "train.csv")).readlines()[1].split(",")
    rs = open(os.path.join(s1, "train.csv")).readlines()[1].split(",")
    head = open(os.path.join(s1, "train.csv")).readline().rstrip("\n").split(",")
    i = head.index("mean_reward")
    check(rm[i] == rs[i], f"the rollout's mean reward: {rm[i]} vs {rs[i]}")

finish("e2e sim mpi")
